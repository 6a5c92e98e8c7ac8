"""Session set-up: the FMUs under test are built (incrementally) before anything is collected, so a
bare ``pytest`` works on a fresh checkout with the venv installed, and never tests stale FMUs.

``build_all`` fingerprints each FMU's staged sources: an unchanged FMU is not rebuilt (about 0.3 s
for all of them when everything is current). A build failure stops the session with the
compiler's message instead of failing every FMU test on a missing file. ``--no-fmu-build`` takes
the FMUs in fmus/ as they are.
"""

from __future__ import annotations

import time

import pytest

_SUMMARY: list[str] = []


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--no-fmu-build",
        action="store_true",
        help="frictwin: test the FMUs in fmus/ as they are (no incremental build at session start)",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session: pytest.Session) -> None:
    config = session.config
    if config.getoption("no_fmu_build") or hasattr(config, "workerinput"):  # xdist worker: the controller built
        return
    from components.core.fmu_build import BuildError, build_all
    from orchestrator.paths import FMU_DIR

    start = time.perf_counter()
    try:
        built = build_all(FMU_DIR)
    except BuildError as exc:
        pytest.exit(
            f"building the FMUs into {FMU_DIR} failed (--no-fmu-build tests them as they are):\n{exc}",
            returncode=pytest.ExitCode.INTERNAL_ERROR,
        )
    rebuilt = [b.path.relative_to(FMU_DIR).as_posix() for b in built if b.rebuilt]
    _SUMMARY.append(
        f"FMUs in {FMU_DIR}: {len(rebuilt)} of {len(built)} rebuilt "
        f"({time.perf_counter() - start:.1f} s){': ' + ', '.join(rebuilt) if rebuilt else ''}"
    )


def pytest_report_header(config: pytest.Config) -> list[str]:
    return _SUMMARY
