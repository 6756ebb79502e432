"""The compiled SPH pair loop against the numpy reference (1e-12), in 1, 2 and 3D."""

import numpy as np
import pytest

from spheral._kernels import _sph
from spheral.kernels import CubicSpline, WendlandC4, WendlandC2

from _sph_reference import sph_pairs_reference


def _random_problem(dim, n, seed, iso=False):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, dim))
    v = rng.normal(size=(n, dim))
    A = rng.normal(scale=0.1, size=(n, dim, dim))
    h = 0.35 * n ** (-1.0 / dim) * 2.0
    if iso:   # a multiple of the identity per node (the loops' isotropic path)
        H = np.eye(dim)[None] / (h * rng.uniform(0.8, 1.25, n))[:, None, None]
    else:
        H = np.eye(dim)[None] / h + np.einsum("kab,kcb->kac", A, A)  # symmetric positive
    m = rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.5, 2.0, n)
    P = rng.uniform(-0.2, 1.0, n)
    cs = rng.uniform(0.5, 1.5, n)
    om = rng.uniform(0.8, 1.2, n)
    lid = (np.arange(n) >= n // 2).astype(np.int64)
    i, j = np.triu_indices(n, 1)
    return x, v, H, m, rho, P, cs, om, lid, np.ascontiguousarray(i, np.int64), np.ascontiguousarray(j, np.int64)


@pytest.mark.parametrize("dim,kernel", [(1, CubicSpline(1)), (2, WendlandC4(2)), (3, WendlandC2(3))])
@pytest.mark.parametrize("options", ["plain", "all"])
@pytest.mark.parametrize("iso", [False, True], ids=["tensor H", "isotropic H"])
def test_pair_loop_matches_reference(dim, kernel, options, iso):
    n = 60
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 7 + dim, iso)
    full = options == "all"
    rng = np.random.default_rng(3)
    fshear = rng.uniform(0, 1, n)
    G = rng.normal(size=(n, dim * dim))
    kw = dict(Cl=1.0, Cq=1.5, eps2=0.01, balsara=full, fshear=fshear, limiter=full, DvDxQ=G,
              eta_crit=0.5, eta_fold=0.1, eps_tensile=0.3 if full else 0.0, n_tensile=4.0,
              WnPerh=0.4, xsph=full)
    ref = sph_pairs_reference(kernel, pi, pj, x, v, H, m, rho, P, cs, 1.0 / om, lid, **kw)
    D = dim
    out = dict(DvDt=np.zeros((n, D)), DepsDt=np.zeros(n), DvDx=np.zeros((n, D * D)),
               M=np.zeros((n, D * D)), rho_sum=np.zeros(n), wsum=np.zeros(n), nneigh=np.zeros(n),
               max_q=np.zeros(n), xsph_dv=np.zeros((n, D)), xsph_w=np.zeros(n),
               pacc=np.zeros((len(pi), D)))
    _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, x, v, H.reshape(n, D * D), m, rho, P, cs,
                   om, lid, kw["Cl"], kw["Cq"], kw["eps2"], False, False, full, fshear, full, G,
                   kw["eta_crit"], kw["eta_fold"], kw["eps_tensile"], kw["n_tensile"], kw["WnPerh"],
                   full, True, out["DvDt"], out["DepsDt"], out["DvDx"], out["M"], out["rho_sum"],
                   out["wsum"], out["nneigh"], out["max_q"], out["xsph_dv"], out["xsph_w"], out["pacc"])
    assert ref["nneigh"].sum() > 0 and np.abs(ref["DvDt"]).max() > 0
    for k in ("DvDt", "DepsDt", "DvDx", "M", "rho_sum", "wsum", "nneigh", "max_q", "pacc",
              "xsph_dv", "xsph_w"):
        a, b = out[k].reshape(ref[k].shape), ref[k]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.abs(a - b).max() <= 1e-12 * scale, k


def test_pair_loop_conserves_momentum_pairwise():
    """Each pair's accelerations are equal and opposite: sum_i m_i a_i = 0 to round-off."""
    dim, n = 2, 80
    kernel = WendlandC4(2)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 11)
    ref = sph_pairs_reference(kernel, pi, pj, x, v, H, m, rho, P, cs, om, lid, 1.0, 1.0, 0.01)
    mom = (m[:, None] * ref["DvDt"]).sum(axis=0)
    assert np.abs(mom).max() < 1e-12 * np.abs(m[:, None] * ref["DvDt"]).sum()


# -- the pieces around the pair loop: kernel block, density sums, node pass, energy ----------

from spheral.kernels import NBSpline, WendlandC6  # noqa: E402

_ALL_KERNELS = [(k, d) for d in (1, 2, 3) for k in (CubicSpline(d), NBSpline(4, d), NBSpline(5, d),
                                                     WendlandC2(d), WendlandC4(d), WendlandC6(d))]


@pytest.mark.parametrize("kernel,dim", _ALL_KERNELS, ids=lambda k: repr(k))
def test_block_kernel_matches_kernels(kernel, dim):
    ext = kernel.kernel_extent
    eta = np.concatenate([np.linspace(0.0, 1.3 * ext, 301), [ext, 0.5 * ext, 1e-12, 1e6]])
    w, dw = np.empty_like(eta), np.empty_like(eta)
    _sph.kernel_values(kernel.kind, kernel.norm, eta, w, dw)
    rw, rdw = kernel.w_and_grad(eta)
    assert np.abs(w - rw).max() <= 1e-14 * np.abs(rw).max()
    assert np.abs(dw - rdw).max() <= 1e-14 * np.abs(rdw).max()
    assert np.all(w[eta >= ext] == 0.0) and np.all(dw[eta >= ext] == 0.0)


