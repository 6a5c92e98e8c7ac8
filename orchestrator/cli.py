"""The ``frictwin`` command line: one entry point, one sub-command per job."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from tqdm import tqdm

from orchestrator.paths import FMU_DIR


class UserError(Exception):
    """A mistake in the user's input: reported as one line, exit code 2."""


def _build(args: argparse.Namespace) -> int:
    from components import all_components
    from components.core.fmu_build import VERSIONS, build_all

    total = len(all_components()) * len(VERSIONS)
    start = time.perf_counter()
    with tqdm(total=total, desc="build", unit="fmu", disable=None) as bar:
        results = build_all(FMU_DIR, force=args.force, jobs=args.jobs, progress=lambda b: bar.update())
    rebuilt = sum(r.rebuilt for r in results)
    print(f"{len(results)} FMUs in {FMU_DIR} ({rebuilt} rebuilt, {len(results) - rebuilt} up to date) "
          f"in {time.perf_counter() - start:.1f} s")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="frictwin", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build every FMU (FMI 2.0 and 3.0) into fmus/, incrementally")
    b.add_argument("--force", action="store_true", help="rebuild even unchanged FMUs")
    b.add_argument("--jobs", type=int, default=2, help="parallel compilations (default 2)")
    b.set_defaults(func=_build)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f"frictwin: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("frictwin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
