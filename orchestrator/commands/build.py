"""``frictwin build``: every FMU (FMI 2.0 and 3.0) into fmus/ and the native libraries, incrementally."""

from __future__ import annotations

import argparse
import sys
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--force", action="store_true", help="rebuild even unchanged FMUs")
    parser.add_argument("--jobs", type=int, default=2, help="parallel compilations (default 2)")


def run(args: argparse.Namespace) -> int:
    from components import all_components
    from components.core.fmu_build import VERSIONS, build_all
    from orchestrator import native
    from orchestrator.paths import FMU_DIR
    from orchestrator.progress import counter

    total = len(all_components()) * len(VERSIONS)
    start = time.perf_counter()
    with counter("build", "FMU", total) as bar:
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
