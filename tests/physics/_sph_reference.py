"""Plain numpy reference of the SPH pair loop (spheral._kernels._sph.sph_pairs).

Same equations, written pair-vectorised with ``np.add.at``; used to check the compiled
loop to 1e-12.
"""

import numpy as np


def kernel_parts(kernel, x, H, pi, pj):
    D = x.shape[1]
    r = x[pi] - x[pj]
    Hi, Hj = H[pi], H[pj]
    eta_i = np.einsum("kab,kb->ka", Hi, r)
    eta_j = np.einsum("kab,kb->ka", Hj, r)
    ei, ej = np.linalg.norm(eta_i, axis=1), np.linalg.norm(eta_j, axis=1)
    wi, dwi = kernel.w_and_grad(ei)
    wj, dwj = kernel.w_and_grad(ej)
    deti, detj = np.linalg.det(Hi), np.linalg.det(Hj)
    with np.errstate(invalid="ignore", divide="ignore"):
        gi = np.where(ei[:, None] > 0, (dwi * deti / ei)[:, None] * np.einsum("kab,kb->ka", Hi, eta_i), 0.0)
        gj = np.where(ej[:, None] > 0, (dwj * detj / ej)[:, None] * np.einsum("kab,kb->ka", Hj, eta_j), 0.0)
    return r, eta_i, eta_j, ei, ej, wi, wj, wi * deti, wj * detj, gi, gj, deti


def sph_pairs_reference(kernel, pi, pj, x, v, H, m, rho, P, cs, omega_inv, list_id, Cl, Cq, eps2,
                        balsara=False, fshear=None, limiter=False, DvDxQ=None, eta_crit=0.0,
                        eta_fold=1.0, eps_tensile=0.0, n_tensile=4.0, WnPerh=1.0, xsph=False):
    n, D = x.shape
    r, eta_i, eta_j, ei, ej, wi, wj, Wi, Wj, gi, gj, deti = kernel_parts(kernel, x, H, pi, pj)
    vij = v[pi] - v[pj]
    out = {k: np.zeros(n) for k in ("DepsDt", "rho_sum", "wsum", "nneigh", "max_q", "xsph_w")}
    out["DvDt"] = np.zeros((n, D))
    out["xsph_dv"] = np.zeros((n, D))
    out["DvDx"] = np.zeros((n, D, D))
    out["M"] = np.zeros((n, D, D))
    np.add.at(out["wsum"], pi, wi)
    np.add.at(out["wsum"], pj, wj)
    np.add.at(out["nneigh"], pi, 1.0)
    np.add.at(out["nneigh"], pj, 1.0)
    same = list_id[pi] == list_id[pj]
    np.add.at(out["rho_sum"], pi, np.where(same, m[pj] * Wi, 0.0))
    np.add.at(out["rho_sum"], pj, np.where(same, m[pi] * Wj, 0.0))
    fsh = 0.5 * (fshear[pi] + fshear[pj]) if balsara else np.ones(len(pi))
    if limiter:
        G = DvDxQ.reshape(n, D, D)
        gri = np.einsum("ka,ka->k", np.einsum("kab,kb->ka", G[pi], r), r)
        grj = np.einsum("ka,ka->k", np.einsum("kab,kb->ka", G[pj], r), r)
        sg = lambda a: np.where(a < 0, -1.0, 1.0)
        ri = gri / (sg(grj) * np.maximum(1e-30, np.abs(grj)))
        rj = grj / (sg(gri) * np.maximum(1e-30, np.abs(gri)))
        xx = np.minimum(ri, rj)
        phi = np.where(xx > 0, 4 * xx / (1 + xx) ** 2, 0.0)
        emin = np.minimum(ei, ej)
        phi = np.where(emin < eta_crit, phi * np.exp(-((emin - eta_crit) / eta_fold) ** 2), phi)
        vq = vij - 0.5 * phi[:, None] * np.einsum("kab,kb->ka", G[pi] + G[pj], r)
    else:
        vq = vij
    mui = np.einsum("ka,ka->k", vq, eta_i) / (ei * ei + eps2)
    muj = np.einsum("ka,ka->k", vq, eta_j) / (ej * ej + eps2)
    e_i = fsh * (-Cl * cs[pi] * np.minimum(0, mui) + Cq * np.minimum(0, mui) ** 2)
    e_j = fsh * (-Cl * cs[pj] * np.minimum(0, muj) + Cq * np.minimum(0, muj) ** 2)
    QPi, QPj = e_i / rho[pi], e_j / rho[pj]
    np.maximum.at(out["max_q"], pi, rho[pi] * e_i)
    np.maximum.at(out["max_q"], pj, rho[pj] * e_j)
    Pi, Pj = P[pi].copy(), P[pj].copy()
    if eps_tensile:
        f = eps_tensile * (Wi / (deti * WnPerh)) ** n_tensile
        Pi = np.where(Pi < 0, Pi - f * Pi, Pi)
        Pj = np.where(Pj < 0, Pj - f * Pj, Pj)
    Ai = omega_inv[pi] * Pi / rho[pi] ** 2 + 0.5 * QPi
    Aj = omega_inv[pj] * Pj / rho[pj] ** 2 + 0.5 * QPj
    dlt = Ai[:, None] * gi + Aj[:, None] * gj
    np.add.at(out["DvDt"], pi, -m[pj][:, None] * dlt)
    np.add.at(out["DvDt"], pj, m[pi][:, None] * dlt)
    out["pacc"] = -m[pj][:, None] * dlt
    np.add.at(out["DepsDt"], pi, m[pj] * Ai * np.einsum("ka,ka->k", vij, gi))
    np.add.at(out["DepsDt"], pj, m[pi] * Aj * np.einsum("ka,ka->k", vij, gj))
    np.add.at(out["DvDx"], pi, -m[pj][:, None, None] * np.einsum("ka,kb->kab", vij, gi))
    np.add.at(out["DvDx"], pj, -m[pi][:, None, None] * np.einsum("ka,kb->kab", vij, gj))
    np.add.at(out["M"], pi, -m[pj][:, None, None] * np.einsum("ka,kb->kab", r, gi))
    np.add.at(out["M"], pj, -m[pi][:, None, None] * np.einsum("ka,kb->kab", r, gj))
    if xsph:
        wx = 0.5 * (m[pi] / rho[pi] * Wi + m[pj] / rho[pj] * Wj)
        np.add.at(out["xsph_w"], pi, wx)
        np.add.at(out["xsph_w"], pj, wx)
        np.add.at(out["xsph_dv"], pi, -wx[:, None] * vij)
        np.add.at(out["xsph_dv"], pj, wx[:, None] * vij)
    return out


