"""Throughput of the SPH derivative evaluation: pair interactions per second, 1D/2D/3D.

Run::

    python benchmarks/bench_sph.py [--sizes 1e4 1e5 1e6] [--dims 1 2 3] [--steps 3]
                                   [--repeat 3] [--h-update fixed] [--morton] [--policies]
                                   [--threads 1 2]

For each dimension and size it lays nodes on a jittered lattice of the unit cube with
``n_per_h`` nodes per h (WendlandC4: 4.01 in 1D, 2.6 in 2D, 2.0 in 3D, ~7/20/28
neighbours), random velocities, lattice (row-major) order -- ``--morton`` sorts the nodes
along a Morton curve first -- builds the pair list with ``db.update_connectivity_map`` and
reports, on that pair list:

* ``plain``: ``plain_pairs`` of ``benchmarks/_plain_pairs.pyx`` (a benchmark-only module,
  built on first use by ``benchmarks/_compiled.py``), a plain C loop over the same pairs
  (r_ij, W and grad W for both nodes, equal and opposite accumulation): what the machine
  gives a minimal pair loop at the same moment;
* ``density``: the density / grad-h pair pass, ``_sph.density_sum``;
* ``hydro``: the hydrodynamics pair pass, ``_sph.sph_pairs`` (in a step, the prepared
  ``_sph.HydroPass`` the SPH package runs through ``_sph.run_hydro_pass``);
* the density and hydro passes run their AVX2 builds where the processor has AVX2; the
  baseline builds' rates are printed beside them then;
* ``evaluation``: one full derivative evaluation of the integrator (the packages'
  ``initialize``, ``evaluate_derivatives``, ``finalize_derivatives`` and the zeroing of
  the derivatives: density pass, hydro pass, per-node passes, and everything in Python
  around them);
* SynchronousRK2 steps: time per step per node, split into phases -- neighbour search,
  the four pair passes (density, hydro, the ideal-H zeroth moment of the smoothing scale
  with ``--h-update ideal``, and the compatible-energy pass of the state update; the
  pair passes zero their own accumulators, and with one fluid node list the energy pass
  also applies the energy increment, which the line "counting the energy pass as
  outside" moves back out), the per-node passes (density finish with the equation of
  state, hydro finish and the smoothing-scale node pass), the
  zeroing of the derivatives, the rest of the
  derivative evaluation (Python around the passes, EOS), the rest of the State update
  (the policy loop), the snapshots (copies, refills and restores of the state) and everything
  else (dt, integrator) -- and the fraction of step time outside the neighbour search
  and the pair passes; then each phase's best step (its smallest time over the steps)
  and the outside fraction from those, which other work on the machine moves less.

``--threads 1 2`` instead times (wall clock) the hydro pass alone -- one pass over the pairs,
the schedule of the blocked passes, and the blocked pass on each thread count -- then whole
SynchronousRK2 and CheapSynchronousRK2 steps on each thread count in turn on the same
problem, and prints the speed-ups over the first count and the particle-steps per second.

``--policies`` instead times each update policy of ``State.update`` (and a snapshot
refill) on the state and derivatives of a real step, best of at least 10 calls.

Every time is CPU time of the running thread (``time.thread_time``): for the kernels the
best of at least ``--repeat`` calls and 0.25 s after one uncounted call, for steps the
mean over ``--steps`` after one uncounted step, so that other work on a shared machine
distorts it less than wall time would. Rates are pairs per CPU second on one core.
"""

import argparse
import collections
import contextlib
import functools
import time

import numpy as np

import spheral as sph
from spheral._kernels import _smoothing, _sph, _sph_density, _sph_hydro
from spheral.eos import GammaLawGas
from spheral.kernels import WendlandC4
from spheral.physics.hydro import SPH

NPERH = {1: 4.01, 2: 2.6, 3: 2.0}


@functools.lru_cache(maxsize=None)
def _plain_pairs():
    # the plain C pair loop is a benchmark-only module, built on first use
    import os
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _compiled import load

    return load("_plain_pairs")
_clock = time.thread_time


