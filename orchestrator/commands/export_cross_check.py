"""``frictwin export-cross-check DIR``: our FMUs as an FMI cross-check vendor tree (fmi2 and fmi3, cs and me)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", help="the vendor tree's root (its fmus/ folder is written there)")
    parser.add_argument("--fmi", type=int, choices=[2, 3], action="append", help="only this FMI version (repeatable)")


def run(args: argparse.Namespace) -> int:
    from orchestrator.interop.cross_check import export

    written = export(Path(args.directory), tuple(args.fmi or (2, 3)))
    print(
        f"{Path(args.directory) / 'fmus'}: {len(written)} FMUs with _in.csv, _ref.csv, _ref.opt, ReadMe.md, LICENSE.txt"
    )
    return 0
