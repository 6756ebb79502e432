"""Plant plausible physics bugs one at a time and check that the test suite catches each.

Each bug is a one-line change to the Python layer of the installed package. For each, the
package directory (with its compiled kernels) and the checkout's tests are copied to a
temporary directory, the line is changed there, and the chosen tests run there in a fresh
interpreter, which imports the planted copy. A bug is *caught* when at least one test fails; the script prints one line per
bug and exits 1 if any bug goes unnoticed.

Run:  python benchmarks/plant_bugs.py [--tests PATH ...] [--bug NAME ...]
(default tests: tests/physics tests/integrators tests/boundaries tests/state; about two
minutes per bug on two cores).
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import spheral

# name -> (file inside the package, the exact text, its planted replacement)
BUGS = {
    "srk2-trial-full-dt": (
        "integrators/synchronous_rk2.py",
        "self.update_state(state, derivs, hdt, t, hdt)",
        "self.update_state(state, derivs, dt, t, hdt)"),
    "gradh-omega-dropped": (
        "physics/hydro/sph.py",
        "            x, v, H_data, m, rho, P, cs, omega = ins\n",
        "            x, v, H_data, m, rho, P, cs, omega = ins\n            omega = None\n"),
    "boundary-refresh-skipped": (
        "boundaries/base.py",
        "        self._check_current(s)\n        v = field.all_values\n",
        "        return\n        v = field.all_values\n"),
    "ghost-plan-velocity-skipped": (
        "boundaries/_plan.py",
        "        return _gr.refresh(self.node_plans, fields, Field, FieldList, HFN.position)",
        "        return _gr.refresh(self.node_plans, [f for f in fields if getattr(f, 'name', '')"
        " != 'velocity'], Field, FieldList, HFN.position)"),
    "Cq-halved": (
        "physics/hydro/_passes.py",
        "    options = (kernel.dim, kernel.kind, kernel.norm, Q.Cl, Q.Cq, Q.epsilon2,",
        "    options = (kernel.dim, kernel.kind, kernel.norm, Q.Cl, 0.5 * Q.Cq, Q.epsilon2,"),
    "Cl-halved": (
        "physics/hydro/_passes.py",
        "    options = (kernel.dim, kernel.kind, kernel.norm, Q.Cl, Q.Cq, Q.epsilon2,",
        "    options = (kernel.dim, kernel.kind, kernel.norm, 0.5 * Q.Cl, Q.Cq, Q.epsilon2,"),
    "compatible-increment-sign": (
        "physics/hydro/policies.py",
        "            self._increment.update(state.key(f), state, derivs, multiplier, t, dt)",
        "            self._increment.update(state.key(f), state, derivs, -multiplier, t, dt)"),
    "gradh-omega-dropped-multi-list": (
        "physics/hydro/sph.py",
        "omega = lay.gather_fields(sfields(HFN.omega_gradh))",
        "omega = self._ones(n)"),
    "pressure-doubled-multi-list": (
        "physics/hydro/sph.py",
        "P = lay.gather_fields(sfields(HFN.pressure))",
        "P = 2.0 * lay.gather_fields(sfields(HFN.pressure))"),
    "pressure-doubled": (
        "physics/hydro/sph.py",
        "            x, v, H_data, m, rho, P, cs, omega = ins\n",
        "            x, v, H_data, m, rho, P, cs, omega = ins\n            P = 2.0 * P\n"),
}

DEFAULT_TESTS = ["tests/physics", "tests/integrators", "tests/boundaries", "tests/state"]


def plant(name, tests, root):
    rel, old, new = BUGS[name]
    src = Path(spheral.__file__).parent
    with tempfile.TemporaryDirectory() as tmp:
        # a copy of the checkout's test tree beside a copy of the installed package (with its
        # compiled kernels): pytest puts the copy's root first on sys.path, so the tests
        # import the planted package and nothing of the original tree
        for item in ("pyproject.toml", "conftest.py"):
            if (root / item).exists():
                shutil.copy2(root / item, tmp)
        for item in ("tests", "plugins"):
            if (root / item).exists():
                shutil.copytree(root / item, Path(tmp) / item,
                                ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        dst = Path(tmp) / "spheral"
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
        path = dst / rel
        text = path.read_text()
        if text.count(old) != 1:
            return name, "not planted: the line to change is not in the source once"
        path.write_text(text.replace(old, new))
        env = dict(os.environ, PYTHONPATH=tmp + os.pathsep + os.environ.get("PYTHONPATH", ""))
        check = subprocess.run([sys.executable, "-c", "import spheral; print(spheral.__file__)"],
                               env=env, capture_output=True, text=True, cwd=tmp)
        if not check.stdout.startswith(tmp):
            return name, f"not planted: the copy was not imported ({check.stdout.strip()})"
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-n", "2", "-p", "no:cacheprovider",
               *tests]
        run = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tmp)
        last = (run.stdout.strip().splitlines() or ["(no output)"])[-1]
        return name, ("caught: " if run.returncode != 0 else "MISSED: ") + last


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", nargs="+", default=DEFAULT_TESTS)
    ap.add_argument("--bug", nargs="+", choices=sorted(BUGS), default=sorted(BUGS))
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    missed = 0
    for name in args.bug:
        name, verdict = plant(name, args.tests, root)
        missed += verdict.startswith(("MISSED", "not planted"))
        print(f"{name:<28} {verdict}", flush=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
