"""frictwin: co-simulation and digital-twin components for mechanical systems with friction.

Exit codes: 0 success, 1 a run that did not reach its stop time or a comparison above
tolerance, 2 a mistake in the input (the message names the file and the field), 130
interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from orchestrator.errors import RunIncomplete, UserError

if TYPE_CHECKING:
    import logging

#: command -> (its module in orchestrator/commands/, its line in ``frictwin --help``)
COMMANDS: dict[str, tuple[str, str]] = {
    "build": ("build", "write our FMUs (FMI 2.0 and 3.0) into fmus/ or -o DIR: built, or copied when installed"),
    "run": ("run", "co-simulate a scenario into an MCAP log"),
    "check": ("check", "what an FMU is, then a run of it alone per interface; exit 0 only if each ran"),
    "compare": ("compare", "compare two logs; non-zero exit above tolerance"),
    "study": ("study", "run a paper study (or all) with figures, metrics and a report"),
    "sweep": ("sweep", "run a parameter sweep or Monte Carlo ensemble on Dask, with results, figures"),
    "calibrate": (
        "calibrate",
        "fit a model's parameters to measured data (CSV or MCAP), with a report and the calibrated twin's scenario",
    ),
    "export-ssp": ("export_ssp", "write a scenario as an SSP archive (SSP 1.0 + FMI 2.0 by default)"),
    "export-fmu": ("export_fmu", "write a scenario as one co-simulation FMU (an FMU container)"),
    "export-cross-check": ("export_cross_check", "write our FMUs as an FMI cross-check vendor tree (fmi2/3, cs/me)"),
    "logs": ("logs", "inspect, export or import logs"),
    "completion": ("completion", "print the shell completion script (bash, zsh)"),
}
#: what ``frictwin --version`` says frictwin imports: FMI version -> interfaces (as
#: ``cosim.slaves.loading.SLAVES`` has them, which imports too much to be read here)
FMI_IMPORT = {
    "1.0": ("co-simulation", "model-exchange"),
    "2.0": ("co-simulation", "model-exchange"),
    "3.0": ("co-simulation", "model-exchange", "scheduled-execution"),
}

#: the top-level module of an optional dependency -> the extra of pyproject.toml that installs it
EXTRAS = {"dask": "sweep", "distributed": "sweep", "pyarrow": "sweep", "foxglove": "live", "sympy": "models"}


def command_module(name: str):
    """The module of a command of the table (imported now)."""
    return importlib.import_module(f"orchestrator.commands.{COMMANDS[name][0]}")


def _command(argv: Sequence[str] | None) -> str | None:
    """The command named on the command line (its first word that is not an option), if known."""
    words = sys.argv[1:] if argv is None else argv
    return next((w for w in words if not w.startswith("-")), None)


class _Parser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line, like every other error of ours."""

    def error(self, message: str):
        self.exit(2, f"frictwin: error: {message} (see '{self.prog} --help')\n")


def _normal(name: str) -> str:
    """A distribution's name as its .dist-info folder writes it (PEP 503 normalised, ``_``)."""
    return re.sub(r"[-_.]+", "_", name).lower()


def installed_versions(*names: str) -> dict[str, str]:
    """The versions of installed distributions, from their ``NAME-VERSION.dist-info`` folders on
    sys.path (one look at a few folders; importlib.metadata, the fallback, imports far more)."""
    wanted = {_normal(name): name for name in names}
    found: dict[str, str] = {}
    for entry in sys.path:
        try:
            with os.scandir(entry or ".") as folder:
                for item in folder:
                    stem, dot, version = item.name.removesuffix(".dist-info").partition("-")
                    if item.name.endswith(".dist-info") and dot and _normal(stem) in wanted:
                        found.setdefault(wanted[_normal(stem)], version)
        except OSError:
            continue
    for name in set(names) - set(found):
        from importlib.metadata import PackageNotFoundError, version

        try:
            found[name] = version(name)
        except PackageNotFoundError:
            pass
    return found


def version_text() -> str:
    """``frictwin --version``: frictwin's, what it imports, fmpy's and Python's versions (from the
    installed packages' metadata: nothing of them is imported)."""
    found = installed_versions("frictwin", "fmpy", "mcap")

    def installed(name: str) -> str:
        return f"{name} {found[name]}" if name in found else f"{name} not installed"

    fmi = "; ".join(f"FMI {v}: {', '.join(i)}" for v, i in FMI_IMPORT.items())
    return (
        f"frictwin {found.get('frictwin', '0+unknown')}\n"
        f"imports {fmi}\n"
        f"{installed('fmpy')}, {installed('mcap')}, Python {sys.version.split()[0]} on {sys.platform} "
        f"{os.uname().machine}\n"
    )