def build(dim, n_target, h_update="fixed", morton=False, seed=1):
    """A jittered lattice of about ``n_target`` nodes in the unit cube, SPH over it."""
    m = max(2, int(round(n_target ** (1.0 / dim))))
    dx = 1.0 / m
    axes = [(np.arange(m) + 0.5) * dx] * dim
    x = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    x += np.random.default_rng(seed).uniform(-0.05, 0.05, x.shape) * dx
    n = x.shape[0]
    kernel = WendlandC4(dim)
    nodes = sph.FluidNodeList("gas", n=n, dim=dim, eos=GammaLawGas(5 / 3), n_per_h=NPERH[dim],
                              kernel_extent=kernel.kernel_extent)
    nodes.position.values[...] = x
    nodes.H.values[...] = np.eye(dim)[None] / (NPERH[dim] * dx)
    db = sph.DataBase([nodes])
    if morton:
        order = db.update_connectivity_map().order[0]
        nodes.position.values[...] = x[order]
    nodes.mass[:] = dx ** dim
    nodes.mass_density[:] = 1.0
    nodes.specific_thermal_energy[:] = 1.0
    nodes.velocity.values[...] = np.random.default_rng(seed + 1).normal(scale=0.01, size=x.shape)
    hydro = SPH(db, kernel, h_update=h_update)
    for p in hydro.pre_subpackages() + [hydro] + hydro.post_subpackages():
        p.initialize_problem_startup(db)
    return db, hydro, kernel


def best_of(repeat, fn, min_seconds=0.25):
    """Best CPU time of ``fn()`` over at least ``repeat`` calls and ``min_seconds``.

    The first call (page faults, cold caches, a CPU still ramping its clock) is not
    counted; small sizes repeat until ``min_seconds`` have passed.
    """
    fn()
    best, spent, calls = np.inf, 0.0, 0
    while calls < repeat or spent < min_seconds:
        t0 = _clock()
        fn()
        t = _clock() - t0
        best, spent, calls = min(best, t), spent + t, calls + 1
    return best


def kernel_times(db, kernel, repeat):
    """Best CPU seconds of the plain, density and hydro pair loops over the current pairs."""
    nl = db.node_lists[0]
    pi, pj = db.connectivity_map.pairs()
    n, D = nl.num_nodes, nl.dim
    x, v, m = nl.position.all_values, nl.velocity.all_values, nl.mass.all_values
    H = nl.H.all_values.reshape(n, D * D)
    ones, lid = np.ones(n), np.zeros(n, dtype=np.int64)
    z = np.zeros
    acc, w1, w2, w3 = z((n, D)), z(n), z(n), z(n)
    plain = _plain_pairs()
    t_plain = best_of(repeat, lambda: plain.plain_pairs(pi, pj, D, kernel.kind, kernel.norm,
                                                                x, H, m, acc, w1))
    t_dens = best_of(repeat, lambda: _sph.density_sum(pi, pj, D, kernel.kind, kernel.norm, x, H, m,
                                                      lid, w1, w2, w3))
    hydro = hydro_pass(db, kernel)
    t_hydro = best_of(repeat, hydro)
    t_base = None
    if _sph.sph_pairs is not _sph_hydro.sph_pairs:      # the AVX2 builds are in use
        t_base = (best_of(repeat, lambda: _sph_density.density_sum(
                      pi, pj, D, kernel.kind, kernel.norm, x, H, m, lid, w1, w2, w3)),
                  best_of(repeat, lambda: hydro(fn=_sph_hydro.sph_pairs)))
    return t_plain, t_dens, t_hydro, t_base


def hydro_pass(db, kernel):
    """``run(fn=_sph.sph_pairs, **schedule)``: the hydro pair pass over the current pairs of
    ``db``'s one node list (compatible-energy pair accelerations on, no optional feature),
    with the pass's ``blocks``/``ghost_rows``/``nthreads`` keywords passed through."""
    nl = db.node_lists[0]
    pi, pj = db.connectivity_map.pairs()
    n, D = nl.num_nodes, nl.dim
    x, v, m = nl.position.all_values, nl.velocity.all_values, nl.mass.all_values
    H = nl.H.all_values.reshape(n, D * D)
    ones, lid = np.ones(n), np.zeros(n, dtype=np.int64)
    z = np.zeros
    outs = (z((n, D)), z(n), z((n, D * D)), z((n, D * D)), z(1), z(n), z(n), z(n), z((1, D)), z(1),
            z((len(pi), D)))
    args = (pi, pj, D, kernel.kind, kernel.norm, x, v, H, m, ones, ones, ones, ones, lid, 1.0, 1.0,
            0.01, False, False, False, z(1), False, z((1, D * D)), 1.0, 0.2, 0.0, 4.0, 1.0, False,
            True)

    def run(fn=None, **schedule):
        return (fn or _sph.sph_pairs)(*args, *outs, **schedule)

    return run


