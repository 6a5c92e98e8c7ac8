"""frictwin: co-simulation and digital-twin components for mechanical systems with friction.

Exit codes: 0 success, 1 a run that did not reach its stop time or a comparison above
tolerance, 2 a mistake in the input (the message names the file and the field), 130
interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from components.core.version import package_version
from orchestrator.errors import RunIncomplete, UserError
from orchestrator.paths import FMU_DIR, ROOT


def _exported(args: argparse.Namespace, suffix: str):
    """The scenario to export with the command line's overrides, and the checked output path."""
    from orchestrator import load_scenario
    from orchestrator.cosim.run.scenario import apply_overrides

    out = Path(args.output)
    if out.suffix != suffix:
        raise UserError(f"-o {out}: the output must be a {suffix} file")
    s = load_scenario(args.scenario)
    apply_overrides(s, **_overrides(args))
    return s, out


def _export_ssp(args: argparse.Namespace) -> int:
    from orchestrator.interop import ssp_export as ssp

    s, out = _exported(args, ".ssp")
    fmi = args.fmi or (3 if args.ssp_version == "2.0" else 2)
    version = args.ssp_version or {2: "1.0", 3: "2.0"}[fmi]
    print(
        f"{ssp.export(s, out, fmi=fmi, version=version)}: SSP {version}, FMI {fmi}.0, "
        f"{len(s.instances)} components, {len(s.connections)} connections"
    )
    return 0


def _export_fmu(args: argparse.Namespace) -> int:
    from orchestrator.interop.container import export_fmu

    s, out = _exported(args, ".fmu")
    print(f"{export_fmu(s, out)}: FMI 2.0 co-simulation FMU, {len(s.instances)} nested FMUs")
    return 0


def _logs_import(args: argparse.Namespace) -> int:
    from orchestrator.logs.importers import read_results, write_log

    out = Path(args.output)
    if out.suffix != ".mcap":
        raise UserError(f"-o {out}: the log must be an .mcap file")
    results = read_results([Path(f) for f in args.files], args.format, args.step)
    write_log(out, results)
    print(f"{out}: {len(results.times_ns)} samples of {len(results.values)} signals")
    return 0


def _scenario_options(p: argparse.ArgumentParser, output: str, required: bool = True) -> None:
    """The scenario argument, ``-o`` and the overrides shared by run and the exports."""
    p.add_argument(
        "scenario",
        help="a shipped scenario's name (data/scenarios/NAME.toml), a scenario file (.toml), or an SSP: "
        "archive (.ssp), .ssd file or folder",
    )
    p.add_argument("-o", "--output", required=required, help=output)
    p.add_argument("--stop-time", type=float, help="override the stop time [s]")
    p.add_argument("--step", type=float, help="override the communication step [s]")
    p.add_argument(
        "--set", action="append", default=[], metavar="INST.VAR=VALUE", help="override a parameter (repeatable)"
    )
    p.add_argument("--coupling", choices=["ordered", "jacobi"], help="override the coupling")
    p.add_argument("--seed", type=int, help="override the noise seed")


def _overrides(args: argparse.Namespace) -> dict:
    return dict(stop_time=args.stop_time, step=args.step, sets=args.set, coupling=args.coupling, seed=args.seed)


