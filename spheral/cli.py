"""The ``spheral`` command.

::

    spheral run SCENE|FILE.toml [scene options] [--goal-time T] [--out DIR] ...
    spheral restart FILE [--goal-time T] [--out DIR] ...
    spheral redivide FILE --ranks K [--out OUT]
    spheral scenes [-v]
    spheral plugins [--group GROUP]
    spheral bench [--quick] [--scenes A,B] [--integrators X,Y] [--n N ...] [--cfl C ...] [--out DIR]
    spheral --version

``spheral run SCENE --help`` lists the scene's own options (``--n``, ``--integrator``,
``--kernel``, ``--cfl``, ``--dim`` ... whatever the scene declares); ``--set key=value``
sets any of them too. A run prints progress and run statistics, and writes into ``--out``
(default ``./spheral-<scene>``): ``summary.json``, ``profiles.png`` (numerical profiles
against the analytic solution), ``final.h5`` (the final state, see
:mod:`spheral.io.snapshot`) and, with ``--restart-every K``, restart files under
``restart/`` that ``spheral restart`` continues from.

Exit status: 0 success, 1 the run failed (one line naming what failed; ``--debug`` shows
the traceback), 2 bad usage (unknown scene, option or value), 3 stopped on request
(SIGTERM, ``--max-wall``) with a restart file written.
"""

import argparse
import math
import os
import sys
import traceback
import warnings

from ._run_guard import (EXIT_STOPPED, StopRequests, UsageError, clear_old_run,
                         failure_comm, leave_together, prepare_out, wall_budget,
                         write_failed_state)
from ._summary import build_summary, write_summary
from ._summary import one_line as _one_line

__all__ = ["main", "write_summary", "run_problem"]

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2
EXIT_SIGPIPE = 141          # 128 + SIGPIPE: the reader of the output went away


def _version():
    from . import __version__

    return __version__


# ---------------------------------------------------------------------------------------
# parsers
# ---------------------------------------------------------------------------------------

def _common_run_flags(p):
    p.add_argument("--goal-time", type=float, metavar="T",
                   help="time to advance to (default: the scene's goal time)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (default: ./spheral-<scene> for run; the run's own "
                        "directory for restart)")
    p.add_argument("--restart-every", type=int, metavar="K",
                   help="write a restart file every K cycles and at the end (0: never)")
    p.add_argument("--snapshot-every", type=int, metavar="K",
                   help="write an HDF5 snapshot every K cycles (0: never)")
    p.add_argument("--redistribute-every", type=int, metavar="K",
                   help="under mpiexec, divide the nodes between the ranks again as they lie "
                        "every K cycles (0: never, the default)")
    p.add_argument("--max-steps", type=int, metavar="N", help="stop after N steps")
    p.add_argument("--max-wall", metavar="HH:MM[:SS]",
                   help="wall-clock budget: near its end the run writes a restart file and "
                        f"stops with exit status {EXIT_STOPPED} (as on SIGTERM)")
    p.add_argument("--no-plot", action="store_true", help="do not write profiles.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", action="store_true", help="print only the result lines")
    p.add_argument("--debug", action="store_true", help="show tracebacks of failures")


def _option_flag(name):
    return "--" + name.replace("_", "-")


_ALIASES = {"dim": ("--dimension",), "dimension": ("--dim",)}


