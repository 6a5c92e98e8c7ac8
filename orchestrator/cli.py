"""frictwin: co-simulation and digital-twin components for mechanical systems with friction.

Exit codes: 0 success, 1 a run that did not reach its stop time or a comparison above
tolerance, 2 a mistake in the input (the message names the file and the field), 130
interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from components.core.version import package_version
from orchestrator.errors import RunIncomplete, UserError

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


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser, with the options of ``command`` alone (the others' modules are
    not imported: ``frictwin --help`` lists the commands from the table)."""
    p = _Parser(prog="frictwin", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"frictwin {package_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, text) in COMMANDS.items():
        sp = sub.add_parser(name, help=text)
        if name == command:
            module = command_module(name)
            module.add_arguments(sp)
            sp.set_defaults(func=module.run)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser(_command(argv)).parse_args(argv)
    try:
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


if __name__ == "__main__":
    sys.exit(main())
