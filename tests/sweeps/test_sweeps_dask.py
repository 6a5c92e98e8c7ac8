"""``frictwin sweep`` on real Dask clusters: a local cluster of 2 worker processes, and a
scheduler and workers started here as separate processes over TCP (run from another folder, so
they use the FMUs the client ships). Both give identical rows; every row equals a single run of
its point (``frictwin run`` and the Python front door, independently built from the sweep file)
scored by the studies' metric code; a worker killed mid-sweep loses no run; Ctrl-C keeps the
finished rows and ``--resume`` completes the sweep with the same values.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator import run_scenario
from orchestrator.logs.reader import read_log
from orchestrator.paths import FMU_DIR, ROOT, SCENARIO_DIR
from orchestrator.studies import metrics

SWEEP = """name = "small"
description = "four arms of T1 for the tests"
stop_time = 1.0
window = [0.5, inf]
excitation_window = 0.25
seeds = 2

[scales]
obs_vartheta = ["observer.vartheta"]

[arms.ii]
scenario = "t1-sine-ii"
label = "I&I"
[arms.ii.grid]
obs_vartheta = [0.5, 2.0]

[arms.sm]
scenario = "t1-sine-sm-good-prior"
label = "SM"
set = { "observer.alpha1" = 12.0 }

[arms.mc]
scenario = "t1-sine-ii"
[arms.mc.sample]
n = 2
method = "lhs"
seed = 3
"plant.theta1" = { uniform = [4.0, 6.5] }

[arms.unstable]
scenario = "t1-sine-ii"
set = { "plant.theta1" = -1000.0 }   # negative friction: the run diverges at t = 0.022 s

[grid]
"sensor.noise_variance" = [1e-8, 1e-6]
"""
ROWS = 2 * 2 * 2 + 2 * 2 + 2 * 2 * 2 + 2 * 2  # ii, sm, mc, unstable
LONG_ROWS = 3 * ROWS // 2  # with seeds = 3
PROGRESS = re.compile(r"^\S+: \d+/\d+ runs \(\d+ %\), \d\d:\d\d elapsed")  # orchestrator.progress's line


def frictwin(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
        **kw,
    )


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def values(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """The rows without the wall times."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("sweep-files")
    (tmp / "small.toml").write_text(SWEEP)
    # longer runs, so that a worker can be killed and a sweep interrupted while runs are in flight
    (tmp / "long.toml").write_text(
        SWEEP.replace("stop_time = 1.0", "stop_time = 4.0").replace("seeds = 2", "seeds = 3")
    )
    return {"small": tmp / "small.toml", "long": tmp / "long.toml", "tmp": tmp}


