"""``frictwin sweep`` under faults (issue 28): designs too large to plan, swept values outside the
model's ranges, damaged results files, a folder another sweep writes into, a peer that is no
Dask scheduler: one line and exit 2 before the first run. Slow: Ctrl-C and SIGTERM (foreground,
background, repeated; local and TCP clusters) end a sweep in seconds with exit 130, its rows and
no process kept; ``--resume`` continues; a hung FMU is one ``hung`` row per run; a stale lock is
taken over."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from orchestrator.sweeps import definitions, points
from tests.support.hostile_faults import (
    assert_none_left,
    descendants,
    ended,
    frictwin,
    one_line,
    start,
    wait_until,
)

SWEEP = """name = "faults"
description = "a sweep for the fault probes"
stop_time = {stop_time}
window = [0.5, inf]
excitation_window = 0.25
seeds = {seeds}
{extra}
[arms.ii]
scenario = "t1-sine-ii"
{arm}
"""


def sweep_file(folder: Path, name: str = "s.toml", stop_time: float = 1.0, seeds: int = 1, extra="", arm="") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(SWEEP.format(stop_time=stop_time, seeds=seeds, extra=extra, arm=arm))
    return path


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def env(tmp_path):
    return {**os.environ, "FRICTWIN_CACHE": str(tmp_path / "cache")}


def refused(tmp_path: Path, *args, env=None, within: float = 30.0) -> str:
    """The one line of a sweep refused with exit 2 (within seconds, before any run or results)."""
    began = time.monotonic()
    proc = frictwin("sweep", *args, env=env, timeout=120)
    took = time.monotonic() - began
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert took < within, took
    return one_line(proc.stderr)


# -- the design's size ------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra,arm,field",
    [
        ("", '[arms.ii.grid]\n"plant.theta1" = { linear = [4.0, 6.5], n = 1000000000 }', "n"),
        (
            "",
            '[arms.ii.grid]\n"plant.theta1" = { linear = [4.0, 6.5], n = 100000 }\n'
            '"sensor.noise_variance" = { linear = [0.0, 1e-6], n = 100000 }',
            "arms.ii",
        ),
        pytest.param(
            "",
            '[arms.ii.sample]\nn = 1000000000\n"plant.theta1" = { uniform = [4.0, 6.5] }',
            "n",
            marks=pytest.mark.slow,
        ),
        pytest.param(
            '[sample]\nn = 3000\n"plant.theta1" = { uniform = [4.0, 6.5] }', "", "arms", marks=pytest.mark.slow
        ),
    ],
    ids=["grid-1e9", "grid-1e5x1e5", "sample-1e9", "sample-x-seeds"],
)
def test_a_design_too_large_is_refused_before_planning(tmp_path, env, extra, arm, field):
    seeds = 1000 if field == "arms" else 1
    path = sweep_file(tmp_path, extra=extra, arm=arm, seeds=seeds)
    line = refused(tmp_path, path, "-o", tmp_path / "out", env=env, within=10)
    assert field in line and "more runs than a sweep may have" in line or "more than a sweep may have" in line, line
    assert not (tmp_path / "out").exists()


def test_seeds_by_the_billion_are_refused(tmp_path, env):
    path = sweep_file(tmp_path, seeds=1_000_000_000)
    line = refused(tmp_path, path, "-o", tmp_path / "out", env=env, within=10)
    assert "seeds: 1,000,000,000 is more runs than a sweep may have" in line, line


def test_a_million_points_are_counted_without_being_made(tmp_path):
    """1000 x 1000 grid points: counted from the axes, made one at a time as they are asked for, each
    id the full SHA-1 of the point's values (the 40-bit prefix collided in such a grid)."""
    path = sweep_file(
        tmp_path,
        arm='[arms.ii.grid]\n"plant.theta1" = { linear = [4.0, 6.5], n = 1000 }\n'
        '"sensor.noise_variance" = { linear = [0.0, 1e-6], n = 1000 }',
    )
    sweep = definitions.load(path)
    began = time.perf_counter()
    assert points.count(sweep) == 1_000_000
    made = points.points(sweep)
    first = [next(made) for _ in range(2000)]
    assert time.perf_counter() - began < 2.0
    for p in first[:5] + first[-5:]:
        canonical = json.dumps(sorted((k, repr(float(v))) for k, v in p.values.items()))
        assert p.run == f"ii-{hashlib.sha1(canonical.encode()).hexdigest()}-s1", p
    assert len({p.run for p in first}) == len(first) and [p.index for p in first] == list(range(2000))