def _density_reference(kernel, pi, pj, x, H, m, lid, scatter):
    n = x.shape[0]
    r = x[pi] - x[pj]
    ei = np.linalg.norm(np.einsum("kab,kb->ka", H[pi], r), axis=1)
    ej = np.linalg.norm(np.einsum("kab,kb->ka", H[pj], r), axis=1)
    wi, dwi = kernel.w_and_grad(ei)
    wj, dwj = kernel.w_and_grad(ej)
    det = np.linalg.det(H)
    same = lid[pi] == lid[pj]
    if scatter:
        to_i, to_j = m[pj] * wj * det[pj], m[pi] * wi * det[pi]
    else:
        to_i, to_j = m[pj] * wi * det[pi], m[pi] * wj * det[pj]
    rho = (np.bincount(pi, np.where(same, to_i, 0.0), n) + np.bincount(pj, np.where(same, to_j, 0.0), n))
    wsum = np.bincount(pi, wi, n) + np.bincount(pj, wj, n)
    ewsum = np.bincount(pi, ei * dwi, n) + np.bincount(pj, ej * dwj, n)
    return rho, wsum, ewsum


@pytest.mark.parametrize("dim,kernel", [(1, WendlandC4(1)), (2, CubicSpline(2)), (3, WendlandC2(3))])
@pytest.mark.parametrize("scatter", [False, True])
@pytest.mark.parametrize("iso", [False, True], ids=["tensor H", "isotropic H"])
def test_density_sum_matches_reference(dim, kernel, scatter, iso):
    n = 70
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 21 + dim, iso)
    perm = np.random.default_rng(5).permutation(len(pi))      # any pair order
    pi, pj = np.ascontiguousarray(pi[perm]), np.ascontiguousarray(pj[perm])
    out = [np.zeros(n) for _ in range(3)]
    _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H.reshape(n, dim * dim), m, lid,
                     *out, scatter=scatter)
    ref = _density_reference(kernel, pi, pj, x, H, m, lid, scatter)
    assert ref[0].max() > 0 and ref[2].min() < 0
    for a, b in zip(out, ref):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


def test_density_nodes_self_term_clip_and_omega():
    dim, n = 2, 50
    rng = np.random.default_rng(9)
    H = np.eye(2)[None] * rng.uniform(1.0, 3.0, (n, 1, 1))
    m = rng.uniform(0.5, 1.5, n)
    rho_pairs = rng.uniform(0.0, 2.0, n)
    wsum = rng.uniform(0.0, 2.0, n)
    ewsum = -rng.uniform(0.0, 2.0, n)
    ewsum[3] = 0.0                                                # Omega not positive: 1
    w0, start, cnt, lo, hi = 0.4, 10, 30, 0.5, 3.0
    rho_out, om_out = np.zeros(cnt), np.zeros(cnt)
    _sph.density_nodes(start, cnt, dim, w0, m, H.reshape(n, 4), rho_pairs, wsum, ewsum, lo, hi,
                       True, True, rho_out, om_out)
    sl = slice(start, start + cnt)
    ref_rho = np.clip(rho_pairs[sl] + m[sl] * w0 * np.linalg.det(H[sl]), lo, hi)
    om = -ewsum[sl] / (dim * (wsum[sl] + w0))
    ref_om = np.where(om > 1e-30, om, 1.0)
    assert np.allclose(rho_out, ref_rho, rtol=1e-14, atol=0) and np.any(ref_rho == hi)
    assert np.allclose(om_out, ref_om, rtol=1e-14, atol=0)


def _sph_pairs_call(kernel, pi, pj, x, v, H, m, rho, P, cs, om, lid, G, fshear, full, mc_rows=None,
                    rho_rows=None, fill=0.0):
    n, D = x.shape
    z = lambda *shape: np.full(shape, fill)
    out = dict(DvDt=z(n, D), DepsDt=z(n), DvDx=z(n, D * D),
               M=z(n if mc_rows is None else mc_rows, D * D),
               rho_sum=z(n if rho_rows is None else rho_rows), wsum=z(n),
               nneigh=z(n), max_q=z(n), xsph_dv=z(n, D), xsph_w=z(n), pacc=z(len(pi), D))
    _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, x, v, H.reshape(n, D * D), m, rho, P, cs,
                   om, lid, 1.0, 1.5, 0.01, False, True, full, fshear, full, G, 0.5, 0.1,
                   0.3 if full else 0.0, 4.0, 0.4, full, True, out["DvDt"], out["DepsDt"],
                   out["DvDx"], out["M"], out["rho_sum"], out["wsum"], out["nneigh"], out["max_q"],
                   out["xsph_dv"], out["xsph_w"], out["pacc"])
    return out


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("full", [False, True])
def test_pair_loop_any_order_and_optional_outputs(dim, full):
    """Shuffled pairs give the same sums; outputs are overwritten, whatever they held; Mc
    and rho_sum without rows are skipped."""
    n = 50
    kernel = WendlandC4(dim)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 31 + dim, iso=dim == 2)
    rng = np.random.default_rng(4)
    G, fshear = rng.normal(size=(n, dim * dim)), rng.uniform(0, 1, n)
    a = _sph_pairs_call(kernel, pi, pj, x, v, H, m, rho, P, cs, om, lid, G, fshear, full)
    perm = rng.permutation(len(pi))
    b = _sph_pairs_call(kernel, np.ascontiguousarray(pi[perm]), np.ascontiguousarray(pj[perm]), x, v,
                        H, m, rho, P, cs, om, lid, G, fshear, full, mc_rows=0, rho_rows=0,
                        fill=np.nan)
    b["pacc"][perm] = b["pacc"].copy()
    for k in a:
        if k in ("M", "rho_sum"):
            assert b[k].shape[0] == 0
            continue
        if k in ("xsph_dv", "xsph_w") and not full:
            assert np.all(np.isnan(b[k]))      # touched only with XSPH
            continue
        scale = max(np.abs(a[k]).max(), 1e-300)
        assert np.abs(a[k] - b[k]).max() <= 1e-13 * scale, k


