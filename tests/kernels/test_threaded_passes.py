"""The blocked pair passes (spheral._kernels._pair_blocks): the same sums bit for bit on 1, 2
and 3 threads, the unblocked pass's sums to round-off on every summed row, nothing added
into the ghost rows; and the blocks of one colour write disjoint rows."""

import numpy as np
import pytest

from spheral._kernels import _pair_blocks, _sph
from spheral.kernels import CubicSpline, WendlandC4

from _blocked_problem import ghosted_lattice

THREADS = (1, 2, 3)
# small blocks, so that each phase has blocks for every thread
MIN_ROWS = 64


def _problem(dim):
    m = {1: 3000, 2: 60, 3: 16}[dim]
    x, h, ghost, pi, pj = ghosted_lattice(dim, m)
    n = x.shape[0]
    rng = np.random.default_rng(7 + dim)
    H = (np.eye(dim)[None] / h[:, None, None]).reshape(n, dim * dim).copy()
    data = dict(x=x, H=H, v=rng.normal(size=(n, dim)), m=rng.uniform(0.5, 1.5, n),
                rho=rng.uniform(0.5, 2.0, n), P=rng.uniform(0.0, 1.0, n),
                cs=rng.uniform(0.5, 1.5, n), eps=rng.uniform(0.5, 2.0, n),
                lid=(np.arange(n) % 7 == 0).astype(np.int64))
    blocks = _pair_blocks.pair_blocks(pi, pj, ghost, min_rows=MIN_ROWS)
    assert blocks is not None and _pair_blocks.widest_phase(blocks) >= max(THREADS)
    return data, ghost, pi, pj, blocks


def _same(runs):
    first = runs[0]
    for other in runs[1:]:
        for a, b in zip(first, other):
            assert a.tobytes() == b.tobytes()


def _close(blocked, plain, internal):
    for a, b in zip(blocked, plain):
        a, b = a[internal], b[internal]
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300)


def _written_rows(pi, pj, ghost, start, b):
    i, j = pi[start[b]:start[b + 1]], pj[start[b]:start[b + 1]]
    return set(i.tolist()) | set(j[ghost[j] == 0].tolist())


def _check_colours(pi, pj, ghost, blocks):
    start, order, phase = _pair_blocks.describe(blocks)
    nb = start.shape[0] - 1
    assert start[0] == 0 and start[-1] == len(pi) and np.all(np.diff(start) >= 0)
    assert sorted(order.tolist()) == list(range(nb))
    for b in range(1, nb):
        if 0 < start[b] < len(pi):
            assert pi[start[b]] > pi[start[b] - 1]       # blocks end between i runs
    for c in range(phase.shape[0] - 1):
        seen = set()
        for b in order[phase[c]:phase[c + 1]]:
            rows = _written_rows(pi, pj, ghost, start, b)
            assert not rows & seen
            seen |= rows
    return phase.shape[0] - 1


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_blocks_of_one_colour_write_disjoint_rows(dim):
    _, ghost, pi, pj, blocks = _problem(dim)
    colours = _check_colours(pi, pj, ghost, blocks)
    if dim == 1:
        assert colours == 2        # one list in lattice order: each block and the next


def test_two_node_lists_far_apart_in_the_numbering_get_more_colours():
    """Pairs between the rows of two node lists join rows far apart in the numbering; the
    colouring still keeps every colour's writes disjoint, with blocks for three threads."""
    x, h, ghost, pi, pj = ghosted_lattice(2, 60)
    n = x.shape[0]
    second = (x[:, 1] > 0.5) & (ghost == 0)
    rows = np.concatenate([np.flatnonzero(~second & (ghost == 0)), np.flatnonzero(second),
                           np.flatnonzero(ghost == 1)])
    new = np.empty(n, dtype=np.int64)
    new[rows] = np.arange(n)
    g2 = np.ascontiguousarray(ghost[rows])
    i, j = new[pi], new[pj]
    i, j = np.minimum(i, j), np.maximum(i, j)
    o = np.lexsort((j, i))
    i, j = np.ascontiguousarray(i[o]), np.ascontiguousarray(j[o])
    blocks = _pair_blocks.pair_blocks(i, j, g2, min_rows=MIN_ROWS)
    assert _check_colours(i, j, g2, blocks) > 2
    assert _pair_blocks.widest_phase(blocks) >= 3