def velocity_gradient_reference(kernel, pi, pj, x, v, H, m, rho, min_neighbors=None,
                                det_tol=1.0e-10):
    """The linearly corrected velocity gradient of spheral._kernels._sph.velocity_gradient.

    ``(DvDx)_i = -sum_j m_j v_ij (x) grad W_ij(h_i)``, ``M_i = -sum_j m_j x_ij (x) grad
    W_ij(h_i)`` (each node's own H, gradient in its own position), then ``DvDx_i M_i^-1``
    where ``|det M_i| > det_tol`` and node i has more than ``min_neighbors`` (default 2^d)
    neighbours, ``DvDx_i / rho_i`` elsewhere. ``H`` is (n, d, d); returns (n, d, d).
    """
    n, D = x.shape
    min_neighbors = 2 ** D if min_neighbors is None else min_neighbors
    r = x[pi] - x[pj]
    vij = v[pi] - v[pj]
    det = np.linalg.det(H)

    def grad(idx, sign):
        e = np.einsum("kab,kb->ka", H[idx], sign * r)
        eta = np.linalg.norm(e, axis=1)
        e2 = np.einsum("kab,kb->ka", H[idx], e)
        f = kernel.grad_w(eta) * det[idx] / np.where(eta > 0.0, eta, 1.0)
        return np.where(eta[:, None] > 0.0, f[:, None] * e2, 0.0)

    gi, gj = grad(pi, 1.0), grad(pj, -1.0)
    DvDx = np.zeros((n, D, D))
    M = np.zeros((n, D, D))
    np.add.at(DvDx, pi, -m[pj][:, None, None] * vij[:, :, None] * gi[:, None, :])
    np.add.at(DvDx, pj, m[pi][:, None, None] * vij[:, :, None] * gj[:, None, :])
    np.add.at(M, pi, -m[pj][:, None, None] * r[:, :, None] * gi[:, None, :])
    np.add.at(M, pj, m[pi][:, None, None] * r[:, :, None] * gj[:, None, :])
    nneigh = np.bincount(pi, minlength=n) + np.bincount(pj, minlength=n)
    good = (np.abs(np.linalg.det(M)) > det_tol) & (nneigh > min_neighbors)
    out = DvDx / rho[:, None, None]
    if np.any(good):
        out[good] = np.einsum("kab,kbc->kac", DvDx[good], np.linalg.inv(M[good]))
    return out
