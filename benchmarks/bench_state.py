"""Cost of State.update per policy and per node, against plain numpy ``f += m * df``.

Both sides do the same arithmetic on the same fields in one run: ``n_policies`` scalar and
vector fields, each with an IncrementState and one ``delta`` derivative. The numpy side is
the loop a user would write by hand (``f += m * df`` per field, which allocates ``m * df``).

Targets: overhead ratio under 1.5x at 10^5 nodes, and under 20 us per policy at 100 nodes.

Run: ``python benchmarks/bench_state.py [--quick]``
"""

import argparse
import time

import numpy as np

import spheral as sph


def _setup(n, n_policies, dim=3):
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    state, derivs = sph.State(), sph.StateDerivatives()
    pairs = []
    rng = np.random.default_rng(0)
    for k in range(n_policies):
        shape = () if k % 2 == 0 else (dim,)
        f = sph.Field(f"q{k}", nl, shape)
        df = sph.Field(f"delta q{k}", nl, shape)
        f[:] = rng.normal(size=f.values.shape)
        df[:] = rng.normal(size=df.values.shape)
        state.enroll(f, sph.IncrementState())
        derivs.enroll(df)
        pairs.append((f.values, df.values))
    return state, derivs, pairs


def _time(fn, number):
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def _best_pair(a, b, repeat, number):
    """Best time of ``a`` and of ``b``, measured alternately so both see the same load."""
    ta = tb = np.inf
    for _ in range(repeat):
        ta = min(ta, _time(a, number))
        tb = min(tb, _time(b, number))
    return ta, tb


def run(sizes=(100, 10_000, 100_000), n_policies=8, repeat=15):
    rows = []
    for n in sizes:
        state, derivs, pairs = _setup(n, n_policies)
        m = 1e-3
        number = max(3, int(2e6 / (n * n_policies)))

        def ours():
            state.update(derivs, m, 0.0, m)

        def numpy_loop():
            for f, df in pairs:
                f += m * df

        ours()  # resolve and cache the policy order
        t_ours, t_np = _best_pair(ours, numpy_loop, repeat, number)
        rows.append((n, t_ours, t_np))
    print(f"State.update with {n_policies} IncrementState policies (scalar and 3-vector fields)")
    print(f"{'nodes':>8} {'State.update':>14} {'numpy f+=m*df':>14} {'ratio':>7} {'us/policy':>10} {'ns/node/policy':>15}")
    for n, t_ours, t_np in rows:
        print(f"{n:>8} {t_ours*1e6:>12.1f}us {t_np*1e6:>12.1f}us {t_ours/t_np:>7.2f} "
              f"{t_ours*1e6/n_policies:>10.2f} {t_ours*1e9/(n*n_policies):>15.2f}")
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats")
    args = p.parse_args(argv)
    run(repeat=5 if args.quick else 15)


if __name__ == "__main__":
    main()
