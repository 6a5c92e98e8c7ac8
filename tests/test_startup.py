"""Start-up of `frictwin run`: it imports only what a run needs, and finds its FMUs unpacked in
the content-addressed cache from the second run on."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from orchestrator.paths import ROOT, SCENARIO_DIR

HEAVY = ("matplotlib", "scipy", "sympy", "pandas", "dask", "distributed", "foxglove", "pyarrow")
SCENARIO = SCENARIO_DIR / "t2-tracking-ii.toml"

PROBE = """
import json, sys
from orchestrator import cli
try:
    code = cli.main(sys.argv[1:])
except SystemExit as exc:  # --help
    code = exc.code
print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def _imported(tmp_path, *argv: str) -> tuple[int, set[str]]:
    env = {**os.environ, "FRICTWIN_CACHE": str(tmp_path / "cache")}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=ROOT, env=env, timeout=120
    )
    report = json.loads(done.stdout.strip().splitlines()[-1])
    return report["code"], {name.split(".")[0] for name in report["modules"]}


def test_run_imports_no_plotting_fitting_or_cluster_library(tmp_path):
    code, modules = _imported(tmp_path, "run", str(SCENARIO), "-o", str(tmp_path / "t2.mcap"), "--stop-time", "0.2")
    assert code == 0
    assert (tmp_path / "t2.mcap").is_file()
    assert sorted(modules & set(HEAVY)) == []


def test_the_probe_sees_what_a_command_imports(tmp_path):
    """The same probe on a command that plots: matplotlib is seen (so the test above can fail)."""
    log = tmp_path / "t2.mcap"
    assert _imported(tmp_path, "run", str(SCENARIO), "-o", str(log), "--stop-time", "0.05")[0] == 0
    code, modules = _imported(tmp_path, "compare", str(log), str(log), "--plot", str(tmp_path / "same.png"))
    assert code == 0
    assert "matplotlib" in modules


def _cache(root) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted((root / "cache").iterdir())}


def test_fmus_are_unpacked_once_into_the_cache(tmp_path):
    run = [
        sys.executable,
        "-m",
        "orchestrator",
        "run",
        str(SCENARIO),
        "-o",
        str(tmp_path / "t2.mcap"),
        "--stop-time",
        "0.1",
    ]
    env = {**os.environ, "FRICTWIN_CACHE": str(tmp_path / "cache")}
    subprocess.run(run, check=True, capture_output=True, cwd=ROOT, env=env, timeout=120)
    first = _cache(tmp_path)
    assert len(first) == 5  # the scenario's five FMUs, one folder each, named by their content hash
    assert all(len(name) == 64 and int(name, 16) >= 0 for name in first)
    subprocess.run(run, check=True, capture_output=True, cwd=ROOT, env=env, timeout=120)
    assert _cache(tmp_path) == first  # the same folders, untouched: nothing unpacked again