def wall_best(repeat, fn):
    """Best wall seconds of ``fn()`` over ``repeat`` calls after one warm-up call (the
    threaded passes' time is not the calling thread's CPU time)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


@contextlib.contextmanager
def phase_timers():
    """CPU seconds spent in the functions that make up a step, by phase (nested calls
    are attributed to the innermost phase when reported)."""
    from spheral.database import DataBase
    from spheral.integrators.base import Integrator
    from spheral.state.base import StateBase
    from spheral.state.derivatives import StateDerivatives
    from spheral.state.state import State

    acc = collections.Counter()
    patched = []

    def wrap(owner, name, label):
        f = getattr(owner, name)
        patched.append((owner, name, f))

        @functools.wraps(f)
        def timed(*a, **k):
            t0 = _clock()
            try:
                return f(*a, **k)
            finally:
                acc[label] += _clock() - t0
        setattr(owner, name, timed)

    for name, label in (("density_sum", "density"), ("sph_pairs", "hydro"),
                        ("run_hydro_pass", "hydro"),
                        ("compatible_energy", "energy"), ("finish_nodes", "nodes"),
                        ("density_nodes", "nodes"), ("zeroth_moment_sum", "moment")):
        if hasattr(_sph, name):
            wrap(_sph, name, label)
    wrap(_smoothing, "smoothing_nodes", "nodes")
    wrap(DataBase, "update_connectivity_map", "neighbours")
    wrap(Integrator, "compute_derivatives", "evaluation")
    wrap(StateDerivatives, "zero", "zeroing")
    wrap(State, "update", "update")
    wrap(StateBase, "copy_state", "snapshots")
    wrap(StateBase, "copy_state_from", "snapshots")   # the reused snapshots of the integrators
    wrap(StateBase, "copy_changes_from", "snapshots")  # stage snapshots of declared hook writes
    wrap(StateBase, "assign", "snapshots")
    wrap(Integrator, "step", "step")
    try:
        yield acc
    finally:
        for owner, name, f in reversed(patched):
            setattr(owner, name, f)


def bench(dim, n_target, steps, repeat, h_update, morton):
    from spheral.integrators.synchronous_rk2 import SynchronousRK2

    db, hydro, kernel = build(dim, n_target, h_update, morton)
    nl = db.node_lists[0]
    n = nl.n_internal
    t_nb = best_of(repeat, db.update_connectivity_map)
    npairs = db.connectivity_map.num_pairs
    t_plain, t_dens, t_hydro, t_base = kernel_times(db, kernel, repeat)

    integ = SynchronousRK2(db, [hydro], dt_max=1e-4)
    integ.step(1.0)                                       # warm-up: buffers, first votes
    each = []                                             # the phases of every step
    with phase_timers() as ph:
        for _ in range(steps):
            before = collections.Counter(ph)
            integ.step(1.0)
            each.append(collections.Counter({k: ph[k] - before[k] for k in ph}))
    evals = integ.derivative_evaluations_per_step * steps
    step = ph["step"] / steps
    per = collections.Counter({k: v / steps for k, v in ph.items()})  # absent phases are 0
    # each phase's best step: less of other work on a shared machine than the mean
    best = collections.Counter({k: min(e[k] for e in each) for k in ph})
    best["other"] = min(e["step"] - e["neighbours"] - e["evaluation"] - e["update"]
                        - e["snapshots"] for e in each)
    deriv_rest = (per["evaluation"] - per["density"] - per["hydro"] - per["moment"]
                  - per["nodes"] - per["zeroing"])
    update_rest = per["update"] - per["energy"]
    other = step - per["neighbours"] - per["evaluation"] - per["update"] - per["snapshots"]
    pair_loops = per["density"] + per["hydro"] + per["moment"] + per["energy"]
    outside = step - per["neighbours"] - pair_loops
    eval_rate = npairs * evals / ph["evaluation"]

    rate = lambda t: npairs / t
    print(f"\n{dim}D  N = {n}  pairs = {npairs} ({2 * npairs / n:.1f} neighbours per node)  "
          f"neighbour search {t_nb * 1e3:.1f} ms")
    print(f"  pair loops, pairs/s    plain {rate(t_plain):.3g}   density {rate(t_dens):.3g}   "
          f"hydro {rate(t_hydro):.3g}   (hydro/plain {t_plain / t_hydro:.2f})"
          + ("" if t_base is None else f"   baseline builds (no AVX2): density "
                                           f"{rate(t_base[0]):.3g}, hydro {rate(t_base[1]):.3g}"))
    print(f"  derivative evaluation  {per['evaluation'] / integ.derivative_evaluations_per_step * 1e3:.2f} ms"
          f" = {eval_rate:.3g} pairs/s")
    print(f"  step {step * 1e3:.2f} ms = {step / n * 1e9:.0f} ns per node; phases (ms per step):")
    parts = (("neighbours", per["neighbours"]), ("density pass", per["density"]),
             ("hydro pass", per["hydro"]), ("moment pass", per["moment"]),
             ("energy pass", per["energy"]),
             ("node passes", per["nodes"]), ("zeroing derivatives", per["zeroing"]),
             ("rest of evaluation", deriv_rest), ("rest of State.update", update_rest),
             ("snapshots", per["snapshots"]), ("other", other))
    print("   " + "  ".join(f"{k} {v * 1e3:.2f} ({100 * v / step:.0f}%)" for k, v in parts))
    print(f"  outside neighbour search and pair passes: {100 * outside / step:.1f}% of step time "
          f"({100 * (outside + per['energy']) / step:.1f}% counting the energy pass as outside)")
    b_eval_rest = (best["evaluation"] - best["density"] - best["hydro"] - best["moment"]
                   - best["nodes"] - best["zeroing"])
    b_outside_parts = (("node passes", best["nodes"]), ("zeroing derivatives", best["zeroing"]),
                       ("rest of evaluation", b_eval_rest),
                       ("rest of State.update", best["update"] - best["energy"]),
                       ("snapshots", best["snapshots"]), ("other", best["other"]))
    b_pairs = best["neighbours"] + best["density"] + best["hydro"] + best["moment"] + best["energy"]
    b_outside = sum(v for _, v in b_outside_parts)
    print(f"  best step of each phase (ms): neighbour search and pair passes {b_pairs * 1e3:.2f}; "
          + "  ".join(f"{k} {v * 1e3:.2f}" for k, v in b_outside_parts)
          + f"; outside {100 * b_outside / (b_outside + b_pairs):.1f}%")
    return dict(dim=dim, n=n, npairs=npairs, plain=rate(t_plain), density=rate(t_dens),
                hydro=rate(t_hydro), evaluation=eval_rate, step_ns_per_node=step / n * 1e9,
                outside=outside / step)


def policy_times(dim, n_target, h_update, morton, repeat):
    """Best CPU time of each update policy and of a state refill, on a real step's data.

    The State and derivatives of a SynchronousRK2 half-step update are kept; before every
    timed call the state is refilled from a snapshot of them, so each policy sees the same
    inputs (and hot caches: these are lower bounds of the in-step times).
    """
    from spheral.integrators.synchronous_rk2 import SynchronousRK2

    db, hydro, kernel = build(dim, n_target, h_update, morton)
    integ = SynchronousRK2(db, [hydro], dt_max=1e-4)
    integ.step(1.0)
    seen = {}
    update_state = SynchronousRK2.update_state

    def keep(self, state, derivs, multiplier, t, dt):
        seen.setdefault("args", (state, derivs, multiplier, t, dt))
        return update_state(self, state, derivs, multiplier, t, dt)

    SynchronousRK2.update_state = keep
    try:
        integ.step(1.0)
    finally:
        SynchronousRK2.update_state = update_state
    state, derivs, multiplier, t, dt = seen["args"]
    snap = state.copy()
    snap.copy_state()

    def timed(fn):
        best = np.inf
        for _ in range(max(repeat, 10)):
            state.copy_state_from(snap)
            t0 = _clock()
            fn()
            best = min(best, _clock() - t0)
        state.copy_state_from(snap)
        return best

    print(f"\n{dim}D  N = {db.node_lists[0].n_internal}: update policies, best of "
          f"{max(repeat, 10)} (ms)")
    print(f"  State.update {timed(lambda: state.update(derivs, multiplier, t, dt)) * 1e3:.3f}")
    for key, policy in state.update_order():
        ms = timed(lambda: policy.update(key, state, derivs, multiplier, t, dt)) * 1e3
        print(f"    {key:32s} {type(policy).__name__:28s} {ms:.3f}")
    print(f"  refill of a snapshot (copy_state_from) {timed(lambda: snap.copy_state_from(state)) * 1e3:.3f}")


def thread_scaling(dim, n_target, steps, repeat, h_update, counts):
    """Wall seconds per step of SynchronousRK2 and CheapSynchronousRK2 on each thread count
    of ``counts``, in turn on the same problem (best of ``repeat`` rounds), and the speed-up
    over the first count. The step's results are the same on every count."""
    from spheral._kernels import _pair_blocks
    from spheral.physics.hydro._layout import layout_of
    from spheral.integrators import CheapSynchronousRK2, SynchronousRK2

    # the hydro pass alone: one pass over the pairs, and blocked on each thread count
    db, hydro, kernel = build(dim, n_target, h_update)
    cm = db.update_connectivity_map()
    lay = layout_of(db, cm)
    t_sched = wall_best(repeat, lambda: _pair_blocks.pair_blocks(*lay.pairs(), lay.ghost_rows()))
    blocks, ghost = lay.blocks(), lay.ghost_rows()
    run = hydro_pass(db, kernel)
    t_one = wall_best(repeat, run)
    print(f"\n{dim}D  N = {db.node_lists[0].n_internal}  hydro pass, wall ms (best of {repeat}): "
          f"one pass over the pairs {t_one * 1e3:.2f}; schedule (pair_blocks, once per step) "
          f"{t_sched * 1e3:.2f}")
    if blocks is None:
        print("  (too few pairs to block)")
    else:
        first = None
        for c in counts:
            t = wall_best(repeat, lambda: run(blocks=blocks, ghost_rows=ghost, nthreads=c))
            first = t if first is None else first
            print(f"  blocked, {c} thread(s) {t * 1e3:.2f}  = {t / t_one:.3f} of the one pass, "
                  f"speed-up {first / t:.2f}")

    out = {}
    for cls in (SynchronousRK2, CheapSynchronousRK2):
        db, hydro, kernel = build(dim, n_target, h_update)
        n = db.node_lists[0].n_internal
        integ = cls(db, [hydro], dt_max=1e-4)
        integ.step(1.0)                                   # warm-up
        best = {c: float("inf") for c in counts}
        for _ in range(repeat):
            for c in counts:
                sph.set_num_threads(c)
                t0 = time.perf_counter()
                for _ in range(steps):
                    integ.step(1.0)
                best[c] = min(best[c], (time.perf_counter() - t0) / steps)
        base = best[counts[0]]
        print(f"\n{dim}D  N = {n}  {cls.name}, wall seconds per step (best of {repeat} x "
              f"{steps} steps per count):")
        for c in counts:
            print(f"  {c} thread(s)  {best[c]:.4f} s  = {n / best[c]:.3g} particle-steps/s  "
                  f"speed-up {base / best[c]:.2f}")
        out[cls.name] = best
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5])
    ap.add_argument("--dims", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--h-update", default="fixed", choices=("fixed", "ideal", "integrate"))
    ap.add_argument("--morton", action="store_true", help="sort the nodes along a Morton curve")
    ap.add_argument("--policies", action="store_true",
                    help="time each update policy on a real step's data instead")
    ap.add_argument("--threads", type=int, nargs="+", default=None,
                    help="compare whole steps on these thread counts instead (wall time)")
    a = ap.parse_args()
    if a.threads:
        for dim in a.dims:
            for n in a.sizes:
                thread_scaling(dim, int(n), a.steps, a.repeat, a.h_update, a.threads)
        return
    if a.policies:
        for dim in a.dims:
            for n in a.sizes:
                policy_times(dim, int(n), a.h_update, a.morton, a.repeat)
        return
    rows = [bench(dim, int(n), a.steps, a.repeat, a.h_update, a.morton)
            for dim in a.dims for n in a.sizes]
    print("\n dim        N      pairs   plain/s  density/s   hydro/s  eval/s   ns/node/step  outside")
    for r in rows:
        print(f"  {r['dim']}D {r['n']:>8d} {r['npairs']:>10d}  {r['plain']:8.3g}  {r['density']:8.3g}  "
              f"{r['hydro']:8.3g}  {r['evaluation']:8.3g}  {r['step_ns_per_node']:10.0f}   "
              f"{100 * r['outside']:5.1f}%")


if __name__ == "__main__":
    main()
