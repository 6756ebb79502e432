"""A ghosted lattice for the blocked pair passes: internal nodes in lattice (row-major)
order, the mirror images of those near the wall x = 0 appended as ghosts, and every
interacting pair once, sorted by i, with i internal and j > i internal or a ghost."""

import numpy as np
from scipy.spatial import cKDTree


def ghosted_lattice(dim, m, seed=5, n_per_h=1.5, extent=2.0):
    rng = np.random.default_rng(seed)
    dx = 1.0 / m
    g = (np.arange(m) + 0.5) * dx
    x = np.stack([a.ravel() for a in np.meshgrid(*[g] * dim, indexing="ij")], axis=1)
    x += rng.uniform(-0.1, 0.1, x.shape) * dx
    n_int = x.shape[0]
    h = n_per_h * dx * rng.uniform(0.9, 1.1, n_int)
    near = np.flatnonzero(x[:, 0] < extent * h.max())
    xg = x[near].copy()
    xg[:, 0] *= -1.0
    x = np.concatenate([x, xg])
    h = np.concatenate([h, h[near]])
    n = x.shape[0]
    ghost = np.zeros(n, dtype=np.uint8)
    ghost[n_int:] = 1
    cand = cKDTree(x).query_pairs(extent * h.max(), output_type="ndarray")
    i, j = np.minimum(cand[:, 0], cand[:, 1]), np.maximum(cand[:, 0], cand[:, 1])
    d = np.linalg.norm(x[i] - x[j], axis=1)
    keep = (d <= extent * np.maximum(h[i], h[j])) & (ghost[i] == 0)
    i, j = i[keep], j[keep]
    o = np.lexsort((j, i))
    pi = np.ascontiguousarray(i[o], dtype=np.int64)
    pj = np.ascontiguousarray(j[o], dtype=np.int64)
    return x, h, ghost, pi, pj
