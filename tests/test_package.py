"""The product outside its checkout (issue 25): where shipped files are found, where outputs go,
what a missing extra says, and (slow) the wheel itself, unpacked and run from another folder.

The expectations come from pyproject.toml (read with tomllib), the checkout's data/ and fmus/
(byte for byte), and readelf's view of the built libraries. .ci/product installs the wheel into
a fresh venv as a user does; ``make test-lowest`` does so at the lowest allowed versions."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from orchestrator import cli, paths
from orchestrator.paths import FMU_DIR, ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def frictwin(*args: str, cwd: Path, env: dict | None = None, prelude: str = "") -> subprocess.CompletedProcess:
    """``python -m orchestrator ARGS`` in ``cwd``; ``prelude`` runs first (e.g. to hide a module)."""
    code = f"{prelude}\nimport sys\nfrom orchestrator.cli import main\nsys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


def test_a_checkout_finds_its_data_and_fmus_beside_the_packages():
    assert not paths.INSTALLED and not paths.SHIPPED.exists()
    assert paths.DATA_DIR == ROOT / "data" and paths.FMU_DIR == ROOT / "fmus"
    assert paths.SCENARIO_DIR == ROOT / "data" / "scenarios" and paths.LAYOUT_FILE.is_file()
    assert not paths.shipped(ROOT / "data" / "calibrations" / "hydro-rig.toml")


def test_default_outputs_go_under_the_current_folder(tmp_path):
    before = sorted((ROOT / "results").rglob("*")) if (ROOT / "results").exists() else []
    done = frictwin("run", "t1-sine-ii", "--stop-time", "0.2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "results" / "t1-sine-ii.mcap").is_file()
    assert "results/t1-sine-ii.mcap" in done.stdout
    after = sorted((ROOT / "results").rglob("*")) if (ROOT / "results").exists() else []
    assert after == before  # the repository's results/ untouched


def extra_modules() -> dict[str, str]:
    """Top-level module -> the extra of pyproject.toml whose requirements install it (from the
    installed distributions' file lists)."""
    extras = PYPROJECT["project"]["optional-dependencies"]
    provided = importlib.metadata.packages_distributions()
    found = {}
    for extra in ("sweep", "live", "models"):
        names = set()
        for requirement in extras[extra]:  # dask[distributed] installs dask and distributed
            name, _, rest = re.split(r"[<>=!~ ;]", requirement, maxsplit=1)[0].partition("[")
            names |= {name.lower(), *(e.strip().lower() for e in rest.rstrip("]").split(",") if e.strip())}
        for module, dists in provided.items():
            if {d.lower() for d in dists} & names:
                found[module] = extra
    return found


def test_the_extras_the_cli_names_are_those_of_pyproject():
    modules = extra_modules()
    assert {m: e for m, e in modules.items() if m in cli.EXTRAS} == cli.EXTRAS
    core = {re.split(r"[\[<>=!~ ;]", r, maxsplit=1)[0].lower() for r in PYPROJECT["project"]["dependencies"]}
    assert not core & {"sympy", "dask", "pyarrow", "foxglove-sdk"}, core


@pytest.mark.parametrize(
    ("hidden", "args", "extra"),
    [
        ("pyarrow", ["sweep", "t2-gains"], "sweep"),
        ("dask", ["sweep", "t2-gains"], "sweep"),
        ("foxglove", ["run", "t1-sine-ii", "--live", "0", "--stop-time", "0.1"], "live"),
    ],
)
def test_a_missing_extra_is_named_in_one_line(tmp_path, hidden, args, extra):
    done = frictwin(*args, cwd=tmp_path, prelude=f"import sys; sys.modules[{hidden!r}] = None")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith(f"frictwin: error: {args[0]} needs {hidden}") and f"'frictwin[{extra}]'" in lines[0]
    assert not (tmp_path / "results").exists()


def test_no_hint_names_a_make_target():
    offenders = []
    for source in [*(ROOT / "orchestrator").rglob("*.py"), *(ROOT / "components").rglob("*.py")]:
        for n, line in enumerate(source.read_text().splitlines(), 1):
            if re.search(r"['\"].*\bmake (fmus|native|setup|test)\b", line):
                offenders.append(f"{source.relative_to(ROOT)}:{n}")
    assert not offenders


# -- the wheel ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    (found,) = out.glob("frictwin-*.whl")
    return found


def glibc(data: bytes, tmp: Path) -> set[tuple[int, int]]:
    tmp.write_bytes(data)
    text = subprocess.run(["readelf", "-V", str(tmp)], capture_output=True, text=True, check=True).stdout
    return {(int(a), int(b)) for a, b in re.findall(r"GLIBC_(\d+)\.(\d+)", text)}


@pytest.mark.slow
def test_the_wheel_carries_the_fmus_libraries_and_definitions(wheel, tmp_path):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        for fmu in sorted(FMU_DIR.glob("fmi[23]/*.fmu")):  # the checkout's, built from the same sources
            assert zf.read(f"orchestrator/shipped/fmus/{fmu.parent.name}/{fmu.name}") == fmu.read_bytes(), fmu
        libraries = [n for n in names if n.startswith("orchestrator/native/build/") and n.endswith(".so")]
        needed = set()
        for name in [*libraries, *(n for n in names if n.startswith("orchestrator/shipped/fmus/fmi2/"))]:
            if name.endswith(".so"):
                needed |= glibc(zf.read(name), tmp_path / "lib.so")
            else:
                with zipfile.ZipFile(zf.open(name)) as fmu:
                    for inner in (n for n in fmu.namelist() if n.endswith(".so")):
                        needed |= glibc(fmu.read(inner), tmp_path / "lib.so")
        metadata = zf.read("frictwin-0.1.0.dist-info/METADATA").decode()
        tags = zf.read("frictwin-0.1.0.dist-info/WHEEL").decode()
    assert len(libraries) == 4
    assert f"Tag: py3-none-manylinux_{max(needed)[0]}_{max(needed)[1]}_x86_64" in tags
    assert "License-Expression: BSD-2-Clause" in metadata and "License-File: LICENSE" in metadata
    for folder in ("scenarios", "studies", "sweeps", "calibrations"):
        for path in (ROOT / "data" / folder).glob("*.toml"):
            assert f"orchestrator/shipped/data/{folder}/{path.name}" in names, path
    assert "orchestrator/shipped/data/foxglove/frictwin-layout.json" in names
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "fmus/")) or "/.build/fmi" in n]