def _run_parser(scene_name=None, options=()):
    p = argparse.ArgumentParser(
        prog="spheral run",
        description="Run a scene (built-in, plugin, or TOML file) to its goal time and write "
                    "summary.json, profiles.png and final.h5 into --out.",
        epilog="Scene options come from the scene: see `spheral run SCENE --help` or "
               "`spheral scenes -v`.")
    p.add_argument("scene", metavar="SCENE|FILE.toml",
                   help="scene name (see `spheral scenes`) or a TOML scene file")
    _common_run_flags(p)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a scene option (repeatable)")
    p.add_argument("--overwrite", action="store_true",
                   help="reuse an --out that holds an earlier run: its outputs are removed "
                        "first")
    taken = set(p._option_string_actions)
    options = [o for o in options if _option_flag(o.name) not in taken]
    if options:
        g = p.add_argument_group(f"options of scene {scene_name!r}")
        for o in options:
            flags = [_option_flag(o.name)]
            if o.name.replace("_", "-") != o.name:
                flags.append("--" + o.name)
            flags += [a for a in _ALIASES.get(o.name, ()) if a not in flags and
                      not any(a == _option_flag(x.name) for x in options)]
            flags = [f for f in flags if f not in taken]
            choices = f" {{{', '.join(map(str, o.choices))}}}" if o.choices else ""
            g.add_argument(*flags, dest=f"opt:{o.name}", metavar=o.name.upper(), default=None,
                           help=f"{o.help} (default {o.default!r}){choices}")
    return p


def _restart_parser():
    p = argparse.ArgumentParser(
        prog="spheral restart",
        description="Continue a `spheral run` from one of its restart files.")
    p.add_argument("file", metavar="FILE", help="restart file (restart/<scene>_cycleNNNNNN.h5)")
    _common_run_flags(p)
    return p


def _main_parser():
    p = argparse.ArgumentParser(
        prog="spheral",
        description="spheral: smoothed particle hydrodynamics with Spheral's "
                    "State/StateDerivatives/update-policy model.")
    p.add_argument("--version", action="version", version=f"spheral {_version()}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of failures")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("run", help="run a scene (see `spheral run --help`)", add_help=False)
    sub.add_parser("restart", help="continue a run from a restart file", add_help=False)
    d = sub.add_parser(
        "redivide", help="move a restart to another rank count: gather a divided run's "
                         "files into one serial file, or divide a file between K ranks",
        description="Rewrites a restart for K MPI ranks: the per-rank files of a divided "
                    "run are gathered into one serial file (K = 1), and a serial file (or a "
                    "gathered set) is divided between K ranks as spheral.parallel."
                    "distribute divides nodes. `mpiexec -n K spheral restart OUT` continues "
                    "from the result.")
    d.add_argument("file", metavar="FILE", help="restart file: the logical name of a divided "
                   "run's set (restart/<scene>_cycleNNNNNN.h5) or a serial file")
    d.add_argument("--ranks", type=int, required=True, metavar="K", help="rank count to write for")
    d.add_argument("--out", metavar="OUT", help="logical name of the file(s) to write "
                   "(default, for K = 1 only: FILE, which no file of a divided run's set uses)")
    s = sub.add_parser("scenes", help="list the available scenes and their options")
    s.add_argument("-v", "--verbose", action="store_true", help="also list each scene's options")
    pl = sub.add_parser("plugins", help="list installed plugins (entry points)")
    pl.add_argument("--group", help="only this entry-point group")
    b = sub.add_parser("bench", help="work-precision benchmark: run time against error of "
                                     "scenes, integrators, resolutions and Courant factors",
                       description="Runs a suite of scenes x integrators x resolutions x Courant "
                                   "factors and writes bench.json, one plot of error against "
                                   "wall time per scene (wp-*.png) and ranking.txt (which "
                                   "integrator reaches the target error fastest). See "
                                   "spheral.bench for the suites.")
    b.add_argument("--quick", action="store_true",
                   help="the quick suite (sod, planar noh, conduction; under two minutes) "
                        "instead of the full one")
    b.add_argument("--scenes", default=None,
                   help="comma-separated case labels or scene names of the suite (a scene "
                        "outside it runs with its defaults)")
    b.add_argument("--integrators", default=None,
                   help="comma-separated integrator names (default: the suite's; for a scene "
                        "outside it, the scene's default)")
    b.add_argument("--n", type=int, nargs="+", default=None,
                   help="resolutions (default: the suite's, else the scene's default)")
    b.add_argument("--cfl", type=float, nargs="+", default=None,
                   help="Courant factors (default: the suite's, else the scene's default)")
    b.add_argument("--repeat", type=int, default=1,
                   help="runs per point, keeping the least wall time (default 1)")
    b.add_argument("--max-run-seconds", type=float, default=None,
                   help="stop a run after this much wall time and skip the larger n of its "
                        "integrator and Courant factor (default 20 quick, 60 full)")
    b.add_argument("--target-error", type=float, default=None,
                   help="the L1 error the ranking asks for, in every case (default: each "
                        "case's own)")
    b.add_argument("--out", metavar="DIR", default="spheral-bench",
                   help="output directory (default ./spheral-bench)")
    b.add_argument("--no-plot", action="store_true", help="write no plots")
    b.add_argument("--debug", action="store_true", help="show tracebacks of failures")
    return p