def _finish_reference(start, cnt, D, w0, correct, min_nb, v, H, m, rho, cs, nneigh, Mc, DvDx, xsph,
                      xdv, xw, rho_sum, add_self, DvDt, max_q, cfl):
    tiny = 1e-30
    DvDx = DvDx.reshape(-1, D, D).copy()
    rho_sum = rho_sum.copy()
    Hm = H.reshape(-1, D, D)
    Mm = Mc.reshape(-1, D, D)
    DrhoDt, DxDt = np.zeros(len(m)), np.zeros_like(v)
    votes, where = np.full(4, np.inf), np.full(4, -1)
    for i in range(start, start + cnt):
        det = np.linalg.det(Hm[i])
        if add_self:
            rho_sum[i] += m[i] * w0 * det
        if correct and nneigh[i] > min_nb and abs(np.linalg.det(Mm[i])) > 1e-10:
            DvDx[i] = DvDx[i] @ np.linalg.inv(Mm[i])
        else:
            DvDx[i] = DvDx[i] / rho[i]
        divv = np.trace(DvDx[i])
        DrhoDt[i] = -rho[i] * divv
        DxDt[i] = v[i] + (xdv[i] / max(tiny, xw[i] + m[i] / rho[i] * w0 * det) if xsph else 0.0)
        h = D / np.trace(Hm[i])
        amag = np.linalg.norm(DvDt[i])
        vs = [cfl * h / max(cs[i], tiny), cfl * h / max(cs[i] + np.sqrt(max(max_q[i], 0.0) / rho[i]), tiny),
              cfl / max(abs(divv), tiny), cfl * np.sqrt(h / max(amag, tiny))]
        for q in range(4):
            if vs[q] < votes[q]:
                votes[q], where[q] = vs[q], i
    return DvDx.reshape(len(m), D * D), DrhoDt, DxDt, rho_sum, votes, where


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("xsph", [False, True])
def test_finish_nodes_matches_reference(dim, xsph):
    n, D = 40, dim
    rng = np.random.default_rng(17 + dim)
    v, DvDt = rng.normal(size=(n, D)), rng.normal(size=(n, D))
    A = rng.normal(scale=0.1, size=(n, D, D))
    H = (np.eye(D)[None] * rng.uniform(1, 3, (n, 1, 1)) + np.einsum("kab,kcb->kac", A, A)).reshape(n, D * D)
    m, rho, cs = rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 2, n), rng.uniform(0.5, 1.5, n)
    nneigh = rng.integers(0, 3 * 2 ** D, n).astype(float)
    Mc = rng.normal(size=(n, D * D))
    Mc[5] = 0.0                                                   # singular: falls back to / rho
    DvDx = rng.normal(size=(n, D * D))
    xdv, xw = rng.normal(size=(n, D)), rng.uniform(0, 1, n)
    rho_sum, max_q = rng.uniform(0, 2, n), rng.uniform(-1, 1, n)
    start, cnt, w0, cfl = 3, 30, 0.7, 0.25
    ref = _finish_reference(start, cnt, D, w0, True, float(2 ** D), v, H, m, rho, cs, nneigh, Mc, DvDx,
                            xsph, xdv, xw, rho_sum, True, DvDt, max_q, cfl)
    DrhoDt, DxDt = np.zeros(n), np.zeros((n, D))
    votes, where = np.full(4, np.inf), np.full(4, -1, dtype=np.int64)
    DvDx_out, rho_sum_out = DvDx.copy(), rho_sum.copy()
    _sph.finish_nodes(start, cnt, D, w0, True, float(2 ** D), v, H, m, rho, cs, nneigh, Mc, DvDx_out,
                      DrhoDt, DxDt, xsph, xdv, xw, rho_sum_out, True, DvDt, max_q, cfl, votes, where)
    sl = slice(start, start + cnt)
    for a, b in ((DvDx_out[sl], ref[0][sl]), (DrhoDt[sl], ref[1][sl]), (DxDt[sl], ref[2][sl]),
                 (rho_sum_out, ref[3]), (votes, ref[4])):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert np.array_equal(where, ref[5])
    assert np.array_equal(DvDx_out[:start], DvDx[:start]) and np.all(DrhoDt[:start] == 0.0)
    # the prepared pass (what SPH runs): the same bits as the entry point, and run again on
    # the bound views it reads their current values
    fp = _sph.FinishPass(dim=D, w0=w0, correct_gradient=True, min_neighbors=float(2 ** D),
                         xsph=xsph, add_self_density=True, cfl=cfl)
    DrhoDt2, DxDt2 = np.zeros(n), np.zeros((n, D))
    DvDx2, rho_sum2 = DvDx.copy(), rho_sum.copy()
    votes2, where2 = np.full(4, np.inf), np.full(4, -1, dtype=np.int64)
    fp.bind(v, H, m, rho, cs, nneigh, DvDx2, DrhoDt2, DxDt2, DvDt, max_q, Mc=Mc,
            xsph_dv=xdv if xsph else None, xsph_w=xw if xsph else None, rho_sum=rho_sum2)
    fp.run(start, cnt, votes2, where2)
    for a, b in ((DvDx2, DvDx_out), (DrhoDt2, DrhoDt), (DxDt2, DxDt), (rho_sum2, rho_sum_out),
                 (votes2, votes), (where2, where)):
        assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="missing"):
        fp.bind(v, H, m, rho, cs, nneigh, DvDx2, DrhoDt2, DxDt2, DvDt, max_q, rho_sum=rho_sum2)


