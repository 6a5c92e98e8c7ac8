"""``frictwin check FMU``: what an FMU is, then a run of it alone per interface; exit 0 only if each ran."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator.commands import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fmu", help="the FMU (.fmu) to check")
    parser.add_argument("--stop-time", type=float, help="run until T s (default: its default experiment's stop time)")
    parser.add_argument(
        "--step",
        type=float,
        help=f"communication step [s] (default: its default experiment's, or 1 ms; at most {100_000:,} steps)",
    )
    parser.add_argument(
        "--interface",
        choices=["co-simulation", "model-exchange", "scheduled-execution"],
        help="run this interface only",
    )
    parser.add_argument(
        "--no-validate",
        action="store_true",
        help="run it even if its modelDescription fails the FMI schema (the report says how)",
    )
    options.add_no_compile(parser)


def run(args: argparse.Namespace) -> int:
    options.apply_no_compile(args)
    from orchestrator.interop.fmu_check import check

    return check(
        Path(args.fmu),
        stop_time=args.stop_time,
        step=args.step,
        interface=args.interface,
        validate=not args.no_validate,
    )
