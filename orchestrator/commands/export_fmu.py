"""``frictwin export-fmu SCENARIO -o OUT.fmu``: a scenario as one co-simulation FMU (an FMU container)."""

from __future__ import annotations

import argparse

from orchestrator.commands import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_scenario(parser, "the FMU (.fmu) to write")
    options.add_no_unit_check(parser)


def run(args: argparse.Namespace) -> int:
    from orchestrator.interop.container import export_fmu

    s, out = options.exported(args, ".fmu")
    print(f"{export_fmu(s, out)}: FMI 2.0 co-simulation FMU, {len(s.instances)} nested FMUs")
    return 0