# -- the values swept -------------------------------------------------------------------


@pytest.mark.parametrize(
    "arm,named",
    [
        ('[arms.ii.grid]\n"sensor.noise_variance" = [1e-8, -1.0]', "-1"),
        pytest.param(
            '[arms.ii.sample]\nn = 8\n"sensor.noise_variance" = { uniform = [-1.0, 1.0] }',
            "sensor.noise_variance",
            marks=pytest.mark.slow,
        ),
        pytest.param('set = { "sensor.noise_variance" = -0.5 }', "-0.5", marks=pytest.mark.slow),
    ],
    ids=["grid", "sample", "set"],
)
def test_a_swept_value_outside_the_models_range_is_refused_before_the_first_run(tmp_path, env, arm, named):
    path = sweep_file(tmp_path, arm=arm)
    line = refused(tmp_path, path, "-o", tmp_path / "out", env=env)
    assert (
        "sensor.noise_variance" in line
        and named in line
        and "is outside the range [0, inf] that Sensor declares" in line
    ), line
    assert not (tmp_path / "out" / "results.csv").exists()


# -- the results file and the folder ----------------------------------------------------


@pytest.mark.parametrize(
    "junk",
    [
        os.urandom(4096) + b"\xff\xfe",
        pytest.param(b"run,arm\x00,seed\n\x00\x00\x00", marks=pytest.mark.slow),
        pytest.param(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8, marks=pytest.mark.slow),
    ],
    ids=["random-bytes", "nul-bytes", "a-png"],
)
def test_resume_over_a_damaged_results_file_is_refused_in_one_line(tmp_path, env, junk):
    path = sweep_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_bytes(junk)
    line = refused(tmp_path, path, "-o", out, "--resume", env=env)
    assert str(out / "results.csv") in line and "results" in line, line
    assert (out / "results.csv").read_bytes() == junk  # left as it was
    line = refused(tmp_path, path, "-o", out, env=env)  # without --resume: not overwritten either
    assert str(out / "results.csv") in line and (out / "results.csv").read_bytes() == junk, line


HOLDER = """import sys, time
from pathlib import Path
from orchestrator.sweeps import folder_lock
with folder_lock.held(Path(sys.argv[1])):
    print("held", flush=True)
    time.sleep(120)
"""


def test_a_folder_another_sweep_writes_into_is_refused(tmp_path, env):
    """Another process holds the folder's lock (as a running sweep does): a second sweep, or a
    ``--resume``, is refused naming it; the lock file holds that process's pid."""
    path = sweep_file(tmp_path)
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parents[2]
    )
    try:
        assert holder.stdout.readline() == "held\n"
        assert (out / ".sweep.lock").read_text().strip() == str(holder.pid)
        line = refused(tmp_path, path, "-o", out, "--resume", env=env)
        assert f"another sweep is writing into this folder (process {holder.pid}" in line, line
        assert not (out / "results.csv").exists()
    finally:
        holder.kill()
        holder.wait()


def test_output_folder_that_is_a_file_is_refused(tmp_path, env):
    path = sweep_file(tmp_path)
    (tmp_path / "out").write_text("a file")
    line = refused(tmp_path, path, "-o", tmp_path / "out", env=env)
    assert str(tmp_path / "out") in line, line


# -- a peer that is no Dask scheduler ---------------------------------------------------