@pytest.mark.slow
def test_the_unpacked_wheel_runs_its_shipped_definitions_from_another_folder(wheel, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(site)
    before = sorted((p.relative_to(site), p.stat().st_size, p.stat().st_mtime) for p in site.rglob("*"))
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "FRICTWIN_CACHE": str(tmp_path / "cache")}
    probe = frictwin("logs", "--help", cwd=work, env=env, prelude="import orchestrator.paths as p; assert p.INSTALLED")
    assert probe.returncode == 0, probe.stderr
    for args in (
        ["study", "twin-replay", "--stop-time", "1", "-o", "st"],  # reads the shipped synthetic measurements
        ["calibrate", "hydro-rig", "-o", "cal"],
        ["run", "t2-tracking-ii", "--stop-time", "0.5"],
        ["build", "-o", "fm"],
    ):
        done = frictwin(*args, cwd=work, env=env)
        assert done.returncode == 0, (args, done.stderr)
    assert "generated" not in frictwin("calibrate", "hydro-rig", "-o", "cal2", cwd=work, env=env).stdout
    assert (work / "results" / "t2-tracking-ii.mcap").is_file() and (work / "st" / "twin-replay").is_dir()
    for fmu in sorted(FMU_DIR.glob("fmi[23]/*.fmu")):
        assert (work / "fm" / fmu.parent.name / fmu.name).read_bytes() == fmu.read_bytes()
    after = sorted((p.relative_to(site), p.stat().st_size, p.stat().st_mtime) for p in site.rglob("*"))
    assert [e for e in after if "__pycache__" not in str(e[0])] == [e for e in before]


