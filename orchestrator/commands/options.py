"""Options more than one command shares: a scenario with its overrides (run, export-ssp,
export-fmu) and ``--no-compile`` (run, check)."""

from __future__ import annotations

import argparse

from orchestrator.errors import UserError
from orchestrator.files import output_file


def add_scenario(p: argparse.ArgumentParser, output: str, required: bool = True) -> None:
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


def scenario(args: argparse.Namespace):
    """The scenario the arguments name, with the command line's overrides applied."""
    from orchestrator import load_scenario
    from orchestrator.cosim.run.scenario import apply_overrides

    s = load_scenario(args.scenario)
    apply_overrides(s, stop_time=args.stop_time, step=args.step, sets=args.set, coupling=args.coupling, seed=args.seed)
    return s


def exported(args: argparse.Namespace, suffix: str):
    """The scenario to export with the command line's overrides, and the checked output path."""
    out = output_file(args.output, "-o", f"{suffix} file")
    if out.suffix != suffix:
        raise UserError(f"-o {out}: the output must be a {suffix} file")
    return scenario(args), out


def add_no_compile(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-compile",
        action="store_true",
        help="refuse an FMU that has sources but no binary for this platform, instead of compiling it "
        "once into the FMU cache",
    )


def apply_no_compile(args: argparse.Namespace) -> None:
    """``--no-compile``: the FMU cache compiles no FMU in this process."""
    if args.no_compile:
        from orchestrator.cosim.fmi import cache as fmu_cache

        fmu_cache.COMPILE = False