class Peer:
    """A TCP server on 127.0.0.1 that answers each connection with ``reply`` (None: never; b"http":
    as an HTTP server, only after a request; b"close": closes it at once)."""

    def __init__(self, reply: bytes | None) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.reply == b"http":
                conn.settimeout(30)
                try:
                    conn.recv(4096)
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                except OSError:
                    pass
            elif self.reply == b"close":
                conn.close()
            elif self.reply is not None:
                conn.sendall(self.reply)

    def close(self) -> None:
        self.server.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize(
    "reply,said",
    [
        (b"SSH-2.0-OpenSSH_9.6\r\n", "does not speak Dask's protocol"),
        pytest.param(
            (12).to_bytes(8, "little") + b"not msgpack!", "does not speak Dask's protocol", marks=pytest.mark.slow
        ),
        pytest.param(b"close", "closed the connection after 0 bytes", marks=pytest.mark.slow),
        pytest.param(b"refuse", "cannot connect (Connection refused)", marks=pytest.mark.slow),
    ],
    ids=["ssh-banner", "junk-frame", "closes", "nothing-listens"],
)
def test_a_scheduler_that_is_no_dask_scheduler_is_refused_at_once(tmp_path, env, reply, said):
    peer = Peer(reply)
    if reply == b"refuse":
        peer.close()
    try:
        line = refused(
            tmp_path, sweep_file(tmp_path), "--scheduler", f"tcp://127.0.0.1:{peer.port}", env=env, within=15
        )
        assert f"--scheduler tcp://127.0.0.1:{peer.port}" in line and said in line, line
    finally:
        peer.close()


@pytest.mark.slow
@pytest.mark.parametrize("reply", [None, b"http"], ids=["silent", "http"])
def test_a_silent_or_http_scheduler_is_refused_within_the_timeout(tmp_path, env, reply):
    from orchestrator.sweeps.execution import SCHEDULER_TIMEOUT

    peer = Peer(reply)
    try:
        line = refused(
            tmp_path,
            sweep_file(tmp_path),
            "--scheduler",
            f"127.0.0.1:{peer.port}",
            env=env,
            within=SCHEDULER_TIMEOUT + 15,
        )
        assert f"no answer as a Dask scheduler within {SCHEDULER_TIMEOUT:g} s" in line, line
    finally:
        peer.close()


# -- signals (slow: real clusters) ------------------------------------------------------


def _running_sweep(tmp_path: Path, env: dict, background: bool = False, extra: tuple = ()) -> tuple:
    path = sweep_file(tmp_path, "long.toml", stop_time=200.0, seeds=40)
    out = tmp_path / "out"
    proc = start("sweep", path, "-o", out, *extra, env=env, background=background)
    results = out / "results.csv"
    wait_until(lambda: results.exists() and len(results.read_text().splitlines()) > 2, proc, 180)
    return proc, path, out


@pytest.mark.slow
@pytest.mark.parametrize(
    "how,background",
    [("ctrl-c", False), ("ctrl-c", True), ("sigterm", False), ("ctrl-c x5", False)],
    ids=["foreground", "background", "sigterm-to-the-sweep", "ctrl-c-five-times"],
)
def test_a_signal_ends_a_local_sweep_within_seconds(tmp_path, env, how, background):
    proc, path, out = _running_sweep(tmp_path, env, background, ("--workers", "2"))
    workers = descendants(proc.pid)
    assert len(workers) >= 2
    sent = time.monotonic()
    if how == "sigterm":
        os.kill(proc.pid, signal.SIGTERM)  # the sweep alone, as `kill PID` does
    else:
        for i in range(5 if how.endswith("x5") else 1):
            os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the sweep and its workers
            time.sleep(0.01 * i)
    code, _, err, _ = ended(proc, timeout=60)
    took = time.monotonic() - sent
    assert code == 130 and took < 10, (code, took, err)
    line = one_line(err)
    assert "interrupted:" in line and "(--resume continues)" in line, line
    assert_none_left(workers)
    kept = rows(out / "results.csv")
    assert 2 <= len(kept) < 40 and all(r["status"] == "completed" for r in kept)
    assert not (out / ".sweep.lock").exists()
    if how == "sigterm":  # --resume continues where it stopped (runs shortened: the ids are the points')
        path.write_text(path.read_text().replace("stop_time = 200.0", "stop_time = 1.0"))
        resumed = frictwin("sweep", path, "-o", out, "--workers", "2", "--resume", env=env, timeout=600)
        assert resumed.returncode == 0, resumed.stderr
        assert f"{len(kept)} already done" in resumed.stdout
        done = rows(out / "results.csv")
        assert len(done) == len({r["run"] for r in done}) == 40
        assert [r for r in done if r["run"] in {k["run"] for k in kept}] == kept


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.5])
def test_ctrl_c_while_the_local_cluster_starts_ends_the_sweep(tmp_path, env, delay):
    """The cluster's workers start with SIGINT ignored: the Ctrl-C is the sweep's, not lost."""
    path = sweep_file(tmp_path, "long.toml", stop_time=200.0, seeds=40)
    proc = start("sweep", path, "-o", tmp_path / "out", "--workers", "2", env=env)
    assert "2 local workers" in proc.stdout.readline()  # the cluster starts now
    time.sleep(delay)
    started = descendants(proc.pid)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    code, _, err, _ = ended(proc, timeout=60)
    assert code == 130 and time.monotonic() - sent < 10, (code, err)
    done = re.search(r"interrupted: (\d+) of 40 runs", one_line(err))  # runs that diverge end early
    assert done and int(done.group(1)) < 40, err
    assert_none_left(started)


