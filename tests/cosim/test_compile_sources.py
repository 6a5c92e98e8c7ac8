"""FMUs that ship sources but no binary for this platform (issue 23): compiled once into the FMU
cache, never into the FMU file; ``--no-compile`` refuses them; an FMU with neither binary nor
sources, or whose sources do not compile, is one line.

The source FMUs are real ones with their binaries/ folder removed in a copy (as 20-sim and many
SSPs ship them): our Pendulum (FMI 2.0 and 3.0) in the T1 closed loop, where the compiled binary
must give the log of the shipped one bit for bit, and a 20-sim FMU from the third-party corpus.
Every run has its own FMU cache (``FRICTWIN_CACHE``)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cosim.fmi import cache as fmu_cache
from orchestrator.logs.reader import read_log
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR

CORPUS = ROOT.parent / "shared" / "third-party-fmus"
CRANE = CORPUS / "open-simulation-platform+libcosim" / "tests" / "data" / "fmi2" / "CraneController.fmu"
T1 = (SCENARIO_DIR / "t1-sine-ii.toml").read_text()


def frictwin(*args, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "FRICTWIN_CACHE": str(cache)}
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )


def repacked(source: Path, out: Path, drop: tuple[str, ...] = ("binaries/",), change=None) -> Path:
    """A copy of an FMU without the entries under ``drop``; ``change(name, data)`` may rewrite entries."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if not item.filename.startswith(drop):
                data = zin.read(item.filename)
                zout.writestr(item, change(item.filename, data) if change else data)
    return out


def with_plant(fmu: Path, tmp: Path, name: str = "s.toml", extra: str = "") -> Path:
    path = tmp / name
    path.write_text(T1.replace('model = "Pendulum"', f'fmu = "{fmu}"') + extra)
    return path


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entries(cache: Path, fmu: Path) -> list[str]:
    """The cache's entries of one FMU; none may be a temporary (dot) folder."""
    names = sorted(p.name for p in cache.iterdir()) if cache.exists() else []
    assert not [n for n in names if n.startswith(".")], names
    return [n for n in names if n.startswith(fmu_cache.digest(fmu))]


def same_logs(a: Path, b: Path) -> None:
    la, lb = read_log(a), read_log(b)
    assert set(la.topics) == set(lb.topics) and len(la.topics) == 4  # source, plant, sensor, observer
    for topic, ta in la.topics.items():
        tb = lb.topics[topic]
        assert np.array_equal(ta.times_ns, tb.times_ns) and set(ta.fields) == set(tb.fields)
        for name, values in ta.fields.items():
            assert np.array_equal(values, tb.fields[name]), (topic, name)  # bit for bit


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_source_fmu_is_compiled_once_and_runs_as_the_shipped_binary(tmp_path, fmi):
    shipped = FMU_DIR / f"fmi{fmi}" / "Pendulum.fmu"
    source = repacked(shipped, tmp_path / "PendulumSources.fmu")
    before = sha(source)
    cache = tmp_path / "cache"
    first = frictwin(
        "run", with_plant(source, tmp_path), "-o", tmp_path / "first.mcap", "--stop-time", "2", cache=cache
    )
    assert first.returncode == 0, first.stderr
    platform = "linux64" if fmi == 2 else "x86_64-linux"
    note = first.stderr.strip().splitlines()
    assert len(note) == 1 and note[0].startswith(
        f"frictwin: note: {source} has no binary for {platform}: compiled from its sources into the FMU cache in "
    ), first.stderr
    key = fmu_cache.digest(source)
    assert entries(cache, source) == [key] and (cache / key / "binaries" / platform / "Pendulum.so").is_file()
    assert sha(source) == before  # the FMU file is never written
    stamp = (cache / key / "binaries" / platform / "Pendulum.so").stat().st_mtime_ns
    again = frictwin(
        "run", with_plant(source, tmp_path), "-o", tmp_path / "again.mcap", "--stop-time", "2", cache=cache
    )
    assert again.returncode == 0 and again.stderr == "", again.stderr  # reused without a word
    assert (cache / key / "binaries" / platform / "Pendulum.so").stat().st_mtime_ns == stamp
    original = frictwin(
        "run", with_plant(shipped, tmp_path), "-o", tmp_path / "shipped.mcap", "--stop-time", "2", cache=cache
    )
    assert original.returncode == 0, original.stderr
    same_logs(tmp_path / "first.mcap", tmp_path / "shipped.mcap")
    same_logs(tmp_path / "again.mcap", tmp_path / "shipped.mcap")


def test_two_instances_of_a_source_fmu_share_one_compilation(tmp_path):
    source = repacked(FMU_DIR / "fmi2" / "Pendulum.fmu", tmp_path / "P.fmu")
    extra = f'\n[instances.twin]\nfmu = "{source}"\nparameters = {{ x1_start = 0.5 }}\n'
    cache = tmp_path / "cache"
    run = frictwin(
        "run", with_plant(source, tmp_path, extra=extra), "-o", tmp_path / "o.mcap", "--stop-time", "1", cache=cache
    )
    assert run.returncode == 0 and run.stderr.count("compiled from its sources") == 1, run.stderr
    key = fmu_cache.digest(source)
    assert entries(cache, source) == [key]  # one entry, one library, for both instances
    twin = read_log(tmp_path / "o.mcap").topic("twin")["x1"]
    assert twin[0] == 0.5 and np.all(np.isfinite(twin)) and not np.all(twin == 0.5)


