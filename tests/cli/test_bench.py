"""The work-precision benchmark (`spheral bench`, `spheral.bench`): rows, ranking, plots."""

import json
from pathlib import Path

import pytest
from test_cli import is_png, run

from spheral import bench, plugins
from spheral.errors import SceneError
from spheral.integrators import SynchronousRK2

OSC = bench.Case("osc", "oscillator", n=(4, 8), cfl=(0.05, 0.2),
                 integrators=("ForwardEuler", "SynchronousRK2"), field="position",
                 targets=(1e-2, 1e-3))


def test_grid_nests_integrator_n_cfl_and_gives_implicit_methods_one_courant_factor():
    case = bench.Case("sod", "sod", n=(100, 200), cfl=(0.1, 0.2),
                      integrators=("SynchronousRK2", "BackwardEuler"))
    assert bench.grid(case) == [
        ("SynchronousRK2", 100, 0.1), ("SynchronousRK2", 100, 0.2),
        ("SynchronousRK2", 200, 0.1), ("SynchronousRK2", 200, 0.2),
        ("BackwardEuler", 100, None), ("BackwardEuler", 200, None)]
    # given explicitly, Courant factors apply to every integrator
    assert ("BackwardEuler", 100, 0.3) in bench.grid(case, cfl=[0.3])
    # a scene without a cfl option gets none
    cond = bench.Case("c", "conduction", n=(50,), cfl=(0.1,), integrators=("BackwardEuler",))
    assert bench.grid(cond) == [("BackwardEuler", 50, None)]


def test_every_suite_case_runs_scenes_options_that_exist():
    from spheral import scenes

    for name in bench.SUITES:
        for case in bench.suite(name):
            cls = scenes.get(case.scene)
            declared = set(cls.option_names())
            assert set(case.options) <= declared, case
            assert case.targets, case
            for integ, n, cfl in bench.grid(case):
                assert integ in cls.option("integrator").choices
                assert n is None or "n" in declared
                assert cfl is None or "cfl" in declared
    with pytest.raises(Exception, match="unknown benchmark suite"):
        bench.suite("nope")


def test_full_suite_offers_every_registered_integrator_plugins_included():
    class PluginRK2(SynchronousRK2):
        pass

    plugins.register("spheral.integrators", "PluginRK2", PluginRK2, override=True)
    try:
        sod = next(c for c in bench.suite("full") if c.label == "sod")
        names = bench.integrators_for(sod)
        assert names[:8] == ("ForwardEuler", "SynchronousRK2", "CheapSynchronousRK2",
                             "PredictorCorrector", "Verlet", "SynchronousRK4",
                             "BackwardEuler", "CVODEIntegrator")
        assert "PluginRK2" in names
        # and the scene accepts it and runs it
        row = bench.run_one("sod", {"integrator": "PluginRK2", "n": 40, "goal_time": 0.02})
        assert row["status"] == "ok" and row["integrator"] == "PluginRK2", row
    finally:
        plugins.unregister("spheral.integrators", "PluginRK2")
    assert "PluginRK2" not in bench.integrators_for(sod)


def test_run_one_row_fields_come_from_the_run(oscillator_scene):
    row = bench.run_one("oscillator", {"integrator": "SynchronousRK2", "n": 4, "cfl": 0.1})
    assert row["status"] == "ok"
    assert (row["integrator"], row["n"], row["cfl"], row["nodes"]) == ("SynchronousRK2", 4, 0.1, 4)
    # goal 0.5 at dt = 0.1/omega = 0.05: 10 steps, two evaluations each
    assert row["steps"] == 10 and row["derivative_evaluations"] == 20
    assert row["wall_s"] > 0 and row["reached_goal_time"] is True
    assert 0 < row["errors"]["position"]["L1"] < 1e-2


def test_a_failed_run_is_a_row_and_a_bad_option_is_refused(oscillator_scene):
    row = bench.run_one("oscillator", {"integrator": "NoSuchIntegrator", "n": 4})
    assert row["status"] == "failed" and "NoSuchIntegrator" in row["error"]
    with pytest.raises(SceneError, match="nope"):
        bench.run_one("oscillator", {"nope": 1})