@pytest.mark.slow
def test_a_signal_ends_a_sweep_on_a_tcp_cluster_within_seconds(tmp_path, env):
    from tests.sweeps.test_sweeps_dask import Cluster

    (tmp_path / "cluster").mkdir()
    cluster = Cluster(tmp_path / "cluster")
    try:
        cluster.add_worker()
        cluster.add_worker()
        cluster.wait_for(2)
        proc, path, out = _running_sweep(tmp_path, env, extra=("--scheduler", cluster.address))
        sent = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        code, _, err, _ = ended(proc, timeout=60)
        assert code == 130 and time.monotonic() - sent < 10, (code, err)
        assert "(--resume continues)" in one_line(err)
        assert 2 <= len(rows(out / "results.csv")) < 40
        assert all(w.poll() is None for w in cluster.workers)  # the cluster is not the sweep's to stop
        assert not (out / ".sweep.lock").exists()
    finally:
        cluster.stop()


@pytest.mark.slow
def test_a_hung_fmu_is_one_hung_row_and_the_sweep_goes_on(tmp_path, env):
    from orchestrator import native
    from tests.support.run_fmus import build, scenario_with

    native.build()
    scenario_with(build("hang", tmp_path), tmp_path, "hang.toml")
    path = sweep_file(
        tmp_path,
        stop_time=3.0,
        seeds=3,
        extra="step_timeout = 1.0\n",
        arm='[arms.bad]\nscenario = "hang.toml"\n',
    )
    proc = start("sweep", path, "-o", tmp_path / "out", "--workers", "2", env=env)
    code, out, err, took = ended(proc, timeout=120)
    assert code == 1 and "Traceback" not in err, (code, err)
    assert "6 runs (3 completed, 3 hung)" in out, out
    got = rows(tmp_path / "out" / "results.csv")
    hung = [r for r in got if r["status"] == "hung"]
    assert sorted(r["arm"] for r in hung) == ["bad"] * 3
    assert all("did not return within the step timeout of 1 s: the instance is hung" in r["message"] for r in hung)
    assert all("t=1.5 s" in r["message"] for r in hung)
    assert {r["status"] for r in got if r["arm"] == "ii"} == {"completed"}
    assert_none_left(descendants(proc.pid))


@pytest.mark.slow
def test_a_stale_lock_is_taken_over_with_a_note(tmp_path, env):
    """A sweep killed with SIGKILL leaves its lock file: the next sweep takes it over, saying whose."""
    path = sweep_file(tmp_path, "long.toml", stop_time=200.0, seeds=40)
    out = tmp_path / "out"
    proc = start("sweep", path, "-o", out, "--workers", "1", env=env)
    wait_until(lambda: (out / "results.csv").exists(), proc, 120)
    workers = descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert_none_left(workers, timeout=30)
    assert (out / ".sweep.lock").read_text().strip() == str(proc.pid)
    path.write_text(path.read_text().replace("stop_time = 200.0", "stop_time = 0.5").replace("seeds = 40", "seeds = 2"))
    again = frictwin("sweep", path, "-o", out, "--workers", "1", "--resume", env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"taken over from process {proc.pid}, which is no longer running" in again.stderr, again.stderr
    assert not (out / ".sweep.lock").exists() and len(rows(out / "results.csv")) == 2