class _Version(argparse.Action):
    """``--version``, its text made only when asked for."""

    def __init__(self, option_strings, dest, **kw) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        sys.stdout.write(version_text())
        parser.exit(0)


def _output_options(p: argparse.ArgumentParser, top: bool) -> None:
    """``-q`` and ``-v``, before the command or after it (a command's own leave the top's default)."""
    default = {} if top else {"default": argparse.SUPPRESS}
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "-q", "--quiet", action="store_true", help="no progress (errors and the summary stay)", **default
    )
    group.add_argument("-v", "--verbose", action="store_true", help="also the debug log on stderr", **default)
    for action in p._actions:  # the actions of a command (logs info, logs export, ...)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _output_options(sub, False)


def parser(command: str | None = None, every: bool = False) -> argparse.ArgumentParser:
    """The command line's parser, with the options of ``command`` alone (the others' modules are
    not imported: ``frictwin --help`` lists the commands from the table), or of ``every`` one."""
    p = _Parser(prog="frictwin", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action=_Version, help="show the versions and what frictwin imports, and exit")
    _output_options(p, True)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, text) in COMMANDS.items():
        sp = sub.add_parser(name, help=text)
        if every or name == command:
            module = command_module(name)
            module.add_arguments(sp)
            sp.set_defaults(func=module.run)
            _output_options(sp, False)
    return p


def _debug_log() -> logging.Handler:
    """``-v``: the debug log of frictwin's modules on stderr (Python logging); the handler."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("frictwin: %(levelname)s %(relativeCreated)d ms %(name)s: %(message)s"))
    for name in ("orchestrator", "components"):
        logger = logging.getLogger(name)
        logger.setLevel(logging.DEBUG)
        logger.addHandler(handler)
    return handler


def _undo(quiet: bool, handler: logging.Handler | None) -> None:
    """What ``-q`` and ``-v`` set, unset (``main`` called again in the same process)."""
    if quiet:
        from orchestrator import progress

        progress.configure(quiet=False)
    if handler is not None:
        import logging

        for name in ("orchestrator", "components"):
            logger = logging.getLogger(name)
            logger.removeHandler(handler)
            logger.setLevel(logging.NOTSET)


def main(argv: Sequence[str] | None = None) -> int:
    args = parser(_command(argv)).parse_args(argv)
    if args.quiet:
        from orchestrator import progress

        progress.configure(quiet=True)
    handler = _debug_log() if args.verbose else None
    try:
        return _guarded(args, argv)
    finally:
        _undo(args.quiet, handler)


def _guarded(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """The command's exit code, its errors as one line each; Ctrl-C and SIGTERM as ``_Interrupts``
    say when ``main`` is the process's command line (no ``argv``: ``cosim.supervision.interrupts``)."""
    interrupts = None
    if argv is None and threading.current_thread() is threading.main_thread():
        from orchestrator.cosim.supervision.interrupts import CommandLine

        interrupts = CommandLine()
    try:
        try:
            return _answered(args, argv)
        finally:
            if interrupts is not None:
                interrupts.end()
    except KeyboardInterrupt:
        print("frictwin: interrupted", file=sys.stderr)
        return 130


def _answered(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """The command's exit code, its errors (but KeyboardInterrupt) as one line each."""
    try:
        return _run(args, argv)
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
    except ModuleNotFoundError as exc:  # an optional dependency: name the extra that brings it
        extra = EXTRAS.get((exc.name or "").partition(".")[0])
        if extra is None:
            raise
        print(
            f"frictwin: error: {args.command} needs {exc.name}, which is not installed: "
            f"pip install 'frictwin[{extra}]'",
            file=sys.stderr,
        )
        return 2


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """The command, with debug lines of its start and end (``-v``)."""
    if not args.verbose:
        return args.func(args)
    import logging

    log = logging.getLogger(__name__)
    start = time.perf_counter()
    log.debug("frictwin %s", " ".join(sys.argv[1:] if argv is None else argv))
    try:
        code = args.func(args)
    except BaseException as exc:
        log.debug("%s stopped by %s after %.3f s", args.command, type(exc).__name__, time.perf_counter() - start)
        raise
    log.debug("%s ended in %.3f s, exit code %s", args.command, time.perf_counter() - start, code)
    return code


if __name__ == "__main__":
    sys.exit(main())