def _reference_blocks(pi, pj, ghost, min_rows):
    """numpy reference of pair_blocks' schedule (module header): rows per block from the
    90th percentile octave of the summed spans, block starts, and the greedy colouring in
    block order by the row blocks each block writes."""
    n = ghost.shape[0]
    summed = ghost[pj] == 0
    span = (pj - pi)[summed]
    q = 1
    if span.size:
        octave = np.floor(np.log2(span)).astype(int)
        hist = np.bincount(octave, minlength=64)
        bit = int(np.argmax(10 * np.cumsum(hist) >= 9 * span.size))
        q = int(span[octave == bit].max()) + 1
    S = max(min_rows, q)
    nb = max(1, -(-n // S))
    start = np.searchsorted(pi, np.arange(nb) * S).astype(np.int64)
    start = np.append(start, len(pi))
    used = np.zeros(nb, dtype=np.uint64)
    colour = np.empty(nb, dtype=np.int64)
    for b in range(nb):
        k = slice(start[b], start[b + 1])
        rows = np.unique(np.r_[b, (pj[k][ghost[pj[k]] == 0] // S)])
        mask = np.bitwise_or.reduce(used[rows])
        c = next(c for c in range(64) if not (int(mask) >> c) & 1)
        colour[b] = c
        used[rows] |= np.uint64(1 << c)
    nc = int(colour.max()) + 1
    order = np.argsort(colour, kind="stable")
    phase = np.searchsorted(colour[order], np.arange(nc + 1))
    return np.concatenate([[nb, nc], start, order, phase]).astype(np.int64)


def _long_range_pairs(rng, n=4000, far=40):
    """Sorted unique pairs: each row's near neighbours and, on some rows, partners
    anywhere above them (a block then writes many row blocks, more than the kernel lists
    per block before listing them again), and ghost rows at the end."""
    ghost = np.zeros(n, dtype=np.uint8)
    ghost[n - 200:] = 1
    internal = n - 200
    i = np.repeat(np.arange(internal), 6)
    j = np.minimum(i + np.tile(np.arange(1, 7), internal), n - 1)
    hub = rng.choice(internal - 1, far, replace=False)
    i = np.r_[i, np.repeat(hub, 30)]
    j = np.r_[j, np.concatenate([rng.integers(h + 1, n, 30) for h in hub])]
    key = np.unique(i.astype(np.int64) * n + j)
    return np.ascontiguousarray(key // n), np.ascontiguousarray(key % n), ghost


@pytest.mark.parametrize("case", ["lattice 1D", "lattice 2D", "lattice 3D", "long range"])
def test_pair_blocks_match_the_reference_on_any_thread_count(case, rng):
    if case == "long range":
        pi, pj, ghost = _long_range_pairs(rng)
        sizes = (16, 64)
    else:
        _, ghost, pi, pj, _ = _problem(int(case[-2]))
        sizes = (MIN_ROWS, 2048)
    for min_rows in sizes:
        ref = _reference_blocks(pi, pj, ghost, min_rows)
        for nt in THREADS:
            got = _pair_blocks.pair_blocks(pi, pj, ghost, min_rows=min_rows, nthreads=nt)
            assert got is not None and got.tolist() == ref.tolist(), (min_rows, nt)


def test_pair_blocks_refuse_what_cannot_be_blocked():
    ghost = np.zeros(10, dtype=np.uint8)
    ghost[8:] = 1
    i = np.array([0, 8], dtype=np.int64)
    j = np.array([1, 9], dtype=np.int64)
    assert _pair_blocks.pair_blocks(i, j, ghost) is None              # a ghost-ghost pair
    i, j = np.array([3, 1], dtype=np.int64), np.array([4, 2], dtype=np.int64)
    assert _pair_blocks.pair_blocks(i, j, ghost) is None              # not sorted by i
    for nt in THREADS:                                                 # on any thread count
        assert _pair_blocks.pair_blocks(i, j, ghost, nthreads=nt) is None
    i = np.arange(0, 6, dtype=np.int64)
    j = np.r_[1, 2, 3, 2, 5, 6].astype(np.int64)                       # pair (3, 2): j <= i
    for nt in THREADS:
        assert _pair_blocks.pair_blocks(i, j, ghost, min_rows=1, nthreads=nt) is None
    i, j = np.array([3], dtype=np.int64), np.array([8], dtype=np.int64)
    start, order, phase = _pair_blocks.describe(_pair_blocks.pair_blocks(i, j, ghost))
    assert start.tolist() == [0, 1] and phase.tolist() == [0, 1]     # a ghost j is fine


@pytest.mark.parametrize("dim,kernel,full", [(1, CubicSpline(1), False), (2, WendlandC4(2), True),
                                             (3, CubicSpline(3), False)])
def test_hydro_pass_is_the_same_on_any_thread_count(dim, kernel, full):
    """1D and 2D take the general loop (2D with every feature), 3D the isotropic record
    loop."""
    d, ghost, pi, pj, blocks = _problem(dim)
    n, D = d["x"].shape[0], dim
    rng = np.random.default_rng(3)
    fshear = rng.uniform(0, 1, n)
    G = rng.normal(size=(n, D * D))
    om = rng.uniform(0.8, 1.2, n)

    def run(**kw):
        out = [np.full((n, D), np.nan), np.full(n, np.nan), np.full((n, D * D), np.nan),
               np.full((n, D * D), np.nan), np.full(n, np.nan), np.full(n, np.nan),
               np.full(n, np.nan), np.full(n, np.nan), np.full((n, D), np.nan),
               np.full(n, np.nan), np.full((len(pi), D), np.nan)]
        _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, d["x"], d["v"], d["H"], d["m"],
                       d["rho"], d["P"], d["cs"], om, d["lid"], 1.0, 1.5, 0.01, False, False,
                       full, fshear, full, G, 0.5, 0.1, 0.3 if full else 0.0, 4.0, 0.4, full,
                       True, *out, **kw)
        return out

    plain = run()
    runs = [run(blocks=blocks, ghost_rows=ghost, nthreads=t) for t in THREADS]
    _same(runs)
    internal = ghost == 0
    _close(runs[0][:8], plain[:8], internal)
    # a pair's own acceleration does not depend on the order of the sums
    assert runs[0][10].tobytes() == plain[10].tobytes()
    if full:
        _close(runs[0][8:10], plain[8:10], internal)
    for a in runs[0][:8]:
        assert np.all(a[~internal] == 0.0)                 # ghost rows: no pair sums


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_density_and_moment_passes_are_the_same_on_any_thread_count(dim):
    d, ghost, pi, pj, blocks = _problem(dim)
    n = d["x"].shape[0]
    kernel = CubicSpline(dim)

    def run(**kw):
        out = [np.empty(n) for _ in range(4)]
        _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, d["x"], d["H"], d["m"],
                         d["lid"], out[0], out[1], out[2], scatter=True, zero=True, **kw)
        _sph.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, d["x"], d["H"], d["m"],
                               d["rho"], d["lid"], out[3], zero=True, **kw)
        return out

    plain = run()
    runs = [run(blocks=blocks, ghost_rows=ghost, nthreads=t) for t in THREADS]
    _same(runs)
    internal = ghost == 0
    _close(runs[0], plain, internal)
    for a in runs[0]:
        assert np.all(a[~internal] == 0.0)


@pytest.mark.parametrize("dim", [1, 3])
def test_compatible_energy_and_conduction_are_the_same_on_any_thread_count(dim):
    """Both energy splits and the conduction."""
    d, ghost, pi, pj, blocks = _problem(dim)
    n, D = d["x"].shape[0], dim
    rng = np.random.default_rng(11)
    a_tot, r0 = rng.normal(size=(n, D)), rng.normal(size=n)
    pacc = rng.normal(size=(len(pi), D))
    local = (rng.uniform(size=len(pi)) < 0.1).astype(np.int8)
    kernel = CubicSpline(dim)

    u = d["eps"] * (rng.uniform(size=n) < 0.8)     # some cold nodes

    def run(**kw):
        out = [np.empty(n), np.empty(n), np.empty(n)]
        _sph.compatible_energy(pi, pj, D, d["m"], d["v"], a_tot, r0, pacc, local, 0.01,
                               out[0], zero=True, **kw)
        _sph.compatible_energy(pi, pj, D, d["m"], d["v"], a_tot, r0, pacc, local, 0.01,
                               out[2], zero=True, u=u, **kw)
        _sph.conduction(pi, pj, D, kernel.kind, kernel.norm, 0.7, d["x"], d["H"], d["m"],
                        d["rho"], d["P"], d["eps"], out[1], **kw)
        return out

    plain = run()
    runs = [run(blocks=blocks, ghost_rows=ghost, nthreads=t) for t in THREADS]
    _same(runs)
    _close(runs[0], plain, ghost == 0)


def test_blocks_that_do_not_cover_the_pairs_are_refused():
    d, ghost, pi, pj, blocks = _problem(1)
    n = d["x"].shape[0]
    kernel = CubicSpline(1)
    bad = blocks.copy()
    bad[2 + int(bad[0])] -= 1            # the last block ends before the last pair
    with pytest.raises(ValueError, match="do not cover"):
        _sph.density_sum(pi, pj, 1, kernel.kind, kernel.norm, d["x"], d["H"], d["m"],
                         d["lid"], np.zeros(n), np.zeros(n), np.zeros(n), zero=True,
                         blocks=bad, ghost_rows=ghost, nthreads=2)
    bad = blocks.copy()
    bad[3 + int(bad[0])] = int(bad[0])   # a block number out of range in the colour order
    with pytest.raises(ValueError, match="not a schedule"):
        _sph.density_sum(pi, pj, 1, kernel.kind, kernel.norm, d["x"], d["H"], d["m"],
                         d["lid"], np.zeros(n), np.zeros(n), np.zeros(n), zero=True,
                         blocks=bad, ghost_rows=ghost, nthreads=2)
    with pytest.raises(ValueError, match="ghost_rows"):
        _sph.density_sum(pi, pj, 1, kernel.kind, kernel.norm, d["x"], d["H"], d["m"],
                         d["lid"], np.zeros(n), np.zeros(n), np.zeros(n), zero=True,
                         blocks=blocks, ghost_rows=ghost[:-1], nthreads=2)