# ---------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------

def main(argv=None):
    """Entry point of the ``spheral`` command; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    ranks = failure_comm()
    try:
        return _dispatch(argv)
    except SystemExit as exc:  # argparse: --help, --version, usage errors
        code = exc.code
        return code if isinstance(code, int) else (EXIT_OK if code is None else EXIT_USAGE)
    except UsageError as exc:
        print(f"spheral: error: {exc}", file=sys.stderr)
        leave_together(ranks, exc)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("spheral: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``spheral scenes | head``): stop quietly, as a process
        # killed by SIGPIPE does, and keep the interpreter's final flush from failing too
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_SIGPIPE
    except Exception as exc:
        if debug:
            traceback.print_exc()
        print(f"spheral: failed: {_one_line(exc)}", file=sys.stderr)
        leave_together(ranks, exc)
        return EXIT_FAILURE


def _dispatch(argv):
    command = next((a for a in argv if not a.startswith("-")), None)
    if command in ("run", "restart"):
        i = argv.index(command)
        before, rest = argv[:i], argv[i + 1:]
        if "--debug" in before and "--debug" not in rest:
            rest.append("--debug")
        if any(a in ("--version",) for a in before):
            _main_parser().parse_args(before)
        return (_cmd_run if command == "run" else _cmd_restart)(rest)
    args = _main_parser().parse_args(argv)
    if args.command is None:
        _main_parser().print_help()
        return EXIT_USAGE
    if args.command == "scenes":
        return _cmd_scenes(args)
    if args.command == "redivide":
        from ._redivide import cmd_redivide

        return cmd_redivide(args)
    if args.command == "plugins":
        return _cmd_plugins(args)
    if args.command == "bench":
        return _cmd_bench(args)
    raise UsageError(f"unknown command {args.command!r}")  # pragma: no cover


# ---------------------------------------------------------------------------------------
# run
# ---------------------------------------------------------------------------------------

def _scene_options(spec):
    """(name, options) of a scene name or file, without building it."""
    from . import scenes
    from .errors import SceneError

    try:
        if scenes.is_scene_file(spec):
            s = scenes.load(spec)
            return s.name, tuple(s.options), s
        obj = scenes.get(spec)
    except SceneError as exc:
        raise UsageError(str(exc)) from None
    return spec, scenes.scene_options(obj), None


def _parse_set(items, options):
    out = {}
    names = [o.name for o in options]
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set expects KEY=VALUE, got {item!r}")
        if names and key not in names and key.replace("-", "_") in names:
            key = key.replace("-", "_")       # the spelling the flags accept too
        if names and key not in names:
            raise UsageError(f"--set {key}: the scene has no option {key!r}; its options: {names}")
        out[key] = value
    return out


def _cmd_run(argv):
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("scene", nargs="?")
    known, _ = pre.parse_known_args([a for a in argv if a not in ("-h", "--help")])
    if known.scene is None or known.scene.startswith("-"):
        _run_parser().parse_args(argv)  # prints help for -h, or the usage error
        raise UsageError("spheral run: missing SCENE (see `spheral scenes`)")
    name, options, _ = _scene_options(known.scene)
    parser = _run_parser(name, options)
    args, extra = parser.parse_known_args(argv)
    if extra:
        flags = [_option_flag(o.name) for o in options]
        raise UsageError(f"scene {name!r} has no option {extra[0]!r}; its options: "
                         f"{flags or 'none'} (and the general flags of `spheral run --help`)")
    values = {o.name: getattr(args, f"opt:{o.name}") for o in options
              if getattr(args, f"opt:{o.name}", None) is not None}
    values.update(_parse_set(args.set, options))
    if args.goal_time is not None and "goal_time" in [o.name for o in options]:
        values.setdefault("goal_time", args.goal_time)
    from . import scenes
    from .errors import SceneError

    try:
        scene = scenes.load(known.scene, **values)
    except SceneError as exc:
        raise UsageError(str(exc)) from None
    _check_flags(args)
    out = args.out or os.path.join(os.getcwd(), f"spheral-{_safe(scene.name)}")
    clear_old_run(os.path.abspath(out), args.overwrite)
    return run_problem(scene, out, args, argv=["run", *argv])


def _check_flags(args):
    for flag in ("restart_every", "snapshot_every", "max_steps", "redistribute_every"):
        v = getattr(args, flag)
        if v is not None and v < 0:
            raise UsageError(f"--{flag.replace('_', '-')} must be >= 0, got {v}")
    if args.goal_time is not None and not (math.isfinite(args.goal_time) and args.goal_time > 0):
        raise UsageError(f"--goal-time must be a positive number, got {args.goal_time}")
    args.max_wall_seconds = wall_budget(getattr(args, "max_wall", None))


def _safe(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name)) or "scene"


def _is_root():
    from . import parallel

    return parallel.rank == 0


def _say(args, *lines):
    if not getattr(args, "quiet", False) and _is_root():
        for line in lines:
            print(line, flush=True)


def run_problem(scene, out, args, argv=(), restart_file=None, restart_meta=None):
    """Build ``scene``, advance it, and write the outputs into ``out``.

    Used by ``spheral run`` and ``spheral restart``; returns the exit status (0, or raises).
    """
    from .controller import Controller
    from .errors import SceneError

    from .errors import PluginError, ValidationError

    out = prepare_out(os.path.abspath(out))
    try:
        problem = scene.build()
    except (SceneError, PluginError, ValidationError) as exc:
        # the options chose something that does not exist or is out of range
        raise UsageError(f"scene {scene.name!r} cannot be built: {exc}") from None
    from . import parallel

    meta = restart_meta or {}
    redistribute_every = (args.redistribute_every if args.redistribute_every is not None
                          else meta.get("redistribute_every", 0))
    if parallel.size > 1:
        # each rank owns part of the nodes (a restart then gives each rank the nodes of
        # its file)
        parallel.distribute(problem.db)
        problem.integrator.redistribute_every = redistribute_every or 0
    goal = args.goal_time if args.goal_time is not None else meta.get("goal_time",
                                                                       problem.goal_time)
    outputs = dict(problem.outputs or {})
    restart_every = args.restart_every if args.restart_every is not None else meta.get(
        "restart_every", outputs.get("restart_every", 0))
    snapshot_every = args.snapshot_every if args.snapshot_every is not None else meta.get(
        "snapshot_every", outputs.get("snapshot_every", 0))
    plot = (not args.no_plot) and bool(meta.get("plot", outputs.get("plot", True)))
    if plot and not _have_matplotlib():
        # checked before the run, which then succeeds without its picture
        print("spheral run: matplotlib is not installed, so no profiles.png is written "
              "(pip install 'pyspheral[plot]'; --no-plot silences this)", file=sys.stderr)
        plot = False
    name = _safe(scene.name)
    choices = _resolved_options(scene, problem.info)
    if restart_file is not None and _is_root():
        _warn_if_scene_resolves_otherwise(scene, meta.get("scene_choices"), choices,
                                          restart_file)
    metadata = {"scene": scene.spec(), "scene_choices": choices, "goal_time": goal, "out": out,
                "plot": plot, "restart_every": restart_every or 0,
                "snapshot_every": snapshot_every or 0,
                "redistribute_every": redistribute_every or 0, "argv": list(argv)}
    integ = problem.integrator
    n_nodes = (integ.db.n_internal if parallel.size == 1 else
               int(parallel.allreduce_sum(integ.db.n_internal)) // (
                   1 if integ.db.node_lists and integ.db.node_lists[0].divided
                   else parallel.size))
    _say(args, f"spheral {_version()}: scene {scene.name!r} "
               f"{_fmt_params(scene.params, choices)}, "
               f"{n_nodes} nodes, {type(integ).__name__}, goal t={goal:g}"
               + (f", restarting from {restart_file}" if restart_file else ""))
    ctrl = Controller(integ, restart_step=restart_every or None,
                      restart_base=os.path.join(out, "restart", name),
                      progress=not args.no_progress, metadata=metadata,
                      snapshot_step=snapshot_every or None,
                      snapshot_base=os.path.join(out, "snapshots", name),
                      print_stats=not args.quiet, restore=restart_file)
    status, error = "ok", None
    files = {}
    stops = StopRequests(getattr(args, "max_wall_seconds", None))
    ctrl.stop_request = stops
    try:
        with stops:
            ctrl.advance(goal, max_steps=args.max_steps)
    except Exception as exc:
        error = exc
    error = _failure_anywhere(problem.db, error)
    if error is not None:
        status = "failed"
        files = write_failed_state(ctrl, out)
        # and what the run wrote before it failed
        files["restarts"] = [f for f in ctrl.restart_files if f != files.get("failed_state")]
        files["snapshots"] = list(ctrl.snapshot_files)
    if error is None and ctrl.stopped:
        status = "stopped"
        files = {"restart": ctrl.restart_of_this_cycle()}
        summary = build_summary(ctrl, problem, scene, status=status, files=files,
                                goal_time=goal)
        summary["stopped_by"] = ctrl.stopped
        if _is_root():
            write_summary(os.path.join(out, "summary.json"), summary)
        print(f"spheral run: stopped by {ctrl.stopped} at cycle {ctrl.cycle}, t={ctrl.time:.6g}; "
              f"restart file {files['restart']} (continue with: spheral restart "
              f"{files['restart']})", file=sys.stderr)
        return EXIT_STOPPED
    if error is None:
        try:
            files = _write_outputs(ctrl, problem, scene, out, plot)
        except Exception as exc:  # outputs failing is a failure of the run
            error = exc
        error = _failure_anywhere(problem.db, error)
        if error is not None:
            status = "failed"
    summary = build_summary(ctrl, problem, scene, status=status, error=error, files=files,
                            goal_time=goal)
    if _is_root():
        write_summary(os.path.join(out, "summary.json"), summary)
    if error is not None:
        if getattr(args, "debug", False):
            traceback.print_exception(error)
        kept = (f"; the state at the start of the failed step is in "
                f"{files['failed_state']}, which `spheral restart` continues"
                if files.get("failed_state") else "")
        print(f"spheral run: failed: {_one_line(error)} (summary: "
              f"{os.path.join(out, 'summary.json')}{kept})", file=sys.stderr)
        return EXIT_FAILURE
    _print_result(args, summary, out)
    return EXIT_OK


def _failure_anywhere(db, error):
    """``error``, or on a problem divided between MPI ranks the failure of another rank
    (every rank calls this at the same points: the summary's collective steps must then
    be taken by every rank or by none)."""
    from .boundaries.distributed import domain_boundary
    from .errors import SpheralError

    if domain_boundary(db) is None:
        return error
    from . import parallel

    said = parallel.comm.allgather(None if error is None else _one_line(error))
    if error is None:
        for rank, what in enumerate(said):
            if what is not None:
                return SpheralError(f"MPI rank {rank} failed: {what}")
    return error


def _have_matplotlib():
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _fmt_params(params, resolved=None):
    """The options as ``(k=v, ...)``; an option left to its default (None) shows the value
    the scene resolved it to (:func:`_resolved_options`), when the scene reports it."""
    if not params:
        return ""
    resolved = resolved or {}
    return "(" + ", ".join(f"{k}={resolved[k] if v is None and k in resolved else v}"
                           for k, v in params.items()) + ")"


def _write_outputs(ctrl, problem, scene, out, plot):
    files = {}
    t = ctrl.time
    extra = {}
    profiles = None
    if problem.profiles is not None:
        import numpy as np

        from . import parallel

        with parallel.gathered(problem.db):
            # the whole problem's profiles on every rank, copied out of the gathered fields
            profiles = {k: (tuple(None if a is None else np.array(a) for a in v)
                            if isinstance(v, tuple) else np.array(v))
                        for k, v in problem.profiles(problem.db, t).items()}
        extra["profile x"] = profiles["x"]
        for k, v in profiles.items():
            if k != "x" and isinstance(v, tuple) and v[1] is not None:
                extra[f"exact {k}"] = v[1]
    from .io.restart import rank_path

    files["final_state"] = ctrl.write_snapshot(rank_path(os.path.join(out, "final.h5")),
                                               extra=extra)
    if plot and profiles is not None and _is_root():
        from .plotting import plot_profiles

        n = problem.info.get("n", problem.db.n_internal)
        files["plot"] = plot_profiles(
            profiles, os.path.join(out, "profiles.png"),
            title=f"{scene.name}: n={n}, {type(ctrl.integrator).__name__}, t={t:.4g}",
            xlabel=problem.info.get("xlabel") or (
                "r" if "geometry" in problem.info or (problem.db.dim or 1) > 1 else "x"))
    files["restarts"] = list(ctrl.restart_files)
    files["snapshots"] = [f for f in ctrl.snapshot_files if f != files["final_state"]]
    if files["snapshots"] and os.path.exists(ctrl.series_file):
        files["series"] = ctrl.series_file          # the snapshots for ParaView / VisIt
    return files


def _print_result(args, summary, out):
    if not _is_root():
        return
    errs = summary["errors"]
    if errs:
        print("L1 error: " + ", ".join(f"{k} {v['L1']:.4e}" for k, v in errs.items()
                                      if v.get("L1") is not None), flush=True)
    print(f"time: {summary['wall_s']:.3f} s wall ({summary['startup_s']:.3f} s start-up), "
          f"{summary['steps']} steps, {summary['steps_per_s']:.1f} steps/s, t={summary['time']:.6g}",
          flush=True)
    files = summary["files"]
    written = [os.path.join(out, "summary.json")]
    written += [files[k] for k in ("plot", "final_state") if files.get(k)]
    if files.get("restarts"):
        written.append(f"{len(files['restarts'])} restart file(s), last {files['restarts'][-1]}")
    _say(args, "wrote " + ", ".join(written))


# ---------------------------------------------------------------------------------------
# restart
# ---------------------------------------------------------------------------------------

def _resolved_options(scene, info):
    """The values a scene reports in ``problem.info`` for its options left to their
    defaults (None), as plain JSON scalars: what a restart file records of the choices the
    scene made, and what the run header shows for those options."""
    params = getattr(scene, "params", None) or {}
    out = {}
    for k, v in (info or {}).items():
        if k not in params or params[k] is not None:
            continue
        if getattr(v, "shape", None) == () and hasattr(v, "item"):
            v = v.item()
        if v is None or isinstance(v, (str, bool, int, float)):
            out[str(k)] = v
    return out


def _differs(a, b):
    return a != b and not (isinstance(a, float) and isinstance(b, float)
                           and math.isnan(a) and math.isnan(b))


def _warn_if_scene_resolves_otherwise(scene, recorded, choices, restart_file):
    """Warn when the scene rebuilt for a restart resolves an option left to its default
    otherwise (say after an upgrade) than the run that wrote the file did."""
    if not isinstance(recorded, dict) or not recorded:
        return
    changed = [(k, recorded[k], choices[k]) for k in sorted(recorded)
               if k in choices and _differs(recorded[k], choices[k])]
    if changed:
        from .errors import SpheralWarning

        what = ", ".join(f"{k}={new!r} where the run had {old!r}" for k, old, new in changed)
        warnings.warn(SpheralWarning(
            f"spheral restart: scene {scene.name!r} rebuilt for {restart_file} reports {what}: "
            "the continuation does not use the scheme of the run that wrote the file"),
            stacklevel=2)


def rebuild_scene(spec):
    """The Scene a restart file's ``metadata["scene"]`` describes."""
    from . import scenes
    from .errors import RestartError
    from .scenes import toml as toml_scenes

    kind = spec.get("kind")
    options = spec.get("options", {})
    if kind == "entry_point":
        return scenes.load(spec["name"], **options)
    if kind == "toml":
        return toml_scenes.load_text(spec["text"], spec.get("path", "<restart>"), **options)
    raise RestartError(f"restart metadata describes a scene of unknown kind {kind!r}")