def _monotone_share(ui, uj, mi, mj, dE):
    """Node i's share of a pair's work dE that moves the two specific energies together
    (numpy, one pair at a time): the colder node takes heating, the hotter one cooling,
    until they are equal; the rest goes in proportion to the masses."""
    if dE == 0.0:
        return None
    # energy that brings the two to a common value, taken by the node that gains or loses
    need = (uj - ui) * (mi if dE > 0 else -mj)  # > 0: i heats first (dE > 0) or j cools
    if dE > 0:
        give_i = min(max(need / dE, 0.0), 1.0) if uj >= ui else 0.0
        rest_i = mi / (mi + mj)
        if uj >= ui:
            return give_i + (1 - give_i) * rest_i
        give_j = min((ui - uj) * mj / dE, 1.0)
        return (1 - give_j) * rest_i
    if uj >= ui:   # cooling, j hotter: j cools first
        give_j = min((uj - ui) * mj / -dE, 1.0)
        return (1 - give_j) * mi / (mi + mj)
    give_i = min((ui - uj) * mi / -dE, 1.0)
    return give_i + (1 - give_i) * mi / (mi + mj)


def _compatible_problem(n, D, seed, density, local_share):
    """Random pairs (a share ``density`` of all, sorted), masses, rates, velocities,
    accelerations, pair accelerations, local flags, and energies from cold (0) to hot,
    some alike, so that every branch of the split is taken."""
    rng = np.random.default_rng(seed)
    pi, pj = (np.ascontiguousarray(a, np.int64) for a in np.triu_indices(n, 1))
    keep = rng.uniform(size=len(pi)) < density
    pi, pj = np.ascontiguousarray(pi[keep]), np.ascontiguousarray(pj[keep])
    m, r0 = rng.uniform(0.5, 1.5, n), rng.normal(size=n)
    v, a_tot = rng.normal(size=(n, D)), rng.normal(size=(n, D))
    pacc = rng.normal(size=(len(pi), D))
    local = (rng.uniform(size=len(pi)) < local_share).astype(np.int8)
    u = np.where(rng.uniform(size=n) < 0.3, 0.0, rng.lognormal(sigma=2.0, size=n))
    return pi, pj, m, r0, v, a_tot, pacc, local, u


def _scalar_compatible(pi, pj, D, m, v, a_tot, r0, pacc, local, hdt, u):
    """The compatible-energy rates pair by pair in the kernel's order of operations (plain
    Python floats, so the same rounding): time-centred velocities of node i once per
    row, the Du/Dt weight (and with ``u`` the monotone blend), node i's share summed over
    its row and added at the row's end, node j's added pair by pair."""
    from math import copysign

    eps, dt = 2.220446049250313e-16, 2.0 * hdt

    def dudt(ri, rj, du):
        sg = copysign(1.0, du)
        a, b = ri * sg, rj * sg
        a = a if a > eps else eps
        b = b if b > eps else eps
        return a / (a + b)

    def monotone(ui, uj, mi, mj, du, ri, rj):
        uji, dE, s = uj - ui, mi * du * dt, abs(ui) + abs(uj)
        if dE == 0.0 or s == 0.0:
            return dudt(ri, rj, du)
        if uji * dE >= 0.0:
            A = uji * mi / dE
            A = 0.0 if A < 0.0 else (1.0 if A > 1.0 else A)
            B = mi / (mi + mj)
            w = A + B * (1.0 - A)
        else:
            A = -uji * mj / dE
            A = 0.0 if A < 0.0 else (1.0 if A > 1.0 else A)
            B = mj / (mi + mj)
            w = (1.0 - A) * (1.0 - B)
        chi = abs(uji) / s
        return chi * w + (1.0 - chi) * dudt(ri, rj, du)

    out = [0.0] * len(m)
    cur, si, mi, vhi = -1, 0.0, 0.0, [0.0] * D
    for k, (i, j) in enumerate(zip(pi.tolist(), pj.tolist())):
        if i != cur:
            if cur >= 0:
                out[cur] += si
            cur, si, mi = i, 0.0, float(m[i])
            vhi = [float(v[i, a]) + hdt * float(a_tot[i, a]) for a in range(D)]
        du = 0.0
        if local[k]:
            for a in range(D):
                du = du - vhi[a] * float(pacc[k, a])
            si += du
            continue
        for a in range(D):
            du = du + ((float(v[j, a]) + hdt * float(a_tot[j, a])) - vhi[a]) * float(pacc[k, a])
        if u is None:
            wi = dudt(float(r0[i]), float(r0[j]), du)
        else:
            wi = monotone(float(u[i]), float(u[j]), mi, float(m[j]), du, float(r0[i]),
                          float(r0[j]))
        si += wi * du
        out[j] += (1.0 - wi) * du * mi / float(m[j])
    if cur >= 0:
        out[cur] += si
    return np.array(out)