def _run(args: argparse.Namespace) -> int:
    out = Path(args.output) if args.output else ROOT / "results" / f"{Path(args.scenario).stem}.mcap"
    if out.suffix != ".mcap":
        raise UserError(f"-o {out}: the log must be an .mcap file")
    if out.is_dir():
        raise UserError(f"-o {out}: is a folder, not a log file")
    timeout = args.step_timeout
    if timeout is not None and not 0 < timeout < math.inf:
        raise UserError(f"--step-timeout: expected a positive number of seconds, got {timeout!r}")
    from orchestrator import load_scenario
    from orchestrator.cosim.run.master import run
    from orchestrator.cosim.run.scenario import apply_overrides
    from orchestrator.live.session import Watch
    from orchestrator.logs.recorder import McapRecorder
    from orchestrator.progress import Progress

    s = load_scenario(args.scenario)
    apply_overrides(s, **_overrides(args))
    watch = Watch(s, args.realtime, args.live)  # --realtime / --live: pacing, live view (nothing without them)
    if watch.server is not None:
        watch.server.encoding = args.encoding  # the live view serves the log's encoding
    try:
        recorder = McapRecorder(out, events=watch.events, encoding=args.encoding)
        result = run(
            s, [recorder, *watch.observers, Progress(Path(args.scenario).stem)], step_timeout=timeout, **watch.options
        )
    finally:
        watch.close()
    where = recorder.kept()
    for note in result.notes:  # e.g. variables a channel cannot hold
        print(f"frictwin: note: {note}", file=sys.stderr)
    if result.completed:
        print(f"completed in {result.wall_seconds:.2f} s: {where}")
    elif result.status.exit_code == 0:  # terminated: an FMU asked to stop, not an error
        print(f"{result.status} in {result.wall_seconds:.2f} s: {result.message}; {where}")
    else:
        print(f"frictwin: run {result.status}: {result.message}", file=sys.stderr)
        print(f"log kept: {where}", file=sys.stderr)
    if watch.paced:  # the pacing statistics are the last line
        sys.stderr.flush()
        print(watch.last_line(result))
    return result.status.exit_code


def _compare(args: argparse.Namespace) -> int:
    from orchestrator.logs import compare as cmp

    result = cmp.compare(
        Path(args.a), Path(args.b), args.signals, rtol=args.rtol, atol=args.atol, window=args.window, common=args.common
    )
    print(cmp.table(result))
    if args.plot:
        cmp.plot_files(Path(args.a), Path(args.b), result, Path(args.plot))
        print(f"plot: {args.plot}")
    if not result.passed:
        failed = [d.signal for d in result if not d.passed]
        n = len(result.problems)
        logs = f"; {n} problem{'s' if n > 1 else ''} with the logs (see FAILED)" if n else ""
        print(
            f"{len(failed)} of {len(result)} signals differ or lack samples (rtol {args.rtol:g}, "
            f"atol {args.atol:g}){logs}",
            file=sys.stderr,
        )
        return 1
    return 0


def _logs_info(args: argparse.Namespace) -> int:
    from orchestrator.logs.summary import info

    print(info(Path(args.file)))
    return 0


def _logs_export(args: argparse.Namespace) -> int:
    from orchestrator.logs.csv_export import export_csv

    files, problems, skipped = export_csv(Path(args.file), Path(args.csv))
    for path in files:
        print(path)
    for topic in skipped:
        print(f"not exported: {topic}, which frictwin cannot read")
    damage = [p for p in problems if p.damage]
    if damage:
        more = f" (and {len(damage) - 1} more problems)" if len(damage) > 1 else ""
        print(f"frictwin: {args.file}: {damage[0].text}{more}", file=sys.stderr)
        return 1
    return 0


def _logs_recover(args: argparse.Namespace) -> int:
    from orchestrator.logs.recovery import recover

    out, message = recover(Path(args.file), Path(args.output) if args.output else None)
    print(f"{out}: {message}")
    return 0


def _build(args: argparse.Namespace) -> int:
    from components import all_components
    from components.core.fmu_build import VERSIONS, build_all
    from orchestrator import native
    from orchestrator.progress import counter

    total = len(all_components()) * len(VERSIONS)
    start = time.perf_counter()
    with counter("build", "fmu", total) as bar:
        results = build_all(FMU_DIR, force=args.force, jobs=args.jobs, progress=lambda b: bar.update())
    rebuilt = sum(r.rebuilt for r in results)
    print(
        f"{len(results)} FMUs in {FMU_DIR} ({rebuilt} rebuilt, {len(results) - rebuilt} up to date) "
        f"in {time.perf_counter() - start:.1f} s"
    )
    try:
        fresh = native.build(force=args.force)
    except native.BuildError as exc:
        print(f"frictwin: error: {' '.join(str(exc).split())[:400]}", file=sys.stderr)
        return 1
    print(f"native libraries in {native.BUILD_DIR} ({'built' if fresh else 'up to date'})")
    return 0