def test_rank_and_pareto():
    rows = [{"case": "osc", "status": "ok", "integrator": i, "n": n, "cfl": None,
             "wall_s": w, "field": "position", "errors": {"position": {"L1": e}}}
            for i, n, w, e in [("A", 1, 1.0, 1e-1), ("A", 2, 2.0, 1e-3), ("B", 1, 0.5, 1e-2),
                               ("B", 2, 3.0, 1e-3), ("B", 3, 4.0, 2e-3)]]
    assert [x[1:3] for x in bench.rank(rows, OSC, 1e-2)] == [("B", 1), ("A", 2)]
    assert [x[1:3] for x in bench.rank(rows, OSC, 1e-4)] == []
    text = bench.ranking_text(rows, [OSC])
    assert "osc: L1(position) <= 0.01\n  1. B" in text
    assert "4.00x the fastest" in text            # A reaches 1e-2 in 2.0 s, B in 0.5 s
    assert "<= 0.001\n  1. A" in text and "1.50x the fastest" in text
    tight = bench.ranking_text(rows, [bench.Case("osc", "oscillator", targets=(1e-4,))])
    assert "<= 0.0001\n  no run reaches it\n  not reached by: A, B" in tight
    pts = [(r["wall_s"], r["errors"]["position"]["L1"]) for r in rows if r["integrator"] == "B"]
    assert bench.pareto(pts) == [(0.5, 1e-2), (3.0, 1e-3)]


def test_cases_write_json_ranking_and_plots(tmp_path, oscillator_scene):
    rows = bench.run_cases([OSC], progress=None)
    assert [(r["integrator"], r["n"], r["cfl"]) for r in rows] == [
        (i, n, c) for i in ("ForwardEuler", "SynchronousRK2") for n in (4, 8) for c in (0.05, 0.2)]
    paths = bench.write_results(rows, [OSC], tmp_path, suite_name="test")
    doc = json.loads(Path(paths["json"]).read_text())
    assert doc["suite"] == "test" and doc["cases"][0]["targets"] == [1e-2, 1e-3]
    assert {"platform", "python", "cores_available", "threads"} <= set(doc["machine"])
    for r in doc["runs"]:
        assert {"scene", "integrator", "n", "cfl", "wall_s", "steps",
                "derivative_evaluations", "errors"} <= set(r)
    # the second-order method reaches the tight target and the first-order one does not
    text = Path(paths["ranking"]).read_text()
    tight = text[text.index("<= 0.001"):]
    assert "1. SynchronousRK2" in tight and "not reached by: ForwardEuler" in tight
    assert paths["plots"] == [str(tmp_path / "wp-osc.png")]
    is_png(paths["plots"][0])


def test_cli_bench_on_a_plugin_scene(tmp_path, capsys, oscillator_scene):
    code, out, err = run(capsys, "bench", "--scenes", "oscillator", "--integrators",
                         "ForwardEuler,SynchronousRK2", "--n", "3", "5", "--out", str(tmp_path))
    assert code == 0, err
    rows = json.loads((tmp_path / "bench.json").read_text())["runs"]
    assert [(r["integrator"], r["n"]) for r in rows] == [
        ("ForwardEuler", 3), ("ForwardEuler", 5), ("SynchronousRK2", 3), ("SynchronousRK2", 5)]
    assert all(r["steps"] > 0 and r["wall_s"] > 0 and "position" in r["errors"] for r in rows)
    # second order beats first order at the same resolution
    assert rows[2]["errors"]["position"]["L1"] < rows[0]["errors"]["position"]["L1"]
    assert out.count("oscillator ") == 4          # one progress line per run
    assert (tmp_path / "ranking.txt").exists()
    is_png(tmp_path / "wp-oscillator.png")


def test_cli_bench_quick_subset_of_the_conduction_case(tmp_path, capsys):
    code, out, err = run(capsys, "bench", "--quick", "--scenes", "conduction", "--n", "50",
                         "--integrators", "SynchronousRK2,BackwardEuler", "--no-plot",
                         "--out", str(tmp_path))
    assert code == 0, err
    rows = json.loads((tmp_path / "bench.json").read_text())["runs"]
    assert [(r["case"], r["integrator"], r["cfl"]) for r in rows] == [
        ("conduction", "SynchronousRK2", None), ("conduction", "BackwardEuler", None)]
    assert "conduction: L1(specific thermal energy) <= 0.0003" in out
    assert not list(tmp_path.glob("*.png"))


def test_cli_bench_failures_set_the_exit_status_and_are_reported(tmp_path, capsys,
                                                               monkeypatch):
    # a Courant factor of 2 blows the tube up (without the domain rule, which would retry
    # its steps until they hold): that run fails, and the others are kept
    import spheral as sph

    monkeypatch.setattr(sph.Integrator, "domain_tolerance", None)
    code, out, _ = run(capsys, "bench", "--scenes", "sod", "--quick", "--n", "200",
                         "--integrators", "ForwardEuler", "--cfl", "0.25", "2",
                         "--no-plot", "--out", str(tmp_path))
    assert code == 1
    rows = json.loads((tmp_path / "bench.json").read_text())["runs"]
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "below dt_min" in rows[1]["error"]
    assert "1 runs failed: ForwardEuler n=200 cfl=2.0" in out


