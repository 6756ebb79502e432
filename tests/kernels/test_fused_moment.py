"""The ideal-H zeroth moment summed in the density pass (``_sph.density_sum(moment=...)``)
is the separate moment pass's (``_sph.zeroth_moment_sum``) bit for bit: unblocked and
blocked on any thread count, isotropic and anisotropic H, with ghost rows that take no sums
(one node list, the only case the fused moment serves)."""

import numpy as np
import pytest

from spheral._kernels import _pair_blocks, _sph
from spheral.kernels import CubicSpline, NBSpline, WendlandC4

from _blocked_problem import ghosted_lattice


def _problem(dim, anisotropic):
    m = {1: 3000, 2: 60, 3: 16}[dim]
    x, h, ghost, pi, pj = ghosted_lattice(dim, m)
    n = x.shape[0]
    rng = np.random.default_rng(3 + dim)
    H = np.eye(dim)[None] / h[:, None, None]
    if anisotropic and dim > 1:
        H = H * rng.uniform(0.8, 1.25, size=(n, dim))[:, :, None]     # diagonal, unequal
    H = np.ascontiguousarray(H.reshape(n, dim * dim))
    m_ = rng.uniform(0.5, 1.5, n)
    lid = np.zeros(n, dtype=np.int64)                                  # one node list
    return x, H, m_, lid, ghost, pi, pj


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("anisotropic", [False, True])
@pytest.mark.parametrize("kernel_cls", [CubicSpline, WendlandC4, lambda d: NBSpline(5, d)])
def test_fused_moment_is_the_moment_pass_bit_for_bit(dim, anisotropic, kernel_cls):
    x, H, m, lid, ghost, pi, pj = _problem(dim, anisotropic)
    n = x.shape[0]
    kernel = kernel_cls(dim)
    blocks = _pair_blocks.pair_blocks(pi, pj, ghost, min_rows=64)
    rho = np.ones(n)
    for sched in ({}, dict(blocks=blocks, ghost_rows=ghost, nthreads=1),
                  dict(blocks=blocks, ghost_rows=ghost, nthreads=2)):
        own = np.full(n, np.nan)
        _sph.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, rho, lid, own,
                               zero=True, **sched)
        fused = np.full(n, np.nan)
        sums = [np.empty(n) for _ in range(3)]
        _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, lid, *sums,
                         scatter=True, zero=True, moment=fused, **sched)
        assert fused.tobytes() == own.tobytes()
        # and the density sums do not change when the moment rides along
        alone = [np.empty(n) for _ in range(3)]
        _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, lid, *alone,
                         scatter=True, zero=True, **sched)
        for a, b in zip(sums, alone):
            assert a.tobytes() == b.tobytes()


def test_the_fused_moment_needs_a_row_per_node():
    x, H, m, lid, ghost, pi, pj = _problem(1, False)
    n = x.shape[0]
    k = CubicSpline(1)
    with pytest.raises(ValueError, match="moment"):
        _sph.density_sum(pi, pj, 1, k.kind, k.norm, x, H, m, lid, np.empty(n), np.empty(n),
                         np.empty(n), moment=np.empty(n - 1))
