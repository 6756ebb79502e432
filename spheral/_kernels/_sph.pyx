# SPH pair loops: density sum, and momentum / energy / velocity gradient / viscosity.
#
# This module is the entry point the hydro package imports; the loops live in
#
#   _sph_density.pyx   density_sum, density_nodes (density / grad-h pass), zeroth_moment_sum
#                      (ideal-H moment pass), kernel_values
#   _sph_hydro.pyx     sph_pairs (the hydrodynamics pass)
#   *_avx2.pyx         the density and hydro sources built for AVX2, taken at import where
#                      the processor has it (select_simd, driven by _simd.pyx)
#   _sph_nodes.pyx     finish_nodes (per-node completion), compatible_energy
#   _sph_gradient.pyx  velocity_gradient (the viscosity's start-up velocity gradient)
#   _sph_conduction.pyx conduction (the artificial-conductivity energy rate), heat_conduction
#   _sph_common.pxd    dimension tags, tensor and scalar helpers
#   _sph_kernel.pxd    the analytic kernels evaluated a block of distances at a time
#
# Data layout
# -----------
# Every per-node input and output is a flat array over the *whole* DataBase, in the
# ConnectivityMap's node numbering: node lists in DataBase order, each list's internal
# nodes followed by its ghost nodes (exactly ``np.concatenate([f.all_values for f in
# field_list])``). Vectors are ``(N, D)`` and tensors ``(N, D*D)`` row-major, C-contiguous.
# ``pi``/``pj`` (int64, length npairs) list each interacting pair once; ``pi`` is always an
# internal node, ``pj`` internal or ghost.
#
# Kernels are described by ``(kind, norm)``, the shape functions of ``_kernel_eval.pxd``:
# with eta = |H r|, W = w(eta) det H and grad_r W = w'(eta) det H * H eta / |eta|
# (H symmetric).
#
# How the loops are organised (for speed; the results are the same sums to round-off)
# ------------------------------------------------------------------------------------
# * Each loop exists once per dimension: the loop bodies are fused functions over the
#   tag types _D1/_D2/_D3, whose size fixes D as a compile-time constant, so every loop
#   over vector and tensor components is fully unrolled by the C compiler.
# * Pairs are handled in blocks: geometry first, then the kernel for the whole block in
#   one branch-free loop the compiler packs into SIMD instructions, then the physics.
#   Hot paths have no data-dependent branches (a mispredicted branch per pair costs as
#   much as the arithmetic of a 2D pair).
# * Pairs come sorted by i (ConnectivityMap.pairs), so the pairs of one node i form a run.
#   Node i's sums are kept in locals over the run and added when it ends; only node j
#   is updated in memory per pair. Any pair order gives the same sums (a node may start
#   several runs).
# * Quantities of one node that every pair would recompute (det H, P/(Omega rho^2),
#   1/rho) are computed once per call in a node pass into malloc'd scratch.
#
# Every pair accumulates into both nodes (i and j, ghost or not); values accumulated into
# ghost nodes are meaningless and the Python layer discards or overwrites them. The loops
# hold no Python objects and run without the GIL. The Python layer (spheral.physics.hydro)
# validates shapes, dtypes and contiguity once before calling; the wrappers check only
# that the arrays are large enough for the node and pair counts.
#
# Equations (Owen 2014, "A compatibly differenced total energy conserving form of SPH",
# Int. J. Numer. Meth. Fluids 75, 749; the same forms as Spheral's
# src/SPH/SPHEvaluateDerivatives): with P~_i = P_i / (Omega_i rho_i^2), Pi_i the
# Monaghan-Gingold viscous term of node i in the pair,
#
#   dv_i/dt   = -sum_j m_j [P~_i gW_i + P~_j gW_j + (Pi_i gW_i + Pi_j gW_j)/2]
#   deps_i/dt =  sum_j m_j [P~_i v_ij.gW_i + v_ij.(Pi_i gW_i)/2]
#   (DvDx)_i  = -sum_j m_j v_ij (x) gW_i,     M_i = -sum_j m_j r_ij (x) gW_i
#
# and the pair acceleration a_ij = -m_j [...] (node i's share; node j's is -m_i/m_j a_ij) is
# stored per pair for the compatible energy update.

from spheral._kernels import _sph_density, _sph_hydro
from spheral._kernels import _simd
from spheral._kernels._sph_gradient import velocity_gradient
from spheral._kernels._sph_conduction import conduction, heat_conduction, heat_conduction_pairs
from spheral._kernels._sph_nodes import FinishPass, compatible_energy, finish_nodes

__all__ = ["density_sum", "density_nodes", "zeroth_moment_sum", "kernel_values", "sph_pairs",
           "HydroPass", "run_hydro_pass", "FinishPass",
           "finish_nodes", "compatible_energy", "velocity_gradient", "conduction",
           "heat_conduction", "heat_conduction_pairs", "select_simd", "simd_in_use"]

# the passes that have an AVX2 build: module -> the names this module takes from it
_BUILDS = {"_sph_density": ("density_sum", "density_nodes", "zeroth_moment_sum",
                            "kernel_values"),
           "_sph_hydro": ("sph_pairs", "HydroPass", "run_hydro_pass")}


def select_simd(avx2=True):
    """Choose the builds of the density and hydro passes; returns True if the AVX2 builds
    are in use.

    ``avx2=True`` (the choice at import) takes the builds compiled for AVX2
    (``_sph_density_avx2``, ``_sph_hydro_avx2``) where they were built (x86-64) and the
    processor supports AVX2, else the baseline builds; ``avx2=False`` takes the baseline
    builds. Both give the same results bit for bit; the AVX2 builds are faster (at
    N = 1e5: density pass 10-20%, hydro pass 5-13%). At import the choice is
    SPHERAL_SIMD's; ``spheral._kernels._simd.select`` switches this and the neighbour
    search together.
    """
    import importlib

    global _fast
    chosen = {"_sph_density": _sph_density, "_sph_hydro": _sph_hydro}
    fast = False
    if _simd.use_avx2(avx2):
        try:
            chosen = {name: importlib.import_module(f"spheral._kernels.{name}_avx2")
                      for name in _BUILDS}
            fast = True
        except ImportError:     # not built (not x86-64)
            pass
    g = globals()
    for name, functions in _BUILDS.items():
        for f in functions:
            g[f] = getattr(chosen[name], f)
    _fast = fast
    return fast


def simd_in_use():
    """Whether the AVX2 builds of the density and hydro passes are in use."""
    return _fast


_fast = False
select_simd(_simd.requested())
