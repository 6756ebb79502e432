"""Every script in benchmarks/ runs to its end at a tiny size.

The benchmarks carry the speed targets and the large-N accuracy tables; this keeps them
runnable as the package changes. Each runs in its own interpreter (some patch module
functions while they time them) and must exit with status 0 and print its table.
"""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"

TINY = {
    "bench_boundaries": ["--sizes", "1e3", "--dims", "2", "--steps", "1", "--repeat", "1"],
    "bench_culling": ["--geometry", "planar", "--n", "20", "--time", "0.05", "--repeat", "1"],
    "bench_implicit": ["--nodes", "20", "--time", "0.005", "--repeat", "1", "--scene-n", "40"],
    "bench_integrators": ["--nodes", "20", "--steps", "20", "--repeat", "1"],
    "bench_mpi": ["--steps", "1", "--cases", "tiny"],
    "bench_neighbors": ["--dims", "1", "--repeat", "1", "--h-ratios"],
    "bench_noh": ["--n", "6", "--time", "0.05"],
    "bench_pieces": ["--n", "10", "--steps", "1", "--repeat", "1"],
    "bench_sph": ["--sizes", "1e3", "--dims", "1", "2", "--steps", "1", "--repeat", "1"],
    "bench_state": ["--quick"],
    "bench_step": ["--quick"],
}


def test_every_benchmark_has_a_tiny_case():
    assert sorted(p.stem for p in BENCH.glob("bench_*.py")) == sorted(TINY)


@pytest.mark.parametrize("name", sorted(TINY))
def test_benchmark_runs(name):
    out = subprocess.run([sys.executable, str(BENCH / f"{name}.py"), *TINY[name]],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert len(out.stdout.splitlines()) >= 3, out.stdout


def test_long_stress_runs_at_its_quick_size():
    out = subprocess.run([sys.executable, str(BENCH / "stress_long.py"), "--quick"],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "dE/E" in out.stdout and "sedov planar" in out.stdout


def test_benchmark_only_modules_are_not_shipped():
    """The plain reference loop is built by the benchmarks, not installed with the package."""
    import importlib.util

    assert importlib.util.find_spec("spheral._kernels._sph_baseline") is None
    assert (BENCH / "_plain_pairs.pyx").exists()


def test_every_planted_bug_still_finds_its_line():
    """benchmarks/plant_bugs.py changes exact lines of the package; a refactor that moves
    one would leave its bug unplanted (or planted in code no longer run), so each line
    must occur exactly once in the source it names."""
    import importlib.util

    import spheral

    spec = importlib.util.spec_from_file_location("plant_bugs", BENCH / "plant_bugs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    src = Path(spheral.__file__).parent
    for name, (rel, old, new) in mod.BUGS.items():
        assert (src / rel).read_text().count(old) == 1, name
        assert old != new, name


def test_bench_sph_compares_thread_counts():
    """``bench_sph --threads``: the hydro pass alone and whole steps on each count."""
    out = subprocess.run([sys.executable, str(BENCH / "bench_sph.py"), "--threads", "1", "2",
                          "--sizes", "2e4", "--dims", "1", "--steps", "1", "--repeat", "1"],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "blocked, 2 thread(s)" in out.stdout and "CheapSynchronousRK2" in out.stdout