def _check(args: argparse.Namespace) -> int:
    from orchestrator.interop.fmu_check import check

    return check(
        Path(args.fmu),
        stop_time=args.stop_time,
        step=args.step,
        interface=args.interface,
        validate=not args.no_validate,
    )


def _compile_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-compile",
        action="store_true",
        help="refuse an FMU that has sources but no binary for this platform, instead of compiling it "
        "once into the FMU cache",
    )


def _policies(args: argparse.Namespace) -> None:
    """Process-wide choices of the command line: --no-compile (the FMU cache's)."""
    if getattr(args, "no_compile", False):
        from orchestrator.cosim.fmi import cache as fmu_cache

        fmu_cache.COMPILE = False


# commands whose options are added only when one of them is run (or with no command known)
_DEFERRED = {
    "study": ("orchestrator.studies.command", "run a paper study (or all) with figures, metrics and a report"),
    "sweep": (
        "orchestrator.sweeps.command",
        "run a parameter sweep or Monte Carlo ensemble on Dask, with results, figures",
    ),
    "calibrate": (
        "orchestrator.calibration.command",
        "fit a model's parameters to measured data (CSV or MCAP), with a report and the calibrated twin's scenario",
    ),
}


def _command(argv: Sequence[str] | None) -> str | None:
    """The command named on the command line (its first word that is not an option), if known."""
    words = sys.argv[1:] if argv is None else argv
    return next((w for w in words if not w.startswith("-")), None)


