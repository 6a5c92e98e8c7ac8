"""Start-up: `frictwin --help`, `--version` and every command's `--help` import nothing heavy
and answer at once; `frictwin run` imports only what a run needs, and finds its FMUs unpacked in
the content-addressed cache from the second run on."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

import pytest

from components.core.version import package_version
from orchestrator import cli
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


# -- the command line's help and version: nothing heavy, at once -----------------------------------

#: what ``--help``, ``--version`` and a command's ``--help`` must not import (each a module tree
#: of its own, costing tens to hundreds of ms)
HEAVY_FOR_HELP = (
    "numpy",
    "scipy",
    "matplotlib",
    "fmpy",
    "dask",
    "distributed",
    "pyarrow",
    "pandas",
    "lxml",
    "mcap",
    "sympy",
    "tqdm",
    "orjson",
    "zstandard",
    "foxglove",
    "shtab",
)
HELPS = [["--help"], ["--version"], *([c, "--help"] for c in cli.COMMANDS), ["logs", "export", "--help"]]
#: modules a --help or --version may import beyond a bare interpreter's: argparse, pathlib,
#: dataclasses, our cli and one command; numpy or importlib.metadata alone would exceed it
HELP_MODULES = 75


def _imports(*argv: str) -> tuple[int, list[str]]:
    """Exit code and the modules ``python -X importtime`` saw imported (in import order)."""
    done = subprocess.run(
        [sys.executable, "-X", "importtime", *argv], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    names = [line.split("|")[-1].strip() for line in done.stderr.splitlines() if line.startswith("import time:")]
    return done.returncode, names[1:]  # the first line is the column heading


@pytest.mark.parametrize("argv", HELPS, ids=" ".join)
def test_help_and_version_import_nothing_heavy(argv):
    bare = len(_imports("-c", "pass")[1])
    code, names = _imports("-m", "orchestrator", *argv)
    assert code == 0
    heavy = sorted({n.split(".")[0] for n in names} & set(HEAVY_FOR_HELP))
    assert heavy == [], f"frictwin {' '.join(argv)} imports {heavy}"
    assert len(names) - bare <= HELP_MODULES, f"{len(names) - bare} modules beyond the interpreter's {bare}"


def test_the_import_count_sees_a_command_that_reads_a_log(tmp_path):
    """The same count on a command that runs: numpy and mcap are seen (so the test above can fail)."""
    log = tmp_path / "t2.mcap"
    assert cli.main(["run", str(SCENARIO), "-o", str(log), "--stop-time", "0.05", "-q"]) == 0
    bare = len(_imports("-c", "pass")[1])
    code, names = _imports("-m", "orchestrator", "logs", "info", str(log))
    assert code == 0 and {"numpy", "mcap"} <= {n.split(".")[0] for n in names}
    assert len(names) - bare > HELP_MODULES


def _median_seconds(argv: list[str], runs: int = 7) -> tuple[float, float]:
    """(wall, CPU) seconds of the whole process, each the median of ``runs``; CPU is user + system
    time (``os.wait4``), what the process costs whatever else the machine runs."""
    walls, cpus = [], []
    for _ in range(runs):
        start = time.perf_counter()
        child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
        _, status, usage = os.wait4(child.pid, 0)
        walls.append(time.perf_counter() - start)
        cpus.append(usage.ru_utime + usage.ru_stime)
        child.returncode = os.waitstatus_to_exitcode(status)
        assert child.returncode == 0, argv
    return statistics.median(walls), statistics.median(cpus)


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["run", "--help"], ["study", "--help"]], ids=" ".join)
def test_help_and_version_answer_within_0_15_s(argv):
    """The whole process's CPU time, the median of 7 (``study --help`` lists the shipped studies:
    the slowest command's help); wall time equals it on an idle machine, not under a parallel suite."""
    wall, cpu = _median_seconds([sys.executable, "-m", "orchestrator", *argv])
    bare = _median_seconds([sys.executable, "-c", "pass"])
    assert cpu <= 0.15, f"{cpu:.3f} s CPU, {wall:.3f} s wall (a bare interpreter: {bare[1]:.3f} s CPU)"


def test_version_names_what_frictwin_imports_and_fmpys_version():
    import fmpy
    import mcap

    from orchestrator.cosim.slaves.loading import SLAVES

    done = subprocess.run(
        [sys.executable, "-m", "orchestrator", "--version"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    first, imports, versions = done.stdout.splitlines()
    assert done.returncode == 0 and first == f"frictwin {package_version()}"
    table = {f"{v}.0": sorted(i for w, i in SLAVES if w == v) for v in sorted({v for v, _ in SLAVES})}
    assert imports == "imports " + "; ".join(f"FMI {v}: {', '.join(cli.FMI_IMPORT[v])}" for v in table)
    assert {v: sorted(i) for v, i in cli.FMI_IMPORT.items()} == table
    assert versions.startswith(f"fmpy {fmpy.__version__}, mcap {mcap.__version__}, Python {sys.version.split()[0]}")