TINY_SWEEP = """name = "tiny"
description = "T2 at two gains"
stop_time = 1.0
window = [0.5, 1.0]
excitation_window = 0.8975979010256552
metrics = ["rms_tracking_error"]
[arms.ii]
scenario = "t2-tracking-ii"
label = "I&I"
[grid]
"controller.kp" = { log = [1000.0, 2000.0], n = 2 }
"""


def built_parts(fmu: Path) -> dict[str, bytes]:
    """An FMU's files but its C sources (sympy's printers differ between versions: ``0`` or ``0.0``)."""
    with zipfile.ZipFile(fmu) as zf:
        return {n: zf.read(n) for n in zf.namelist() if not n.startswith("sources/")}


@pytest.mark.slow
def test_the_lowest_allowed_versions_install_and_run_every_command(wheel, tmp_path):
    """The wheel with every requirement of pyproject.toml (the core and the extras) at its lowest
    allowed version (uv's lowest-direct), offline from uv's cache (``make test-lowest`` fills it)."""
    from packaging.requirements import Requirement
    from packaging.version import Version

    uv = Path(sys.executable).parent / "uv"
    project = PYPROJECT["project"]
    extras = project["optional-dependencies"]
    direct = [Requirement(r) for r in [*project["dependencies"], *extras["sweep"], *extras["live"], *extras["models"]]]
    (tmp_path / "direct.txt").write_text("\n".join(map(str, direct)))
    venv = tmp_path / "venv"
    env = {**os.environ, "UV_OFFLINE": os.environ.get("UV_OFFLINE", "1")}
    install = [
        [uv, "venv", "-q", "--python", sys.executable, venv],
        [uv, "pip", "install", "-q", "--python", venv / "bin" / "python", "--resolution", "lowest-direct"]
        + [f"{wheel}[all]", "-r", tmp_path / "direct.txt"],
    ]
    for command in install:
        done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
        if "Network connectivity is disabled" in done.stderr or "network was disabled" in done.stderr:
            pytest.skip("the lowest allowed versions are not in uv's cache: make test-lowest fetches them")
        assert done.returncode == 0, done.stderr
    listed = subprocess.run(
        [uv, "pip", "list", "--python", venv / "bin" / "python", "--format", "json"], capture_output=True, text=True
    )
    installed = {p["name"].lower().replace("_", "-"): Version(p["version"]) for p in json.loads(listed.stdout)}
    for requirement in direct:  # each lower bound is a version that installs with all the others
        (bound,) = [Version(s.version) for s in requirement.specifier if s.operator == ">="]
        assert installed[requirement.name.lower()] == bound, requirement

    work = tmp_path / "work"
    work.mkdir()
    (work / "tiny.toml").write_text(TINY_SWEEP)
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    env.pop("FRICTWIN_CACHE", None)
    for args in (
        ["--version"],
        ["run", "t1-sine-ii", "--stop-time", "0.5"],
        ["run", "t1-sine-ii", "--live", "0", "--stop-time", "0.3", "-o", "live.mcap"],
        ["study", "t1-sine", "--stop-time", "0.5", "-o", "st"],
        ["calibrate", "hydro-rig", "-o", "cal"],
        ["sweep", "tiny.toml", "--workers", "1", "-o", "sw"],
        ["build", "-o", "fm", "--force"],
    ):
        done = subprocess.run([venv / "bin" / "frictwin", *args], capture_output=True, text=True, cwd=work, env=env)
        assert done.returncode == 0, (args, done.stderr)
    assert (work / "results" / "t1-sine-ii.mcap").is_file() and (work / "sw" / "results.parquet").is_file()
    assert (work / "sw" / "results.csv").read_text().count(",completed,") == 2
    for fmu in sorted(FMU_DIR.glob("fmi[23]/*.fmu")):  # the same binaries from the lowest sympy
        assert built_parts(work / "fm" / fmu.parent.name / fmu.name) == built_parts(fmu), fmu