def test_an_entry_unpacked_without_its_binary_is_compiled_in_place(tmp_path):
    """A cache entry from before FMUs were compiled (unpacked, no binary) is replaced by a compiled one."""
    source = repacked(FMU_DIR / "fmi2" / "Pendulum.fmu", tmp_path / "P.fmu")
    cache = tmp_path / "cache"
    key = fmu_cache.digest(source)
    with zipfile.ZipFile(source) as zf:
        zf.extractall(cache / key)
    run = frictwin("run", with_plant(source, tmp_path), "-o", tmp_path / "o.mcap", "--stop-time", "0.5", cache=cache)
    assert run.returncode == 0 and "compiled from its sources" in run.stderr, run.stderr
    assert entries(cache, source) == [key] and (cache / key / "binaries" / "linux64" / "Pendulum.so").is_file()


def one_line(run: subprocess.CompletedProcess, *parts: str) -> str:
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def test_no_compile_refuses_a_source_fmu_in_one_line(tmp_path):
    source = repacked(FMU_DIR / "fmi3" / "Pendulum.fmu", tmp_path / "P.fmu")
    cache = tmp_path / "cache"
    run = frictwin("run", with_plant(source, tmp_path), "-o", tmp_path / "o.mcap", "--no-compile", cache=cache)
    one_line(
        run,
        f"{source} has no binary for x86_64-linux (no binaries/x86_64-linux/Pendulum.so; it has no "
        f"binaries); it has sources for this platform, which --no-compile forbids compiling",
    )
    assert entries(cache, source) == [] and not (tmp_path / "o.mcap").exists()


def test_an_fmu_with_neither_binary_nor_sources_names_what_it_has(tmp_path):
    staged = repacked(FMU_DIR / "fmi2" / "Pendulum.fmu", tmp_path / "staged.fmu", drop=("binaries/", "sources/"))
    fmu = tmp_path / "P.fmu"
    shutil.copy(staged, fmu)
    with zipfile.ZipFile(fmu, "a") as zf:
        zf.writestr("binaries/win64/Pendulum.dll", b"MZ")
        zf.writestr("binaries/darwin64/Pendulum.dylib", b"\xcf\xfa")
    cache = tmp_path / "cache"
    run = frictwin("run", with_plant(fmu, tmp_path), "-o", tmp_path / "o.mcap", cache=cache)
    one_line(
        run,
        f"{fmu} has no binary for linux64 (no binaries/linux64/Pendulum.so; it has binaries for darwin64, "
        f"win64) and no sources to compile one",
    )
    assert entries(cache, fmu) == []


def test_sources_that_do_not_compile_are_one_line_and_leave_no_entry(tmp_path):
    def broken(name: str, data: bytes) -> bytes:
        return (
            data.replace(b"#include", b"#include <no_such_header.h>\n#include", 1)
            if name == "sources/model.c"
            else data
        )

    fmu = repacked(FMU_DIR / "fmi2" / "Pendulum.fmu", tmp_path / "P.fmu", change=broken)
    cache = tmp_path / "cache"
    run = frictwin("run", with_plant(fmu, tmp_path), "-o", tmp_path / "o.mcap", cache=cache)
    line = one_line(run, f"{fmu}: compiling its sources failed: sources/model.c:")
    assert line.endswith("fatal error: no_such_header.h: No such file or directory"), line
    assert entries(cache, fmu) == []  # nothing half-made: no entry, no temporary folder


def test_a_third_party_source_fmu_compiles_and_runs_as_its_binary(tmp_path):
    """20-sim's CraneController (FMI 2.0; its sources need 20-sim's sources/defines.def), stripped of
    its binaries: the compiled one gives the shipped binary's outputs bit for bit."""
    if not CRANE.exists():
        pytest.skip(f"the third-party corpus is not at {CORPUS}")
    source = repacked(CRANE, tmp_path / "CraneController.fmu")
    cache = tmp_path / "cache"
    logs = {}
    for name, fmu in (("compiled", source), ("shipped", CRANE)):
        scenario = tmp_path / f"{name}.toml"
        scenario.write_text(f'stop_time = 1.0\n[instances.crane]\nfmu = "{fmu}"\n')
        run = frictwin("run", scenario, "-o", tmp_path / f"{name}.mcap", cache=cache)
        assert run.returncode == 0, run.stderr
        assert ("compiled from its sources" in run.stderr) == (name == "compiled"), run.stderr
        logs[name] = read_log(tmp_path / f"{name}.mcap").topic("crane").fields
    assert set(logs["compiled"]) == set(logs["shipped"]) and len(logs["shipped"]) == 3
    for output, values in logs["shipped"].items():
        assert np.array_equal(logs["compiled"][output], values), output
    assert np.ptp(logs["shipped"]["p_Crane.e[2]"]) > 1000  # it moves


def test_concurrent_unpacking_never_replaces_another_process_s_complete_entry(tmp_path):
    """Processes unpacking one FMU into an empty cache at once: the entry each is given stays the
    same folder while it runs (one that finished later renamed the first one's complete entry
    aside and its own into place, while the first was loading its library from it)."""
    code = (
        "import os, sys, time; from pathlib import Path; from orchestrator.cosim.fmi import cache; "
        "folder, _ = cache.unpack(Path(sys.argv[1])); inode = os.stat(folder).st_ino; time.sleep(0.5); "
        "print(os.stat(folder).st_ino == inode and (folder / 'binaries/linux64/Pendulum.so').is_file())"
    )
    for round_ in range(3):
        env = {**os.environ, "FRICTWIN_CACHE": str(tmp_path / f"cache{round_}")}
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", code, str(FMU_DIR / "fmi2" / "Pendulum.fmu")],
                cwd=ROOT,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for _ in range(4)
        ]
        outcomes = [p.communicate(timeout=60) for p in procs]
        assert [out.strip() for out, _ in outcomes] == ["True"] * 4, outcomes