@pytest.mark.parametrize("weighting", ["dudt", "monotone"])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compatible_energy_is_the_pair_by_pair_sum_bit_for_bit(dim, weighting):
    # the kernel computes 128 pairs' work and weights ahead of their sums; the rates
    # must be those of one pass pair by pair, to the bit, also where the split takes its
    # special cases: no work (du = 0), both energies 0 (one of them -0.0), equal
    # energies, zero rates (the eps floor)
    n, D = 70, dim
    pi, pj, m, r0, v, a_tot, pacc, local, u = _compatible_problem(n, D, 71 + dim, 0.25, 0.15)
    assert len(pi) > 3 * 128
    r0[::9] = 0.0
    pacc[::13] = 0.0
    u[1], u[2], u[3] = -0.0, 0.0, 0.0
    u[10] = u[11] = u[12]
    hdt = 0.013
    u_arg = u if weighting == "monotone" else None
    out = np.zeros(n)
    _sph.compatible_energy(pi, pj, D, m, v, a_tot, r0, pacc, local, hdt, out, u=u_arg)
    ref = _scalar_compatible(pi, pj, D, m, v, a_tot, r0, pacc, local, hdt, u_arg)
    assert out.tobytes() == ref.tobytes()


@pytest.mark.parametrize("weighting", ["dudt", "monotone"])
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compatible_energy_matches_reference(dim, weighting):
    n, D = 60, dim
    pi, pj, m, r0, v, a_tot, pacc, local, u = _compatible_problem(n, D, 41 + dim, 0.3, 0.2)
    hdt = 0.013
    out = np.zeros(n)
    _sph.compatible_energy(pi, pj, D, m, v, a_tot, r0, pacc, local, hdt, out,
                           u=u if weighting == "monotone" else None)
    vh = v + hdt * a_tot
    du = np.einsum("ka,ka->k", vh[pj] - vh[pi], pacc)
    sg = np.where(du < 0, -1.0, 1.0)
    eps = np.finfo(float).eps
    wgi, wgj = np.maximum(eps, r0[pi] * sg), np.maximum(eps, r0[pj] * sg)
    wi = wgi / (wgi + wgj)
    if weighting == "monotone":
        for k, (i, j) in enumerate(zip(pi, pj)):
            s = abs(u[i]) + abs(u[j])
            w = _monotone_share(u[i], u[j], m[i], m[j], m[i] * du[k] * 2 * hdt)
            if w is not None and s > 0:
                chi = abs(u[i] - u[j]) / s
                wi[k] = chi * w + (1 - chi) * wi[k]
    ref = np.zeros(n)
    loc = local == 1
    np.add.at(ref, pi[loc], -np.einsum("ka,ka->k", vh[pi[loc]], pacc[loc]))
    np.add.at(ref, pi[~loc], (wi * du)[~loc])
    np.add.at(ref, pj[~loc], ((1 - wi) * du * m[pi] / m[pj])[~loc])
    assert np.abs(out - ref).max() <= 1e-12 * np.abs(ref).max()


def test_monotone_split_keeps_a_cold_node_out_of_a_hot_neighbours_cooling():
    """A cooling pair of a cold node (u = 0) and a hot one: the rate split gives the cold
    node half the work and takes it below zero; the monotone split gives it all to the hot
    node, and the pair's thermal energy changes by the same amount either way."""
    pi, pj = np.array([0], np.int64), np.array([1], np.int64)
    m, v = np.ones(2), np.array([[-1.0], [1.0]])          # receding: the pair cools
    a_tot, pacc = np.zeros((2, 1)), np.array([[-1.0]])     # node 0 (left) pushed away
    u, r0 = np.array([0.0, 2.0]), np.zeros(2)
    dt = 0.1
    rates = {}
    for weighting in ("dudt", "monotone"):
        out = np.zeros(2)
        _sph.compatible_energy(pi, pj, 1, m, v, a_tot, r0, pacc, np.zeros(1, np.int8),
                               0.5 * dt, out, u=u if weighting == "monotone" else None)
        rates[weighting] = out
    assert rates["dudt"][0] * dt < 0.0                       # 50/50: the cold node < 0
    assert rates["monotone"][0] == 0.0 and rates["monotone"][1] < 0.0
    assert rates["monotone"].sum() == pytest.approx(rates["dudt"].sum(), rel=1e-14)
    # more work than the hot node holds above the cold one: it cools to the cold node's
    # energy, and the rest is shared by mass
    out = np.zeros(2)
    _sph.compatible_energy(pi, pj, 1, m, 30 * v, a_tot, r0, pacc, np.zeros(1, np.int8),
                           0.5 * dt, out, u=u)
    u1 = u + dt * out
    assert u1[0] < 0.0 and u1[0] == pytest.approx(u1[1], rel=1e-12)