def _read_on_every_rank(path):
    """This rank's restart file; under MPI every rank learns of another's failure to read
    its own (it would otherwise wait for that rank in the set-up)."""
    from . import parallel
    from .boundaries.distributed import agreed
    from .errors import RestartError
    from .io.restart import read_restart

    with agreed(parallel.comm if parallel.size > 1 else None,
                lambda r, what: RestartError(f"MPI rank {r}: {what}")):
        try:
            return read_restart(path)
        except RestartError:
            raise
        except Exception as exc:
            raise RestartError(f"restart file {path!r} cannot be read: "
                               f"{type(exc).__name__}: {exc}") from exc


def _cmd_restart(argv):
    from .errors import RestartError

    args = _restart_parser().parse_args(argv)
    _check_flags(args)
    restart = _read_on_every_rank(args.file)
    meta = restart.metadata
    if "scene" not in meta:
        raise RestartError(
            f"restart file {restart.path!r} does not record its scene (it was not written by "
            "`spheral run`); continue it from the script that built the problem with "
            "Controller(integrator, restore=FILE)")
    scene = rebuild_scene(meta["scene"])
    # by default the run directory that holds the restart file (OUT/restart/FILE), not the
    # directory recorded in the file: a copied run must not write into the original
    here = os.path.dirname(os.path.abspath(args.file))
    out = args.out or (os.path.dirname(here) if os.path.basename(here) == "restart" else here)
    return run_problem(scene, out, args, argv=["restart", *argv], restart_file=args.file,
                       restart_meta=meta)