class Cluster:
    """A dask scheduler and workers, each a process started (and stopped) here, in another folder."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.file, self.workers = tmp, tmp / "scheduler.json", []
        self.scheduler = self._start(
            [
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(self.file),
            ],
            "scheduler",
        )
        deadline = time.monotonic() + 60
        while not self.file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]

    def _start(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        return subprocess.Popen([sys.executable, "-m", *args], cwd=self.tmp, stdout=log, stderr=subprocess.STDOUT)

    def add_worker(self) -> subprocess.Popen:
        n = len(self.workers)
        worker = self._start(
            [
                "distributed.cli.dask_worker",
                "--scheduler-file",
                str(self.file),
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--local-directory",
                str(self.tmp / f"w{n}"),
            ],
            f"w{n}",
        )
        self.workers.append(worker)
        return worker

    def wait_for(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=60)

    def stop(self) -> None:
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        c.add_worker()
        c.add_worker()
        c.wait_for(2)
        yield c
    finally:
        c.stop()


@pytest.fixture(scope="module")
def local(files) -> Path:
    out = files["tmp"] / "local"
    proc = frictwin("sweep", files["small"], "-o", out, "--workers", 2, "--logs", "failed")
    assert proc.returncode == 0, proc.stderr  # diverged runs are findings, not failures
    assert f"{ROWS} runs ({ROWS - 4} completed, 4 diverged)" in proc.stdout
    return out


@pytest.fixture(scope="module")
def remote(files, cluster) -> Path:
    out = files["tmp"] / "remote"
    proc = frictwin("sweep", files["small"], "-o", out, "--scheduler", cluster.address, "--logs", "failed")
    assert proc.returncode == 0, proc.stderr
    return out


def test_a_local_cluster_and_a_tcp_cluster_give_identical_results(local, remote):
    a, b = read_rows(local / "results.csv"), read_rows(remote / "results.csv")
    assert len(a) == ROWS and values(a) == values(b)
    assert list(a[0]) == [
        "run",
        "arm",
        "seed",
        "sensor.noise_variance",
        "obs_vartheta",
        "plant.theta1",
        "status",
        "message",
        "rms_speed_error",
        "final_theta1_error",
        "final_theta2_error",
        "max_abs_u",
        "peak_abs_u",
        "u_total_variation",
        "chattering_index",
        "speed_chattering_index",
        "speed_error_chattering_index",
        "excitation_lambda_min",
        "excitation_ratio",
        "wall_s",
    ]
    assert {r["status"] for r in a if r["arm"] == "unstable"} == {"diverged"}
    assert {r["status"] for r in a if r["arm"] != "unstable"} == {"completed"}
    assert all("doStep failed at t=0.022 s" in r["message"] for r in a if r["arm"] == "unstable")
    assert all(float(r["wall_s"]) > 0 for r in a)
    table = pq.read_table(local / "results.parquet").to_pylist()
    assert [r["run"] for r in table] == [r["run"] for r in a]
    for got, row in zip(table, a, strict=True):
        for key, text in row.items():
            expected = None if text == "" and key not in ("message",) else text
            value = got[key]
            assert (
                (value is None and expected is None)
                or str(value) == expected
                or (isinstance(value, float) and value == float(expected))
            ), (key, value, text)
    assert pq.read_schema(local / "results.parquet").field("seed").type == "int64"


def single_run(tmp: Path, row: dict[str, str], spec: dict, via_cli: bool) -> dict:
    """The row's point as one run (the command line or the Python front door), built from the sweep
    file, scored by the studies' code from its MCAP file."""
    arm = spec["arms"][row["arm"]]
    scenario = SCENARIO_DIR / f"{arm['scenario']}.toml"
    base = tomllib.loads(scenario.read_text())["instances"]
    seed = int(row["seed"])
    sets = [f"{k}={v!r}" for k, v in arm.get("set", {}).items()] + [f"sensor.seed={seed}"]
    for name in ("sensor.noise_variance", "plant.theta1"):
        if row[name]:
            sets.append(f"{name}={row[name]}")
    if row["obs_vartheta"]:
        sets.append(f"observer.vartheta={base['observer']['parameters']['vartheta'] * float(row['obs_vartheta'])!r}")
    log = tmp / f"{row['run']}.mcap"
    if via_cli:
        proc = frictwin(
            "run",
            scenario,
            "-o",
            log,
            "--stop-time",
            spec["stop_time"],
            "--seed",
            seed,
            *[a for s in sets for a in ("--set", s)],
        )
        assert proc.returncode == (0 if row["status"] == "completed" else 1), proc.stderr
    else:
        run_scenario(scenario, log, stop_time=spec["stop_time"], sets=sets, seed=seed)
    return metrics.compute(metrics.signals(read_log(log), row["run"]), tuple(spec["window"]), spec["excitation_window"])


def test_every_row_equals_a_single_run_of_its_point(local, files, tmp_path):
    spec = tomllib.loads(SWEEP)
    rows = read_rows(local / "results.csv")
    cli_rows = {next(r["run"] for r in rows if r["arm"] == arm) for arm in spec["arms"]}  # one per arm by the CLI
    checked = 0
    for row in rows:
        expected = single_run(tmp_path, row, spec, row["run"] in cli_rows)
        for key in (
            "rms_speed_error",
            "final_theta1_error",
            "final_theta2_error",
            "max_abs_u",
            "u_total_variation",
            "chattering_index",
            "speed_error_chattering_index",
            "excitation_lambda_min",
            "excitation_ratio",
        ):
            value = expected[key]
            if math.isfinite(value):
                assert float(row[key]) == value, (row["run"], key, row[key], value)  # repr: exact
            else:
                assert row[key] == "", (row["run"], key, row[key])
            checked += 1
        assert row["status"] == expected["status"]
    assert checked == 9 * ROWS


def test_failed_runs_keep_their_logs_and_the_fmus_travel_with_the_work(local, remote):
    for out in (local, remote):
        rows = read_rows(out / "results.csv")
        logs = sorted(p.stem for p in (out / "logs").glob("*.mcap"))
        assert logs == sorted(r["run"] for r in rows if r["status"] != "completed")
        log = read_log(out / "logs" / f"{logs[0]}.mcap")
        assert log.status == "diverged" and log.finished and log.run["plant.model"] == "Pendulum"
    # the TCP workers ran the FMUs the client shipped, written into their own folders
    path = Path(log.run["plant.path"])
    assert "frictwin-fmus-" in str(path) and not path.is_relative_to(FMU_DIR)
    assert path.name == "Pendulum.fmu" and path.parent.name == "fmi2"