class _Parser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line, like every other error of ours."""

    def error(self, message: str):
        self.exit(2, f"frictwin: error: {message} (see '{self.prog} --help')\n")


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser; ``command`` given: the other commands' options are left out
    where adding them would import what that command does not need (studies, sweeps, calibration)."""
    p = _Parser(prog="frictwin", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"frictwin {package_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", help="build every FMU (FMI 2.0 and 3.0) into fmus/ and the native guard, incrementally")
    b.add_argument("--force", action="store_true", help="rebuild even unchanged FMUs")
    b.add_argument("--jobs", type=int, default=2, help="parallel compilations (default 2)")
    b.set_defaults(func=_build)

    r = sub.add_parser("run", help="co-simulate a scenario into an MCAP log")
    _scenario_options(r, "log file (.mcap; default results/<scenario>.mcap)", required=False)
    r.add_argument(
        "--step-timeout",
        type=float,
        metavar="SECONDS",
        help="declare an instance hung when one FMI call takes longer (the log is finished, exit 1)",
    )
    r.add_argument(
        "--realtime",
        type=float,
        nargs="?",
        const=1.0,
        metavar="FACTOR",
        help="pace the run to the wall clock, FACTOR times real time (default 1); the pacing "
        "statistics are the last line and in the log's frictwin.result",
    )
    r.add_argument(
        "--live",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="[HOST:]PORT",
        help="serve the run to Foxglove while it goes on (default 127.0.0.1:8765), with its tunable "
        "parameters settable there; see the README, 'Watching a run live'",
    )
    r.add_argument(
        "--encoding",
        choices=["json", "cdr"],
        default="json",
        help="message encoding of the log (default json); cdr: ROS 2 CDR with a ros2msg schema for "
        "every channel of Float64 scalars (about 3x faster to record; others stay json), read "
        "by Foxglove and by every frictwin command; --live serves the same",
    )
    _compile_option(r)
    r.set_defaults(func=_run)

    k = sub.add_parser("check", help="what an FMU is, then a run of it alone per interface; exit 0 only if each ran")
    k.add_argument("fmu", help="the FMU (.fmu) to check")
    k.add_argument("--stop-time", type=float, help="run until T s (default: its default experiment's stop time)")
    k.add_argument(
        "--step",
        type=float,
        help=f"communication step [s] (default: its default experiment's, or 1 ms; at most {100_000:,} steps)",
    )
    k.add_argument(
        "--interface",
        choices=["co-simulation", "model-exchange", "scheduled-execution"],
        help="run this interface only",
    )
    k.add_argument(
        "--no-validate",
        action="store_true",
        help="run it even if its modelDescription fails the FMI schema (the report says how)",
    )
    _compile_option(k)
    k.set_defaults(func=_check)

    c = sub.add_parser("compare", help="compare two logs; non-zero exit above tolerance")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--signals", nargs="+", metavar="INST.VAR", help="signals to compare (default: all common)")
    c.add_argument(
        "--rtol", type=float, default=1e-9, help="tolerance relative to each signal's largest magnitude (default 1e-9)"
    )
    c.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance (default 1e-12)")
    c.add_argument(
        "--window",
        type=float,
        nargs=2,
        metavar=("START", "END"),
        help="compare (and check coverage of) the samples from START to END seconds only",
    )
    c.add_argument(
        "--common",
        action="store_true",
        help="compare only the signals both logs have (the others are listed, not failed)",
    )
    c.add_argument("--plot", metavar="FILE.png", help="write an overlay plot")
    c.set_defaults(func=_compare)

    for name, (module, text) in _DEFERRED.items():
        sp = sub.add_parser(name, help=text)
        if command in (None, name):  # their modules import plotting and fitting: only when asked for
            commands = importlib.import_module(module)
            commands.add_arguments(sp)
            sp.set_defaults(func=commands.command)

    x = sub.add_parser("export-ssp", help="write a scenario as an SSP archive (SSP 1.0 + FMI 2.0 by default)")
    _scenario_options(x, "the SSP archive (.ssp) to write")
    x.add_argument("--fmi", type=int, choices=[2, 3], help="FMI version of the FMUs (default 2; 3 with SSP 2.0)")
    x.add_argument("--ssp-version", choices=["1.0", "2.0"], help="SSP version (default 1.0 for FMI 2, 2.0 for FMI 3)")
    x.set_defaults(func=_export_ssp)

    f = sub.add_parser("export-fmu", help="write a scenario as one co-simulation FMU (an FMU container)")
    _scenario_options(f, "the FMU (.fmu) to write")
    f.set_defaults(func=_export_fmu)

    lg = sub.add_parser("logs", help="inspect, export or import logs")
    lsub = lg.add_subparsers(dest="logs_command", required=True, metavar="ACTION")
    i = lsub.add_parser("info", help="summarise a log")
    i.add_argument("file")
    i.set_defaults(func=_logs_info)
    e = lsub.add_parser("export", help="write one CSV per topic")
    e.add_argument("file")
    e.add_argument("--csv", required=True, metavar="DIR", help="output folder")
    e.set_defaults(func=_logs_export)
    rc = lsub.add_parser("recover", help="write a finished log from a .part file whose writer never finished")
    rc.add_argument("file", help="the unfinished log (X.mcap.part)")
    rc.add_argument("-o", "--output", help="the finished log (default X.mcap; never replaced if it exists)")
    rc.set_defaults(func=_logs_recover)
    m = lsub.add_parser("import", help="turn another tool's results (CSV, .npz) into an MCAP log")
    m.add_argument("files", nargs="+", help="result files (libcosim: one CSV per instance)")
    m.add_argument(
        "--format",
        required=True,
        choices=["columns", "fmpy-ssp", "libcosim", "ecos"],
        help="columns: time + instance.variable columns (CSV or .npz); fmpy-ssp: fmpy.ssp.simulate_ssp "
        "rows (stamped at the step start); libcosim: create_to_dir CSVs; ecos: add_csv_writer CSV",
    )
    m.add_argument("--step", type=float, help="the step [s] (fmpy-ssp; default: from the time column)")
    m.add_argument("-o", "--output", required=True, help="log file (.mcap)")
    m.set_defaults(func=_logs_import)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser(_command(argv)).parse_args(argv)
    try:
        _policies(args)
        return args.func(args)
    except UserError as exc:
        print(f"frictwin: error: {exc}", file=sys.stderr)
        return 2
    except RunIncomplete as exc:
        print(f"frictwin: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader of our output left (``frictwin logs info X | head``): no message
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to write at exit
        return 141  # as a command killed by SIGPIPE (cat, grep), what `set -o pipefail` expects
    except OSError as exc:  # an output path that cannot be written, a full disk
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"frictwin: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("frictwin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
