"""Hostile input to ``frictwin run`` (and ``export-fmu``) as a user meets it (issue 10, findings 3,
4, 9, 10, 12 and 14's FMU cache): values the time base cannot hold, files that are no files, zip
bombs and escaping zip entries, outputs that cannot be written or are busy, values outside the
ranges the FMUs declare.

Every case of the table asserts the exit code, exactly one line on stderr naming the file,
field or option and no traceback, and that nothing was left behind or damaged: every file of
the case's folder (the inputs and an existing finished log at ``-o``) is byte for byte as
before, no file was added, no unpacked FMU is left in /tmp (``frictwin-<instance>-*``) and the
FMU cache holds no half-unpacked folder. The runs use their own FMU cache (``FRICTWIN_CACHE``)."""

from __future__ import annotations

import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from mcap.reader import make_reader

from orchestrator.cosim.fmi import cache as fmu_cache
from orchestrator.logs.reader import read_log
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR
from tests.support.logs_make import digest
from tests.support.run_fmus import scenario_with, session_fmus

T1 = SCENARIO_DIR / "t1-sine-ii.toml"
T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
BASE = T1.read_text()
SENSOR = FMU_DIR / "fmi2" / "Sensor.fmu"
INSTANCES = ("source", "plant", "sensor", "observer", "reference", "controller")


