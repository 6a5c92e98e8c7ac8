"""``frictwin compare A B``: align and compare two logs; exit 1 above tolerance."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a")
    parser.add_argument("b")
    parser.add_argument("--signals", nargs="+", metavar="INST.VAR", help="signals to compare (default: all common)")
    parser.add_argument(
        "--rtol", type=float, default=1e-9, help="tolerance relative to each signal's largest magnitude (default 1e-9)"
    )
    parser.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance (default 1e-12)")
    parser.add_argument(
        "--window",
        type=float,
        nargs=2,
        metavar=("START", "END"),
        help="compare (and check coverage of) the samples from START to END seconds only",
    )
    parser.add_argument(
        "--common",
        action="store_true",
        help="compare only the signals both logs have (the others are listed, not failed)",
    )
    parser.add_argument("--plot", metavar="FILE.png", help="write an overlay plot")


def run(args: argparse.Namespace) -> int:
    from orchestrator.files import output_file
    from orchestrator.logs import compare as cmp

    output_file(args.plot, "--plot", "plot")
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