@pytest.mark.parametrize("dim,kernel", [(1, NBSpline(5, 1)), (2, WendlandC4(2)), (3, CubicSpline(3))])
@pytest.mark.parametrize("iso", [False, True], ids=["tensor H", "isotropic H"])
def test_zeroth_moment_sum_matches_reference(dim, kernel, iso):
    n = 60
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 51 + dim, iso)
    moment = np.zeros(n)
    _sph.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H.reshape(n, dim * dim), m,
                           rho, lid, moment)
    r = x[pi] - x[pj]
    gi = np.abs(kernel.grad_w(np.linalg.norm(np.einsum("kab,kb->ka", H[pi], r), axis=1)))
    gj = np.abs(kernel.grad_w(np.linalg.norm(np.einsum("kab,kb->ka", H[pj], r), axis=1)))
    f = np.where(lid[pi] != lid[pj], m[pj] * rho[pi] / (m[pi] * rho[pj]), 1.0)
    ref = np.bincount(pi, gi * f, n) + np.bincount(pj, gj / f, n)
    assert np.any(lid[pi] != lid[pj]) and np.count_nonzero(ref) > n // 2
    assert np.abs(moment - ref).max() <= 1e-12 * ref.max()


def _sph_with_ghosts(two_lists, density_update, xsph):
    """Two jittered 1D gas columns (or one) between reflecting walls, ghosts built."""
    import spheral as sph
    from spheral.physics.hydro import SPH
    from spheral.boundaries import refresh_ghosts
    from _sph_helpers import wall

    W = CubicSpline(1)
    rng = np.random.default_rng(7)
    lists = []
    for k, (a, b) in enumerate([(0.0, 0.5), (0.5, 1.0)] if two_lists else [(0.0, 1.0)]):
        n = 24
        dx = (b - a) / n
        nl = sph.FluidNodeList(f"gas{k}", n=n, dim=1, eos=sph.GammaLawGas(1.4), n_per_h=1.5,
                               kernel_extent=W.kernel_extent)
        nl.position.values[:, 0] = a + (np.arange(n) + 0.5 + rng.uniform(-0.1, 0.1, n)) * dx
        nl.velocity.values[:, 0] = rng.normal(scale=0.1, size=n)
        nl.mass[:] = dx * (1.0 + k)
        nl.mass_density[:] = 1.0 + k
        nl.specific_thermal_energy[:] = rng.uniform(1.0, 2.0, n)
        nl.H.values[...] = 1.0 / (1.5 * dx)
        lists.append(nl)
    db = sph.DataBase(lists)
    hydro = SPH(db, W, density_update=density_update, xsph=xsph)
    walls = [wall((0.0,), (1.0,)), wall((1.0,), (-1.0,))]
    for b in walls:
        hydro.append_boundary(b)
    for p in hydro.pre_subpackages() + [hydro] + hydro.post_subpackages():
        p.initialize_problem_startup(db)
    refresh_ghosts(db, walls)
    db.update_connectivity_map()
    return db, hydro


@pytest.mark.parametrize("two_lists", [False, True], ids=["one list", "two lists"])
@pytest.mark.parametrize("density_update,xsph", [("rigorous_sum", False), ("sum", True)])
def test_evaluation_overwrites_every_derivative_it_leaves_to_zero_on_demand(two_lists,
                                                                           density_update, xsph):
    """The derivative fields SPH marks zero-on-demand are written in full (ghost rows too):
    an evaluation after derivs.zero() gives the same values bit for bit whether the fields
    held NaN or zeros before, and the pair block is claimed, not cleared."""
    import spheral as sph
    from spheral.boundaries import refresh_ghosts

    db, hydro = _sph_with_ghosts(two_lists, density_update, xsph)
    packages = hydro.pre_subpackages() + [hydro] + hydro.post_subpackages()
    assert any(nl.n_ghost for nl in db.node_lists)
    state = sph.State(db, packages)
    derivs = sph.StateDerivatives(db, packages)
    marked = [f for f in derivs.all_fields() if f.zero_on_demand]
    assert {f.name for f in marked} >= {"delta velocity hydro", "delta position",
                                        "velocity gradient", "delta mass density"}

    def evaluate(garbage):
        for f in marked:
            f.overwrite()[...] = garbage
        if len(hydro._pairs):
            hydro._pairs.resize(len(hydro._pairs))[...] = garbage
        for p in packages:
            p.initialize(0.0, 1e-3, db, state, derivs)
        refresh_ghosts(db, hydro.boundaries, state.all_fields())
        derivs.zero()
        assert all(f.zero_pending for f in marked)
        for p in packages:
            p.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
        for p in packages:
            p.finalize_derivatives(0.0, 1e-3, db, state, derivs)
        assert not any(f.zero_pending for f in marked)
        assert not hydro._pairs._zero_pending
        return ({f.name + "|" + f.node_list.name: f.all_values.copy() for f in marked},
                hydro._pairs.values.copy())

    ref, ref_pairs = evaluate(0.0)
    got, got_pairs = evaluate(np.nan)
    assert ref.keys() == got.keys()
    for key in ref:
        assert np.all(np.isfinite(got[key])), key
        np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    assert ref_pairs.shape == (db.connectivity_map.num_pairs, 1)
    np.testing.assert_array_equal(got_pairs, ref_pairs)