@pytest.mark.parametrize("argv, message", [
    (["--scenes", "no-such-scene"], "no-such-scene"),
    (["--scenes", "conduction", "--cfl", "0.1"], "has no 'cfl' option"),
])
def test_cli_bench_usage_errors(tmp_path, capsys, argv, message):
    code, out, err = run(capsys, "bench", "--quick", *argv, "--out", str(tmp_path))
    assert code == 2 and message in err


def test_cli_bench_checks_its_output_directory_first(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    code, out, err = run(capsys, "bench", "--quick", "--out", str(f))
    assert code == 2 and "not a directory" in err and "sod" not in out


def test_a_run_over_its_budget_is_stopped_and_larger_ones_skipped(oscillator_scene):
    case = bench.Case("osc", "oscillator", n=(4, 8), cfl=(0.05,), integrators=("ForwardEuler",),
                      field="position", targets=(1.0,))
    rows = bench.run_cases([case], progress=None, max_seconds=0.0)
    assert [r["status"] for r in rows] == ["stopped", "skipped"]
    assert "budget of 0 s" in rows[0]["error"] and rows[0]["reached_goal_time"] is False
    text = bench.ranking_text(rows, [case])
    assert "no run reaches it" in text              # a stopped run is not ranked
    assert "1 runs used up their budget: ForwardEuler n=4" in text
    assert "1 runs were skipped after that: ForwardEuler n=8" in text


def test_cli_bench_target_error_replaces_every_case_target(tmp_path, capsys):
    code, out, err = run(capsys, "bench", "--quick", "--scenes", "conduction", "--n", "50",
                         "--integrators", "SynchronousRK2", "--target-error", "0.5",
                         "--no-plot", "--out", str(tmp_path))
    assert code == 0, err
    assert "conduction: L1(specific thermal energy) <= 0.5\n  1. SynchronousRK2" in out
    assert "<= 0.0003" not in out


def test_cli_bench_refuses_an_integrator_a_case_does_not_take_before_running(tmp_path, capsys):
    code, out, err = run(capsys, "bench", "--quick", "--integrators", "NoSuchIntegrator",
                         "--out", str(tmp_path))
    assert code == 2 and "does not accept the integrator(s) ['NoSuchIntegrator']" in err
    assert "sod " not in out and not (tmp_path / "bench.json").exists()


def test_a_build_failure_is_a_failed_row_not_the_end_of_the_benchmark(oscillator_scene):
    class Broken(SynchronousRK2):
        def __init__(self, *args, **kwargs):
            raise RuntimeError("cannot be built")

    plugins.register("spheral.integrators", "BrokenRK2", Broken, override=True)
    try:
        case = bench.Case("sod", "sod", n=(40,), cfl=(0.25,),
                          integrators=("BrokenRK2", "SynchronousRK2"), targets=(1.0,))
        rows = bench.run_cases([case], progress=None)
    finally:
        plugins.unregister("spheral.integrators", "BrokenRK2")
    assert [r["status"] for r in rows] == ["failed", "ok"]
    assert "cannot be built" in rows[0]["error"]


def test_rows_are_kept_as_they_come_and_budgets_skip_only_larger_n(oscillator_scene):
    case = bench.Case("osc", "oscillator", n=(8, 4), cfl=(0.05,), integrators=("ForwardEuler",),
                      field="position", targets=(1.0,))
    kept = []
    bench.run_cases([case], progress=None, max_seconds=0.0, rows=kept)
    # n = 8 ran out of time; n = 4 is smaller, so it runs (and runs out of time too)
    assert [(r["n"], r["status"]) for r in kept] == [(8, "stopped"), (4, "stopped")]


def test_a_plugin_implicit_integrator_gets_one_courant_factor():
    from spheral.integrators import BackwardEuler

    class MyImplicit(BackwardEuler):
        pass

    plugins.register("spheral.integrators", "MyImplicit", MyImplicit, override=True)
    try:
        assert bench.is_implicit("MyImplicit") and not bench.is_implicit("SynchronousRK2")
        case = bench.Case("sod", "sod", n=(40,), cfl=(0.1, 0.2), integrators=("MyImplicit",))
        assert bench.grid(case) == [("MyImplicit", 40, None)]
    finally:
        plugins.unregister("spheral.integrators", "MyImplicit")
