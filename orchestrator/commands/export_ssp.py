"""``frictwin export-ssp SCENARIO -o OUT.ssp``: a scenario as an SSP archive."""

from __future__ import annotations

import argparse

from orchestrator.commands import options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_scenario(parser, "the SSP archive (.ssp) to write")
    parser.add_argument("--fmi", type=int, choices=[2, 3], help="FMI version of the FMUs (default 2; 3 with SSP 2.0)")
    parser.add_argument(
        "--ssp-version", choices=["1.0", "2.0"], help="SSP version (default 1.0 for FMI 2, 2.0 for FMI 3)"
    )
    options.add_no_unit_check(parser)  # the connections whose units differ are exported as units = "ignore"


def run(args: argparse.Namespace) -> int:
    from orchestrator.interop import ssp_export as ssp

    s, out = options.exported(args, ".ssp")
    fmi = args.fmi or (3 if args.ssp_version == "2.0" else 2)
    version = args.ssp_version or {2: "1.0", 3: "2.0"}[fmi]
    print(
        f"{ssp.export(s, out, fmi=fmi, version=version)}: SSP {version}, FMI {fmi}.0, "
        f"{len(s.instances)} components, {len(s.connections)} connections"
    )
    own = [f"{name} ({inst.step_ns / 1e9!r} s)" for name, inst in s.instances.items() if inst.step_ns is not None]
    if own:  # OMSimulator reads no step size hint: there every component steps at the system's step
        print(f"note: own steps as libcosim's step size hints, which OMSimulator does not read: {', '.join(own)}")
    return 0
