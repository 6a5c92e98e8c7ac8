"""Signals, hung, crashing and exiting FMUs, and killed studies (issue 10, findings 5, 6, 7, 14).

The FMUs are our Sensor with one line of its C changed (``tests/support/run_fmus.py``): from t = 1.5 s
its doStep hangs, dereferences NULL, aborts, calls exit(3) or overflows its stack, after the
first simulated second was flushed. Every run is a real ``frictwin`` process; the logs are checked with mcap's reader.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from orchestrator.logs.reader import read_log
from orchestrator.paths import ROOT, SCENARIO_DIR
from tests.support.run_fmus import TRIGGER, scenario_with, session_fmus

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
CALL = f"instance 'sensor' (Sensor): fmi{{}}DoStep in the step from t={TRIGGER} s"


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return session_fmus(tmp_path_factory)


@pytest.fixture
def env(tmp_path):
    """The runs' environment: their own FMU cache."""
    return {**os.environ, "FRICTWIN_CACHE": str(tmp_path / "cache")}


def start(*args, env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def frictwin(*args, env, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def finished(path: Path) -> dict[str, str]:
    """The frictwin.result of a finished log, read by mcap's reader with its CRCs checked."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}["frictwin.result"]


def wait_for_samples(proc: subprocess.Popen, part: Path, samples: int, timeout: float = 60) -> None:
    """Until the .part holds ``samples`` per topic (the run goes on or hangs after them)."""
    deadline = time.time() + timeout
    while True:
        assert proc.poll() is None, f"the run ended early ({proc.returncode}): {proc.communicate()[1]}"
        assert time.time() < deadline, "the run wrote nothing"
        if part.exists() and part.stat().st_size > 2000:
            try:
                if len(read_log(part).topic("plant").times_ns) >= samples:
                    return
            except Exception:  # noqa: BLE001 - a chunk being written
                pass
        time.sleep(0.05)


# -- Ctrl-C and SIGTERM ---------------------------------------------------------------------


@pytest.mark.parametrize("gap", [0.0, 0.002])
def test_ctrl_c_twice_within_milliseconds_finishes_the_log(tmp_path, env, gap):
    out = tmp_path / "t2.mcap"
    proc = start("run", T2, "-o", out, "--stop-time", "600", env=env)
    wait_for_samples(proc, out.with_name("t2.mcap.part"), 2000)
    proc.send_signal(signal.SIGINT)
    time.sleep(gap)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert not out.with_name("t2.mcap.part").exists() and "Traceback" not in err
    result = finished(out)
    assert result["status"] == "interrupted" and int(result["samples"]) >= 2000
    assert len(read_log(out).topic("plant").times_ns) == int(result["samples"])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_until_the_process_has_gone_end_nothing_more(tmp_path, env, sig):
    """A signal every half millisecond from the first to the process's end: the later ones
    come while the log is finished, the run gives its handler back, the command returns and the
    interpreter shuts down (which once set SIGINT back to SIG_DFL: killed, -2, in 10 of 10 tries)."""
    for i in range(4):
        out = tmp_path / f"t2-{i}.mcap"
        proc = start("run", T2, "-o", out, "--stop-time", "600", env=env)
        wait_for_samples(proc, out.with_name(f"t2-{i}.mcap.part"), 1000)
        sent = 0
        while proc.poll() is None and sent < 20_000:
            proc.send_signal(sig)
            sent += 1
            time.sleep(0.0005)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130, (i, sent, err)
        lines = err.splitlines()
        assert len(lines) == 2 and lines[0].startswith("frictwin: run interrupted: interrupted at step"), err
        result = finished(out)
        assert lines[1].startswith(f"log kept: {result['samples']} samples up to t=") and lines[1].endswith(f"in {out}")
        assert result["status"] == "interrupted" and int(result["samples"]) >= 1000
        assert len(read_log(out).topic("plant").times_ns) == int(result["samples"])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_hung_fmu_is_given_up_two_seconds_after_the_signal(tmp_path, env, fmus, sig):
    out = tmp_path / "hang.mcap"
    proc = start("run", scenario_with(fmus["hang", 2], tmp_path), "-o", out, "--stop-time", "10", env=env)
    wait_for_samples(proc, out.with_name("hang.mcap.part"), 1000)
    time.sleep(0.3)  # the sensor is in its endless doStep at t = 1.5 s
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    waited = time.monotonic() - sent
    assert proc.returncode == 130, err
    assert 1.8 < waited < 3.5, waited  # the 2 s grace, then the log is finished from another thread
    assert CALL.format(2) in err and "had not returned 2 s after the signal" in err, err
    assert f"log kept: 1000 samples up to t=0.999 s in {out}" in err
    result = finished(out)
    assert (result["status"], result["samples"]) == ("interrupted", "1000")
    assert not out.with_name("hang.mcap.part").exists()


def test_a_second_signal_ends_a_hung_run_at_once(tmp_path, env, fmus):
    out = tmp_path / "hang.mcap"
    proc = start("run", scenario_with(fmus["hang", 2], tmp_path), "-o", out, "--stop-time", "10", env=env)
    wait_for_samples(proc, out.with_name("hang.mcap.part"), 1000)
    time.sleep(0.3)
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - sent < 1.5, err
    assert "had not returned when a second signal came" in err
    assert finished(out)["status"] == "interrupted"


@pytest.mark.parametrize("fmi", [2, 3])
def test_step_timeout_names_the_hung_instance_and_call(tmp_path, env, fmus, fmi):
    out = tmp_path / "hang.mcap"
    began = time.monotonic()
    proc = frictwin(
        "run",
        scenario_with(fmus["hang", fmi], tmp_path),
        "-o",
        out,
        "--stop-time",
        "10",
        "--step-timeout",
        "0.5",
        env=env,
        timeout=60,
    )
    assert proc.returncode == 1, proc.stderr
    assert time.monotonic() - began < 15
    lines = proc.stderr.strip().splitlines()
    assert lines[0] == (
        f"frictwin: run error: {CALL.format(fmi)} did not return within the step timeout of 0.5 s: the instance is hung"
    ), proc.stderr
    assert lines[1] == f"log kept: 1000 samples up to t=0.999 s in {out}"
    result = finished(out)
    assert result["status"] == "error" and "did not return within the step timeout" in result["message"]


def test_a_step_timeout_does_not_fire_on_a_healthy_run(tmp_path, env):
    out = tmp_path / "t1.mcap"
    proc = frictwin(
        "run", SCENARIO_DIR / "t1-sine-ii.toml", "-o", out, "--stop-time", "3", "--step-timeout", "0.05", env=env
    )
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    assert finished(out)["status"] == "completed"


# -- crashing and exiting FMUs ----------------------------------------------------------------


@pytest.mark.parametrize(
    "kind,sig,name,fmi",
    [
        ("segfault", signal.SIGSEGV, "SIGSEGV", 2),
        ("segfault", signal.SIGSEGV, "SIGSEGV", 3),
        ("abort", signal.SIGABRT, "SIGABRT", 2),
        ("overflow", signal.SIGSEGV, "SIGSEGV", 2),
    ],
)
def test_a_crashing_fmu_is_named_and_its_part_is_readable(tmp_path, env, fmus, kind, sig, name, fmi):
    out = tmp_path / "crash.mcap"
    part = out.with_name("crash.mcap.part")
    proc = frictwin("run", scenario_with(fmus[kind, fmi], tmp_path), "-o", out, "--stop-time", "10", env=env)
    assert proc.returncode == -sig, proc.stderr
    assert proc.stderr.startswith(f"frictwin: fatal: {name}"), proc.stderr
    assert f"in {CALL.format(fmi)}; the unfinished log {part} holds the samples up to the last flush" in proc.stderr
    assert not out.exists() and part.exists()
    info = frictwin("logs", "info", part, env=env)
    assert info.returncode == 0 and "/sensor: 1000 messages" in info.stdout, info.stdout + info.stderr
    recovered = frictwin("logs", "recover", part, env=env)
    assert recovered.returncode == 0, recovered.stderr
    assert finished(out)["status"] == "recovered"
    assert len(read_log(out).topic("sensor").times_ns) == 1000


def test_an_fmu_that_calls_exit_is_named_and_the_log_finished(tmp_path, env, fmus):
    out = tmp_path / "exit.mcap"
    proc = frictwin("run", scenario_with(fmus["exit", 2], tmp_path), "-o", out, "--stop-time", "10", env=env)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines() == [
        f"frictwin: run error: {CALL.format(2)} called exit(3)",
        f"log kept: 1000 samples up to t=0.999 s in {out}",
    ]
    result = finished(out)
    assert result["status"] == "error" and "called exit(3)" in result["message"]


def test_without_the_native_guard_runs_work_and_say_so_once(tmp_path, env, fmus):
    code = (
        "import sys; from pathlib import Path; from orchestrator.cosim.supervision import guard; "
        "guard.LIBRARY = Path('/nonexistent/libfrictwin_guard.so'); from orchestrator import cli; "
        "sys.exit(cli.main(sys.argv[1:]))"
    )
    ok = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            "run",
            SCENARIO_DIR / "t1-sine-ii.toml",
            "-o",
            tmp_path / "a.mcap",
            "--stop-time",
            "1",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0 and ok.stderr.count("native guard is not built") == 1, ok.stderr
    crash = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            "run",
            scenario_with(fmus["segfault", 2], tmp_path),
            "-o",
            tmp_path / "b.mcap",
            "--stop-time",
            "10",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert crash.returncode == -signal.SIGSEGV and "frictwin: fatal" not in crash.stderr
    assert len(read_log(tmp_path / "b.mcap.part").topic("sensor").times_ns) == 1000


# -- studies ------------------------------------------------------------------------------------

STUDY = """name = "long"
title = "long runs"
paper = "-"
paper_findings = "-"
window = [1.0, inf]
""" + "".join(f'[runs.r{i}]\nscenario = "t2-tracking-ii.toml"\nlabel = "r{i}"\nstop_time = 300.0\n' for i in range(6))


def _study(tmp_path: Path, env) -> tuple[subprocess.Popen, Path]:
    (tmp_path / "long.toml").write_text(STUDY)
    out = tmp_path / "out"
    proc = start("study", tmp_path / "long.toml", "-o", out, "--jobs", "2", env=env)
    deadline = time.time() + 60
    while len([p for p in (out / "long").glob("*.mcap.part") if p.stat().st_size > 200_000]) < 2:
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.05)
    return proc, out / "long"


def _workers(pid: int) -> list[int]:
    listed = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in listed.split()]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"  # a zombie has exited
    except OSError:
        return False


def test_ctrl_c_on_a_study_returns_promptly_with_the_logs_finished(tmp_path, env):
    proc, folder = _study(tmp_path, env)
    workers = _workers(proc.pid)
    assert len(workers) == 2
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - sent < 5, err
    assert "study interrupted: 2 run(s) under way stopped" in err and "Traceback" not in err, err
    assert not list(folder.glob("*.part"))
    logs = sorted(folder.glob("*.mcap"))
    assert len(logs) == 2 and all(finished(p)["status"] == "interrupted" for p in logs)  # the 4 queued never ran
    assert not any(_alive(w) for w in workers)


def test_a_killed_study_leaves_no_worker_running(tmp_path, env):
    proc, folder = _study(tmp_path, env)
    workers = _workers(proc.pid)
    proc.kill()
    proc.communicate(timeout=30)
    deadline = time.time() + 5
    while any(_alive(w) for w in workers):
        assert time.time() < deadline, "a worker outlived its parent"
        time.sleep(0.05)
    logs = sorted(folder.glob("*.mcap"))  # the runs under way stopped at a step boundary
    assert len(logs) == 2 and all(finished(p)["status"] == "interrupted" for p in logs)
    assert not list(folder.glob("*.part"))
    assert not list(Path(env["FRICTWIN_CACHE"]).glob(".*.unpacking"))
