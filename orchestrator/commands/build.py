"""``frictwin build [-o DIR]``: our FMUs (FMI 2.0 and 3.0) into ``DIR/fmi<v>/<Model>.fmu``.

In a checkout they are built from the declarations, incrementally, into ``fmus/`` by default,
and the native libraries with them. An installed wheel carries both prebuilt: its FMUs are
copied (default ``fmus/`` under the current folder); ``--force`` rebuilds them from the
declarations instead (``frictwin[models]``, cmake and a C compiler).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from orchestrator.paths import INSTALLED

    parser.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="output folder (default " + ("fmus/ under the current folder)" if INSTALLED else "the checkout's fmus/)"),
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="rebuild even unchanged FMUs" + (" (from the declarations, not the prebuilt ones)" if INSTALLED else ""),
    )
    parser.add_argument("--jobs", type=int, default=2, help="parallel compilations (default 2)")


def run(args: argparse.Namespace) -> int:
    from orchestrator import native
    from orchestrator.paths import FMU_DIR, INSTALLED

    out = Path(args.output) if args.output else Path("fmus") if INSTALLED else FMU_DIR
    start = time.perf_counter()
    if INSTALLED and not args.force:
        copied = _copy_prebuilt(FMU_DIR, out)
        print(f"{copied} prebuilt FMUs copied into {out} in {time.perf_counter() - start:.1f} s")
        return 0
    results = _build(out, args)
    rebuilt = sum(r.rebuilt for r in results)
    print(
        f"{len(results)} FMUs in {out} ({rebuilt} rebuilt, {len(results) - rebuilt} up to date) "
        f"in {time.perf_counter() - start:.1f} s"
    )
    if INSTALLED:  # the wheel's native libraries are prebuilt, in the read-only package
        return 0
    try:
        fresh = native.build(force=args.force)
    except native.BuildError as exc:
        print(f"frictwin: error: {' '.join(str(exc).split())[:400]}", file=sys.stderr)
        return 1
    print(f"native libraries in {native.BUILD_DIR} ({'built' if fresh else 'up to date'})")
    return 0


def _build(out: Path, args: argparse.Namespace) -> list:
    from components import all_components
    from components.core.fmu_build import VERSIONS, build_all
    from orchestrator.progress import counter

    total = len(all_components()) * len(VERSIONS)
    with counter("build", "fmu", total) as bar:
        return build_all(out, force=args.force, jobs=args.jobs, progress=lambda b: bar.update())


def _copy_prebuilt(source: Path, out: Path) -> int:
    """Copy ``source/fmi<v>/*.fmu`` into ``out``, each file written under a temporary name and renamed."""
    count = 0
    for fmu in sorted(source.glob("fmi[23]/*.fmu")):
        target = out / fmu.parent.name / fmu.name
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(f".{target.name}.{os.getpid()}.part")
        shutil.copyfile(fmu, part)
        os.replace(part, target)
        count += 1
    return count