def test_report_and_figures(local):
    report = (local / "report.md").read_text()
    assert report.startswith("# Sweep small") and f"{ROWS} runs: 20 completed, 4 diverged" in report
    for png in ("vs-obs_vartheta.png", "vs-sensor.noise_variance.png", "vs-plant.theta1.png", "heatmap-ii.png"):
        assert f"]({png})" in report
        assert (local / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the per-arm medians are numpy's over the completed rows
    rows = read_rows(local / "results.csv")
    sm = [float(r["rms_speed_error"]) for r in rows if r["arm"] == "sm"]
    line = next(ln for ln in report.split("### SM (`sm`)")[1].splitlines() if ln.startswith("| RMS speed error"))
    cells = [c.strip() for c in line.split("|")[2:-1]]
    assert cells[0] == f"{np.median(sm):.3g}" and cells[3] == f"{min(sm):.3g}" and cells[4] == f"{max(sm):.3g}"
    assert "| `unstable` |" in report and "| 4 | 4 |" in report  # 4 runs, 4 not completed


def test_a_worker_killed_mid_sweep_loses_no_run(files, cluster):
    victim = cluster.add_worker()
    cluster.wait_for(3)
    out = files["tmp"] / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "orchestrator",
            "sweep",
            str(files["long"]),
            "-o",
            str(out),
            "--scheduler",
            cluster.address,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_rows(out / "results.csv", 3, proc)
    victim.kill()
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    rows = read_rows(out / "results.csv")
    assert len(rows) == len({r["run"] for r in rows}) == LONG_ROWS


def wait_for_rows(path: Path, n: int, proc: subprocess.Popen, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and len(path.read_text().splitlines()) > n:
            return
        assert proc.poll() is None, f"the sweep ended early: {proc.communicate()}"
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows in {path} after {timeout} s")


def ctrl_c(sweep: Path, out: Path, *options: str) -> tuple[int, str, float]:
    """The sweep interrupted as a terminal's Ctrl-C does once it has 4 rows: its exit code, its
    stderr and the seconds it took to end after the signal."""
    # SIGINT to the whole process group (the local workers too); SIGINT as a terminal leaves it
    # (a shell without job control starts background jobs with it ignored)
    command = [sys.executable, "-m", "orchestrator", *options, "sweep", str(sweep), "-o", str(out), "--workers", "2"]
    proc = subprocess.Popen(
        command,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    wait_for_rows(out / "results.csv", 4, proc)
    os.killpg(proc.pid, signal.SIGINT)
    sent = time.monotonic()
    _, stderr = proc.communicate(timeout=120)
    # a loaded machine may reach the progress lines (every 5 s off a terminal) before 4 rows
    stderr = "".join(line for line in stderr.splitlines(keepends=True) if not PROGRESS.match(line))
    return proc.returncode, stderr, time.monotonic() - sent


def test_ctrl_c_keeps_the_finished_rows_and_resume_completes_the_sweep(files):
    out = files["tmp"] / "interrupted"
    code, stderr, _ = ctrl_c(files["long"], out)
    assert code == 130, stderr
    assert "Traceback" not in stderr and stderr.count("\n") == 1 and "--resume continues" in stderr, stderr
    kept = read_rows(out / "results.csv")
    assert 4 <= len(kept) < LONG_ROWS and all(r["status"] and r["wall_s"] for r in kept)
    assert len(read_rows(out / "results.csv")) == pq.read_metadata(out / "results.parquet").num_rows
    resumed = frictwin("sweep", files["long"], "-o", out, "--workers", 1, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert f"{len(kept)} already done" in resumed.stdout
    rows = read_rows(out / "results.csv")
    assert len(rows) == len({r["run"] for r in rows}) == LONG_ROWS
    by_id = {r["run"]: r for r in rows}
    assert all(by_id[r["run"]] == r for r in kept)  # the kept rows are untouched, wall times included
    killed = files["tmp"] / "killed" / "results.csv"
    if killed.exists():  # the same sweep on 3, then 2 TCP workers: the same values, in the same order
        assert values(rows) == values(read_rows(killed))


def test_ctrl_c_ends_a_quiet_sweep_too(files):
    """``frictwin -q`` imports the progress module before the sweep blocks SIGINT in every thread:
    were a thread started then (numpy's BLAS pool, of one thread per CPU), the kernel could hand it
    the Ctrl-C, lost."""
    imported = "import sys; from orchestrator import cli, progress; print('numpy' in sys.modules)"
    assert (
        subprocess.run([sys.executable, "-c", imported], capture_output=True, text=True, cwd=ROOT).stdout == "False\n"
    )
    out = files["tmp"] / "quiet"
    code, stderr, took = ctrl_c(files["long"], out, "-q")
    assert code == 130 and took < 10, (code, took, stderr)
    assert stderr.startswith("frictwin: interrupted: ") and stderr.count("\n") == 1, stderr
    assert 4 <= len(read_rows(out / "results.csv")) < LONG_ROWS


def _malloc_environment() -> dict[str, str | None]:
    return {k: os.environ.get(k) for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")}


def test_a_local_worker_keeps_freed_memory_for_the_next_runs(monkeypatch):
    """A local cluster's workers start with glibc's thresholds of ``execution.MALLOC`` (not
    distributed's MALLOC_TRIM_THRESHOLD_=65536), unless the environment says otherwise."""
    from orchestrator.sweeps import execution

    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "123456789")
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    with execution.client(1, None) as c:
        c.wait_for_workers(1)
        (seen,) = c.run(_malloc_environment).values()
    assert seen == {
        "MALLOC_MMAP_THRESHOLD_": execution.MALLOC["MALLOC_MMAP_THRESHOLD_"],
        "MALLOC_TRIM_THRESHOLD_": "123456789",
    }