@pytest.mark.parametrize("limits", [(-np.inf, np.inf), (-0.1, 0.5)])
def test_gamma_law_passes_match_numpy(limits):
    """The compiled gamma-law pressure and sound speed equal the numpy expressions bit for
    bit, NaN, inf and -0.0 included."""
    from spheral._kernels import _eos

    rng = np.random.default_rng(11)
    rho = rng.uniform(0.1, 2.0, 500)
    eps = rng.normal(size=500)
    eps[::37] = np.nan
    eps[5], eps[6], eps[7] = -0.0, np.inf, -np.inf
    gamma = 5.0 / 3.0
    p = np.empty(500)
    _eos.gamma_law_pressure(rho, eps, gamma - 1.0, limits[0], limits[1], p)
    with np.errstate(invalid="ignore"):
        ref = np.clip((rho * eps) * (gamma - 1.0), *limits)
        ref_c = np.sqrt(np.maximum(eps, 0.0) * (gamma * (gamma - 1.0)))
    np.testing.assert_array_equal(p, ref)
    assert np.array_equal(np.signbit(p), np.signbit(ref))
    c = np.empty(500)
    _eos.gamma_law_sound_speed(eps, gamma * (gamma - 1.0), c)
    np.testing.assert_array_equal(c, ref_c)
    assert np.array_equal(np.signbit(c), np.signbit(ref_c))
    with pytest.raises(ValueError, match="size mismatch"):
        _eos.gamma_law_sound_speed(eps[:-1], 1.0, c)


@pytest.mark.parametrize("policy", ["PressurePolicy", "SoundSpeedPolicy"])
def test_eos_policy_refuses_non_finite_values_and_keeps_the_field(policy):
    import spheral as sph
    from spheral.physics.hydro import policies

    nl = sph.FluidNodeList("gas", n=6, dim=1, eos=sph.GammaLawGas(1.4))
    nl.mass_density[:] = 1.0
    nl.specific_thermal_energy[:] = np.arange(6.0)
    target = sph.Field("pressure" if policy == "PressurePolicy" else "sound speed", nl)
    target[:] = -3.0
    state = sph.State()
    state.enroll(nl.mass_density)
    state.enroll(nl.specific_thermal_energy)
    state.enroll(target, getattr(policies, policy)())
    state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
    good = target.values.copy()
    eos = nl.eos
    ref = np.empty(6)
    (eos.pressure if policy == "PressurePolicy" else eos.sound_speed)(
        nl.mass_density.values, nl.specific_thermal_energy.values, out=ref)
    np.testing.assert_array_equal(good, ref)
    nl.specific_thermal_energy[4] = np.inf
    nl.mass_density[4] = 0.0 if policy == "PressurePolicy" else 1.0   # 0 * inf = NaN
    if policy == "SoundSpeedPolicy":
        nl.specific_thermal_energy[4] = np.nan
    with pytest.raises(sph.NonFiniteError, match=r"node list 'gas'.*first indices \[4\]"):
        state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
    np.testing.assert_array_equal(target.values, good)


def evaluated_energy_policy(two_lists):
    """One derivative evaluation of ``_sph_with_ghosts(two_lists, "rigorous_sum", False)``:
    ``(db, state, derivs, key, policy)`` with the compatible-energy policy and its key."""
    import spheral as sph
    from spheral.boundaries import refresh_ghosts

    db, hydro = _sph_with_ghosts(two_lists, "rigorous_sum", False)
    packages = hydro.pre_subpackages() + [hydro] + hydro.post_subpackages()
    state = sph.State(db, packages)
    derivs = sph.StateDerivatives(db, packages)
    for p in packages:
        p.initialize(0.0, 1e-3, db, state, derivs)
    refresh_ghosts(db, hydro.boundaries, state.all_fields())
    derivs.zero()
    for p in packages:
        p.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
        p.finalize_derivatives(0.0, 1e-3, db, state, derivs)
    (key, policy), = [(k, p) for k, p in state.update_order() if k.startswith("specific thermal")]
    return db, state, derivs, key, policy


