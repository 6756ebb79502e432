"""The image pairs of the ghost pairs, for the compatible-energy split (see
``SPH._unpaired_ghost_pairs``): which ghost pairs (i, g) have their boundary image pair
(c, g') in the pair list. Matched once per layout."""

import numpy as np

from ..._kernels import _ghost_pairs

__all__ = ["ghost_sets", "image_pairs"]


def image_pairs(pi, pj, sets):
    """``(flags, candidates)`` for the pairs ``pi, pj`` of a layout whose
    :func:`ghost_sets` are ``sets``.

    ``flags`` (read-only int8 per pair) is 1 on every ghost pair; ``candidates`` is
    ``(k, i, g, c, g')`` for the ghost pairs k = (i, g) whose image pair (c, g') is in
    the pair list, or None. The matching is one compiled pass over the pairs and the
    ghosts (``spheral._kernels._ghost_pairs.image_pairs``).
    """
    flags = np.empty(pi.shape[0], dtype=np.int8)
    cand = _ghost_pairs.image_pairs(pi, pj, *sets, flags)
    flags.setflags(write=False)
    return flags, (cand if cand[0].size else None)


def ghost_sets(lay, boundaries):
    """``(internal, root, walls)`` over the layout's flat numbering: 1 (uint8) for the
    internal nodes, the internal node each node images (itself when internal), and the
    bit mask of the boundaries it images through (0 for internal nodes).

    Boundaries are applied in order, so a later one images earlier ghosts (ghosts of
    ghosts at edges and corners). Boundary sets are bit masks of an int64: with more
    than 62 boundaries no ghost gets a set, and every ghost pair takes the local split.
    """
    n = lay.n_total
    internal = np.zeros(n, dtype=np.uint8)
    for k, nl, s, ni in lay.segments():
        internal[s:s + ni] = 1
    root = np.arange(n, dtype=np.int64)
    walls = np.zeros(n, dtype=np.int64)
    for bi, bnd in enumerate(boundaries if len(boundaries) <= 62 else ()):
        for _, nl, s, ni in lay.segments():
            if nl not in getattr(bnd, "node_lists", ()):
                continue
            gs = np.asarray(bnd.ghost_nodes(nl), dtype=np.int64) + s
            cs = np.asarray(bnd.control_nodes(nl), dtype=np.int64) + s
            root[gs] = root[cs]
            walls[gs] = walls[cs] | (1 << bi)
    return internal, root, walls