# ---------------------------------------------------------------------------------------
# scenes, plugins
# ---------------------------------------------------------------------------------------

def _cmd_scenes(args):
    from . import scenes
    from .errors import SceneError

    names = scenes.names()
    if not names:
        print("no scenes are installed (entry-point group 'spheral.scenes')")
        return EXIT_OK
    width = max(len(n) for n in names)
    for n in names:
        try:
            obj = scenes.get(n)
        except SceneError as exc:
            print(f"{n:<{width}}  (cannot be loaded: {_one_line(exc)})")
            continue
        print(f"{n:<{width}}  {getattr(obj, 'description', '') or ''}")
        if args.verbose:
            for o in scenes.scene_options(obj):
                choices = f" {{{', '.join(map(str, o.choices))}}}" if o.choices else ""
                print(f"{'':<{width}}    {_option_flag(o.name):<18} {o.default!r:<22} "
                      f"{o.help}{choices}")
    print("\nrun one with: spheral run NAME [--option value ...]; a TOML file works too")
    return EXIT_OK


def _cmd_plugins(args):
    from . import plugins

    try:
        rows = plugins.describe(args.group)
    except Exception as exc:
        raise UsageError(str(exc)) from None
    clashes = plugins.clashes(args.group)
    if not rows:
        print("no plugins found" + (f" in group {args.group!r}" if args.group else ""))
        return EXIT_OK
    headers = ("group", "name", "distribution", "version", "value")
    table = [headers] + [tuple(str(getattr(r, h)) for h in headers) for r in rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(headers))]
    for i, r in enumerate(table):
        line = "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
        if i and (r[0], r[1]) in clashes:
            line += "  [clash]"
        print(line)
    if clashes:
        print(f"\n{len(clashes)} name(s) are offered by more than one distribution: a name "
              "spheral itself provides loads spheral's own (with a warning), any other fails "
              "to load until one is uninstalled; each distribution's object stays reachable "
              "as DISTRIBUTION:NAME")
    return EXIT_OK