def test_compatible_energy_update_is_atomic_over_node_lists():
    """A non-finite energy on the second node list leaves both lists' energies unchanged."""
    import spheral as sph

    db, state, derivs, key, policy = evaluated_energy_policy(two_lists=True)
    eps = [nl.specific_thermal_energy.values.copy() for nl in db.node_lists]
    pairs = derivs["pair-wise accelerations"]
    second = db.node_lists[0].num_nodes
    k = int(np.flatnonzero(pairs.i >= second)[0])
    pairs.values[k] = np.nan
    with pytest.raises(sph.NonFiniteError, match="gas1"):
        policy.update(key, state, derivs, 1e-3, 0.0, 1e-3)
    for nl, e in zip(db.node_lists, eps):
        np.testing.assert_array_equal(nl.specific_thermal_energy.values, e)
    pairs.values[k] = 0.0
    policy.update(key, state, derivs, 1e-3, 0.0, 1e-3)
    assert all(np.all(np.isfinite(nl.specific_thermal_energy.values)) for nl in db.node_lists)
    assert any(not np.array_equal(nl.specific_thermal_energy.values, e)
               for nl, e in zip(db.node_lists, eps))


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_finish_nodes_votes_tie_and_floor(dim):
    # identical nodes: every vote ties and the first node is named, as by a direct
    # comparison of the votes; zero acceleration, divergence and viscosity take the floors
    n, D = 12, dim
    H = np.tile((2.0 * np.eye(D)).reshape(1, D * D), (n, 1))
    v, DvDt = np.zeros((n, D)), np.zeros((n, D))
    m, rho, cs, max_q = np.ones(n), np.full(n, 1.5), np.full(n, 0.7), np.zeros(n)
    nneigh, Mc, DvDx = np.zeros(n), np.zeros((n, D * D)), np.zeros((n, D * D))
    none1, none2 = np.zeros(0), np.zeros((0, D))
    votes, where = np.full(4, np.inf), np.full(4, -1, dtype=np.int64)
    _sph.finish_nodes(2, 8, D, 0.5, False, 0.0, v, H, m, rho, cs, nneigh, Mc, DvDx, np.zeros(n),
                      np.zeros((n, D)), False, none2, none1, none1, False, DvDt, max_q, 0.25,
                      votes, where)
    ref = _finish_reference(2, 8, D, 0.5, False, 0.0, v, H, m, rho, cs, nneigh, Mc, DvDx, False,
                            v, m, m, False, DvDt, max_q, 0.25)
    assert np.array_equal(where, [2, 2, 2, 2]) and np.array_equal(where, ref[5])
    assert np.array_equal(votes, ref[4])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_finish_nodes_is_the_same_on_any_thread_count(dim):
    # 3 x 4096 nodes (runs for three threads): the same outputs, votes and named nodes,
    # also when every vote ties (the first node is named) or a winner sits in a later run
    rng = np.random.default_rng(60 + dim)
    n, D = 3 * 4096 + 11, dim
    start = 5
    H = np.tile((2.0 * np.eye(D)).reshape(1, D * D), (n, 1)) * rng.uniform(0.5, 2.0, (n, 1))
    v, DvDt = rng.normal(size=(n, D)), rng.normal(size=(n, D))
    m, rho, cs = rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 1.5, n)
    max_q, nneigh = rng.uniform(0.0, 0.1, n), np.full(n, 20.0)
    Mc = np.tile(np.eye(D).reshape(1, D * D), (n, 1)) + 0.1 * rng.normal(size=(n, D * D))
    DvDx0 = rng.normal(size=(n, D * D))
    none1, none2 = np.zeros(0), np.zeros((0, D))
    tie = dict(H=np.tile((2.0 * np.eye(D)).reshape(1, D * D), (n, 1)), cs=np.full(n, 0.7),
               DvDt=np.zeros((n, D)), max_q=np.zeros(n), DvDx0=np.zeros((n, D * D)))
    late = dict(cs=cs.copy())
    late["cs"][n - 3] = 10.0                     # the Courant winner in the last run
    for case in ({}, tie, late):
        c = {**dict(H=H, cs=cs, DvDt=DvDt, max_q=max_q, DvDx0=DvDx0), **case}
        runs = []
        for nt in (1, 2, 3):
            DvDx, DrhoDt, DxDt = c["DvDx0"].copy(), np.zeros(n), np.zeros((n, D))
            votes, where = np.full(4, np.inf), np.full(4, -1, dtype=np.int64)
            _sph.finish_nodes(start, n - start, D, 0.5, True, 4.0, v, c["H"], m, rho, c["cs"],
                              nneigh, Mc, DvDx, DrhoDt, DxDt, False, none2, none1, none1, False,
                              c["DvDt"], c["max_q"], 0.25, votes, where, nt)
            runs.append((DvDx, DrhoDt, DxDt, votes, where))
        for r in runs[1:]:
            for a, b in zip(r, runs[0]):
                assert a.tobytes() == b.tobytes()
        if case is tie:
            assert runs[0][4].tolist() == [start] * 3 + [runs[0][4][3]]
        if case is late:
            assert runs[0][4][0] == n - 3


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_sph_pairs_density_check(dim):
    """The pair pass names the first node below n_positive whose density is not > 0 (NaN
    included) and then skips the pairs; nodes from n_positive on are not checked."""
    n = 40
    kernel = WendlandC4(dim)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = _random_problem(dim, n, 41 + dim)
    rng = np.random.default_rng(5)
    G, fshear = rng.normal(size=(n, dim * dim)), rng.uniform(0, 1, n)
    good = _sph_pairs_call(kernel, pi, pj, x, v, H, m, rho, P, cs, om, lid, G, fshear, False)

    def call(rho, n_positive):
        D = dim
        out = [np.zeros((n, D)), np.zeros(n), np.zeros((n, D * D)), np.zeros((n, D * D)),
               np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, D)),
               np.zeros(n), np.zeros((len(pi), D))]
        bad = _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, x, v, H.reshape(n, D * D), m,
                             rho, P, cs, om, lid, 1.0, 1.5, 0.01, False, True, False, fshear,
                             False, G, 0.5, 0.1, 0.0, 4.0, 0.4, False, True, *out, n_positive)
        return bad, out[0]

    bad, DvDt = call(rho, n)
    assert bad == -1
    np.testing.assert_array_equal(DvDt, good["DvDt"])
    for k, value in ((7, 0.0), (31, -1.0), (12, np.nan)):
        r = rho.copy()
        r[k] = value
        r[k + 3] = value
        bad, DvDt = call(r, n)
        assert bad == k
        assert not DvDt.any()                    # zeroed, no pair summed
        assert call(r, k)[0] == -1               # below n_positive only
    with pytest.raises(ValueError, match="n_positive"):
        call(rho, n + 1)


def test_sph_names_node_list_with_nonpositive_density():
    import spheral as sph

    db, hydro = _sph_with_ghosts(True, "integrate", False)
    packages = hydro.pre_subpackages() + [hydro] + hydro.post_subpackages()
    state = sph.State(db, packages)
    derivs = sph.StateDerivatives(db, packages)
    hydro.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
    db.node_lists[1].mass_density[5] = 0.0
    with pytest.raises(sph.PhysicsError, match=r"non-positive mass density on node list\(s\) \['gas1'\]"):
        hydro.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