def frictwin(*args, env=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmu-cache")


@pytest.fixture(scope="module")
def env(cache):
    return {**os.environ, "FRICTWIN_CACHE": str(cache)}


@pytest.fixture(scope="module")
def finished_log(tmp_path_factory, env) -> Path:
    """A finished log of an earlier run, put at ``-o`` of every case: it must stay as it is."""
    path = tmp_path_factory.mktemp("earlier") / "out.mcap"
    assert frictwin("run", T1, "-o", path, "--stop-time", "0.2", env=env).returncode == 0
    return path


def scenario(tmp: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def run(tmp: Path, *args) -> list:
    return ["run", *args, "-o", tmp / "out.mcap"]


def replaced(old: str, new: str):
    """A case: T1 with one text replaced."""
    return lambda t: run(t, scenario(t, BASE.replace(old, new)))


def with_sensor(tmp: Path, fmu: Path) -> list:
    return run(tmp, scenario(tmp, BASE.replace('model = "Sensor"', f'fmu = "{fmu}"')))


def fifo(tmp: Path, name: str) -> Path:
    os.mkfifo(tmp / name)
    return tmp / name


def fmu_with(tmp: Path, extra: dict[str, bytes] = (), replace: dict[str, bytes] = (), name: str = "x.fmu") -> Path:
    """The Sensor FMU with entries added or replaced."""
    path = tmp / name
    with zipfile.ZipFile(SENSOR) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item.filename, dict(replace).get(item.filename, src.read(item)))
        for entry, data in dict(extra).items():
            dst.writestr(zipfile.ZipInfo(entry), data)
    return path


def declared(path: Path, entry: str, compressed: int, uncompressed: int) -> Path:
    """Make the zip directory declare other sizes for ``entry`` (a lying archive: only the
    directory is read before the refusal)."""
    data = bytearray(path.read_bytes())
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        n = struct.unpack_from("<H", data, at + 28)[0]
        if data[at + 46 : at + 46 + n].decode() == entry:
            struct.pack_into("<II", data, at + 20, compressed, uncompressed)
        at = data.find(b"PK\x01\x02", at + 4)
    path.write_bytes(bytes(data))
    return path


def _bomb(tmp: Path) -> list:
    with zipfile.ZipFile(SENSOR) as zf:
        md = zf.read("modelDescription.xml")
    return with_sensor(tmp, fmu_with(tmp, replace={"modelDescription.xml": md + b" " * (40 << 20)}))


def _busy_part(tmp: Path) -> list:
    return run(tmp, T1)


NOISY = BASE.replace('"plant.x1 -> sensor.x",', '{ from = "plant.x1", to = "sensor.x", noise_variance = 1e-4 },')

CASES = [
    # the time base and values (finding 10)
    ("stop_time 1e308", replaced("stop_time = 40.0", "stop_time = 1e308"), 2, "stop_time: 1e+308 s is beyond the"),
    ("--stop-time 1e308", lambda t: run(t, T1, "--stop-time", "1e308"), 2, "--stop-time: 1e+308 s is beyond the"),
    (
        "a negative start_time",
        replaced("stop_time = 40.0", "start_time = -1.0\nstop_time = 1.0"),
        2,
        "start_time: expected a time >= 0 s (log times cannot be negative), got -1.0 s",
    ),
    (
        "start_time 2e10",
        replaced("stop_time = 40.0", "start_time = 2e10\nstop_time = 2.0000001e10"),
        2,
        "start_time: 20000000000.0 s is beyond the 9,007,199 s (2^53 ns",
    ),
    ("a step below 1 ns", replaced("step = 0.001", "step = 1e-12"), 2, "step: must be positive"),
    (
        "quantum 5e-324",
        replaced('"plant.x1 -> sensor.x",', '{ from = "plant.x1", to = "sensor.x", quantum = 5e-324 },'),
        2,
        "connections[1].quantum: 5e-324 is too small to round to",
    ),
    (
        "seed -1 with noise",
        lambda t: run(t, scenario(t, NOISY.replace("step = 0.001", "step = 0.001\nseed = -1"))),
        2,
        "seed: expected an integer >= 0, got -1",
    ),
    (
        "--seed -1 with noise",
        lambda t: run(t, scenario(t, NOISY), "--seed", "-1"),
        2,
        "--seed: expected an integer >= 0, got -1",
    ),
    (
        "an empty [record] table",
        lambda t: run(t, scenario(t, BASE + "\n[record]\n")),
        2,
        "record: the table is empty, so nothing would be recorded",
    ),
    (
        "TOML arrays 5000 deep",
        lambda t: run(t, scenario(t, "a = " + "[" * 5000 + "]" * 5000 + "\n")),
        2,
        "s.toml: TOML nested too deeply",
    ),
    (
        "TOML tables 3000 deep",
        lambda t: run(t, scenario(t, "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n")),
        2,
        "s.toml: TOML nested too deeply",
    ),
    (
        "export-fmu with a huge stop time",
        lambda t: ["export-fmu", T1, "-o", t / "out.fmu", "--stop-time", "1e300"],
        2,
        "--stop-time: 1e+300 s is beyond the",
    ),
    # values the FMUs declare out of range (finding 12)
    (
        "a negative noise_variance",
        lambda t: run(t, T1, "--set", "sensor.noise_variance=-1"),
        2,
        "instances.sensor.parameters.noise_variance: -1.0 is outside the range [0, inf] that Sensor declares",
    ),
    (
        "a negative sensor quantum",
        lambda t: run(t, T1, "--set", "sensor.quantum=-1e-9"),
        2,
        "instances.sensor.parameters.quantum: -1e-09 is outside the range [0, inf] that Sensor declares",
    ),
    (
        "an Integer above 32 bits",
        lambda t: run(t, T1, "--set", "sensor.seed=4294967296"),
        2,
        "sensor.parameters.seed: seed is an Int32: 4294967296 is out of range (-2147483648..2147483647)",
    ),
    (
        "an FMI 3 Int32 above 32 bits",
        lambda t: run(
            t,
            scenario(t, BASE.replace("step = 0.001", "step = 0.001\nfmi_version = 3")),
            "--set",
            "sensor.seed=4294967297",
        ),
        2,
        "is out of range (-2147483648..2147483647)",
    ),
    (
        "Reference form = 7",
        lambda t: run(t, T2, "--set", "reference.form=7"),
        2,
        "instances.reference.parameters.form: form: 7 is not an item of its enumeration",
    ),
    (
        "the Python implementation out of range",
        replaced(
            'model = "Sensor"', 'model = "Sensor"\nimplementation = "python"\nparameters = { noise_variance = -2.0 }'
        ),
        2,
        "noise_variance: -2.0 is outside the range [0, inf] that Sensor declares for noise_variance",
    ),
    (
        "--step-timeout 0",
        lambda t: run(t, T1, "--step-timeout", "0"),
        2,
        "--step-timeout: expected a positive number of seconds, got 0.0",
    ),
    ("--step-timeout nan", lambda t: run(t, T1, "--step-timeout", "nan"), 2, "--step-timeout: expected a positive"),
    # files that are no files (finding 9)
    ("the scenario is a FIFO", lambda t: run(t, fifo(t, "s.toml")), 2, "s.toml: not a regular file"),
    ("the scenario is /dev/zero", lambda t: run(t, "/dev/zero"), 2, "/dev/zero: not a regular file"),
    (
        "the FMU is a FIFO",
        lambda t: with_sensor(t, fifo(t, "x.fmu")),
        2,
        "x.fmu is not a regular file (an FMU is a zip archive)",
    ),
    (
        "the FMU is /dev/zero",
        lambda t: with_sensor(t, Path("/dev/zero")),
        2,
        "instances.sensor.fmu: /dev/zero is not a regular file",
    ),
    ("the FMU is a folder", lambda t: with_sensor(t, t), 2, "is not a regular file (an FMU is a zip archive)"),
    ("a zip bomb modelDescription", _bomb, 2, "zip entry 'modelDescription.xml' unpacks"),
    (
        "a modelDescription of 100 MiB",
        lambda t: with_sensor(t, declared(fmu_with(t), "modelDescription.xml", 100 << 20, 100 << 20)),
        2,
        "modelDescription.xml is 100.0 MiB, more than the 64.0 MiB frictwin reads",
    ),
    (
        "an archive of 3 GiB",
        lambda t: with_sensor(
            t, declared(fmu_with(t, {"resources/big.bin": b"x"}), "resources/big.bin", 3 << 30, 3 << 30)
        ),
        2,
        "unpacks to 3.0 GiB, more than the 2.0 GiB frictwin unpacks",
    ),
    (
        "a zip entry with a backslash",
        lambda t: with_sensor(t, fmu_with(t, {"resources\\evil.txt": b"x"})),
        2,
        "zip entry 'resources\\\\evil.txt' holds a backslash; refused",
    ),
    (
        "a zip entry with a drive",
        lambda t: with_sensor(t, fmu_with(t, {"C:evil.txt": b"x"})),
        2,
        "zip entry 'C:evil.txt' names a drive; refused",
    ),
    (
        "a zip entry climbing out",
        lambda t: with_sensor(t, fmu_with(t, {"resources/../../evil.txt": b"x"})),
        2,
        "zip entry 'resources/../../evil.txt' climbs out of the archive with '..'",
    ),
    (
        "an absolute zip entry",
        lambda t: with_sensor(t, fmu_with(t, {"/tmp/evil.txt": b"x"})),
        2,
        "zip entry '/tmp/evil.txt' is an absolute path",
    ),
    # outputs (findings 3, 4)
    (
        "-o an existing folder",
        lambda t: (t / "dir.mcap").mkdir() or ["run", T1, "-o", t / "dir.mcap"],
        2,
        "dir.mcap: is a folder, not a log file",
    ),
    (
        "-o in a folder that cannot be made",
        lambda t: ["run", T1, "-o", "/proc/frictwin-test/out.mcap"],
        2,
        "/proc/frictwin-test: cannot make the log's folder",
    ),
    (
        "-o in a folder that cannot be written",
        lambda t: ["run", T1, "-o", "/sys/out.mcap"],
        2,
        "/sys/out.mcap.part: cannot write (Permission denied)",
    ),
    (
        "a .part left by a killed run",
        lambda t: (t / "out.mcap.part").write_bytes(b"\x89MCAP0\r\n") and run(t, T1),
        2,
        "out.mcap.part: left by a run that did not finish; recover its samples with 'frictwin logs recover",
    ),
]


def _tmp_leftovers() -> set[str]:
    return {p.name for p in Path("/tmp").glob("frictwin-*") if p.name.split("-")[1] in INSTANCES}


@pytest.mark.parametrize("build,code,expected", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input_is_one_line_and_leaves_nothing_behind(tmp_path, env, cache, finished_log, build, code, expected):
    shutil.copy(finished_log, tmp_path / "out.mcap")
    argv = build(tmp_path)
    before, leftovers = digest(tmp_path), _tmp_leftovers()
    folders = sorted(p for p in tmp_path.rglob("*") if p.is_dir())
    proc = frictwin(*argv, env=env)
    assert proc.returncode == code, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("frictwin: error: ") and expected in proc.stderr, proc.stderr
    assert digest(tmp_path) == before  # the inputs and the earlier log unchanged, no partial output, no .part
    assert sorted(p for p in tmp_path.rglob("*") if p.is_dir()) == folders
    assert _tmp_leftovers() <= leftovers and not list(cache.glob(".*.unpacking"))


def test_case_count():
    assert len(CASES) >= 25


# -- outputs: busy, incomplete beside a finished log, a full disk, a deleted folder --------------


def _wait(proc: subprocess.Popen, part: Path, size: int = 300_000, timeout: float = 60) -> None:
    deadline = time.time() + timeout
    while not (part.exists() and part.stat().st_size > size):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline
        time.sleep(0.05)


def _long_run(out: Path, env, *more) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(T2), "-o", str(out), "--stop-time", "600", *more],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_busy_output_is_refused_at_once_naming_the_other_process(tmp_path, env):
    out = tmp_path / "t2.mcap"
    first = _long_run(out, env)
    try:
        _wait(first, out.with_name("t2.mcap.part"))
        began = time.monotonic()
        second = frictwin("run", T1, "-o", out, env=env)
        assert time.monotonic() - began < 10
        assert second.returncode == 2 and len(second.stderr.strip().splitlines()) == 1, second.stderr
        assert f"{out}.part: another run is writing this log (process {first.pid} (" in second.stderr, second.stderr
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=30)
        assert first.returncode == 130, err
    finally:
        if first.poll() is None:
            first.kill()
    log = read_log(out)  # the first run's log, whole
    assert log.finished and log.result["status"] == "interrupted" and log.run["scenario"] == "t2-tracking-ii"


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return session_fmus(tmp_path_factory)