# ---------------------------------------------------------------------------------------
# bench
# ---------------------------------------------------------------------------------------

def _bench_cases(args):
    """The cases ``spheral bench`` runs, from the suite and ``--scenes``, and the
    ``--integrators`` names (None: each case's own)."""
    import dataclasses

    from . import bench, scenes
    from .errors import SceneError

    cases = bench.suite("quick" if args.quick else "full")
    if args.scenes is not None:
        wanted = [s for s in args.scenes.split(",") if s]
        chosen = []
        for w in wanted:
            mine = [c for c in cases if w in (c.label, c.scene)]
            if not mine:
                try:
                    scenes.get(w)
                except SceneError as exc:
                    raise UsageError(str(exc)) from None
                mine = [bench.Case(w, w, integrators=(None,), field=None)]
            chosen.extend(c for c in mine if c not in chosen)
        cases = tuple(chosen)
    wanted = [s for s in (args.integrators or "").split(",") if s]
    for c in cases:
        declared = bench.scene_options(c.scene)
        for opt, given in (("integrator", args.integrators), ("n", args.n), ("cfl", args.cfl)):
            # over the whole suite a Courant factor goes to the scenes that take one (as
            # bench.grid does); a scene chosen by name must take what is asked of it
            if given and opt not in declared and (args.scenes is not None or opt != "cfl"):
                raise UsageError(f"scene {c.scene!r} has no {opt!r} option")
        choices = declared["integrator"].choices if wanted else None
        refused = [w for w in wanted if choices and w not in choices]
        if refused:
            raise UsageError(f"scene {c.scene!r} does not accept the integrator(s) {refused}; "
                             f"it takes {list(choices)}")
    if args.target_error is not None:
        cases = tuple(dataclasses.replace(c, targets=(args.target_error,)) for c in cases)
    return cases, wanted or None


def _cmd_bench(args):
    """Run the work-precision suite (or the chosen part of it) and write its results."""
    from . import bench

    cases, integrators = _bench_cases(args)
    out = prepare_out(args.out)
    name = "quick" if args.quick else "full"
    budget = bench.BUDGETS[name] if args.max_run_seconds is None else args.max_run_seconds
    rows = []
    try:
        bench.run_cases(cases, integrators=integrators, n=args.n, cfl=args.cfl,
                        repeat=args.repeat, max_seconds=budget, rows=rows,
                        progress=lambda line: print(line, flush=True))
    finally:
        # what was measured is written even when the benchmark is interrupted
        paths = bench.write_results(rows, cases, out, plots=not args.no_plot, suite_name=name)
    print()
    print(paths["ranking_text"], end="")
    print(f"wrote {paths['json']}, {paths['ranking']}"
          + (f" and {len(paths['plots'])} plots" if paths["plots"] else ""))
    if paths["plot_error"]:
        print(f"no plots: {paths['plot_error']}")
    failed = sum(r["status"] == "failed" for r in rows)
    if failed:
        print(f"{failed} of {len(rows)} runs failed (their errors are in bench.json)")
    return EXIT_FAILURE if failed else EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