def test_an_incomplete_run_never_replaces_a_finished_log(tmp_path, env, finished_log, fmus):
    out = tmp_path / "out.mcap"
    shutil.copy(finished_log, out)
    before = out.read_bytes()
    proc = frictwin(
        "run", scenario_with(fmus["hang", 2], tmp_path), "-o", out, "--stop-time", "5", "--step-timeout", "0.3", env=env
    )
    assert proc.returncode == 1, proc.stderr
    beside = tmp_path / "out-error.mcap"
    assert out.read_bytes() == before
    assert proc.stderr.strip().splitlines()[-1] == (
        f"log kept: 1000 samples up to t=0.999 s in {beside} (beside the finished log {out}, which is left as it was)"
    )
    assert read_log(beside).result["status"] == "error"
    done = frictwin("run", T1, "-o", out, "--stop-time", "0.5", env=env)  # a completed run replaces it
    assert done.returncode == 0 and read_log(out).result["samples"] == "501"


@pytest.fixture
def tiny_disk(tmp_path):
    """A 600 kB tmpfs (needs mount rights: root in this container), unmounted after the test."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_names_the_file_and_keeps_what_was_written(tiny_disk, env):
    out = tiny_disk / "t2.mcap"
    proc = frictwin("run", T2, "-o", out, "--stop-time", "600", env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith(f"frictwin: error: {out}.part: No space left on device; the run stopped at t="), line
    kept = out if out.exists() else out.with_name("t2.mcap.part")
    assert str(kept) in line
    log = read_log(kept)  # a finished log (status error), or a .part cut back to its last whole chunk
    n = len(log.topic("plant").times_ns)
    assert n >= 1000 and n % 1000 == 0 and not log.problems
    if kept == out:
        assert log.result["status"] == "error" and "No space left on device" in log.result["message"]


def test_a_deleted_folder_stops_the_run_and_the_log_is_made_again(tmp_path, env):
    folder = tmp_path / "results"
    out = folder / "t2.mcap"
    proc = _long_run(out, env)
    _wait(proc, out.with_name("t2.mcap.part"))
    shutil.rmtree(folder)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2, err
    [line] = err.strip().splitlines()
    assert (
        f"{out}.part: its folder {folder} was deleted during the run; it was made again with everything written "
        f"so far; the run stopped at t=" in line
    ), line
    assert f"its log {out} holds" in line and "(status error)" in line
    log = read_log(out)
    assert log.finished and log.result["status"] == "error" and len(log.topic("plant").times_ns) >= 2000


# -- the FMU cache (finding 14) -----------------------------------------------------------------


def test_fmus_are_unpacked_once_into_the_content_addressed_cache(tmp_path):
    cache = tmp_path / "cache"
    run_env = {**os.environ, "FRICTWIN_CACHE": str(cache)}
    two = scenario(
        tmp_path,
        BASE.replace('"sensor.y -> observer.y",', '"sensor.y -> observer.y", "plant.x1 -> s2.x",')
        + '\n[instances.s2]\nmodel = "Sensor"\n',
    )
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "orchestrator",
                "run",
                str(two),
                "-o",
                str(tmp_path / f"{i}.mcap"),
                "--stop-time",
                "0.5",
            ],
            cwd=ROOT,
            env=run_env,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(3)
    ]  # three processes unpack the same FMUs at once
    assert all(p.wait(timeout=120) == 0 for p in procs), [p.stderr.read() for p in procs]
    key = fmu_cache.digest(SENSOR)
    names = sorted(p.name for p in cache.iterdir())
    assert key in names and f"{key}.2" not in names  # the two Sensor instances of a process share one library
    assert len(names) == 4 and not [n for n in names if n.startswith(".")]  # 4 models, no half-unpacked folder
    assert (cache / key / "modelDescription.xml").read_bytes() == zipfile.ZipFile(SENSOR).read("modelDescription.xml")
    run_meta = read_log(tmp_path / "0.mcap").run
    assert run_meta["s2.path"] == run_meta["sensor.path"] == str(SENSOR)
    with open(tmp_path / "0.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.channel_message_counts[1] == 501
