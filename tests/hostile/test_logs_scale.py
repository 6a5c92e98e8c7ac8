"""Logs at any scale and in any state (issue 28): ``logs export`` of thousands of topics under a
low open-files limit, ``compare`` in time linear in the topics, payloads and schemas nested
thousands deep, a truncated log (exported as far as it goes, exit 1), ``logs recover`` of a
``.part`` a live run still writes (refused). The logs are written by mcap's own writer."""

from __future__ import annotations

import csv
import json
import os
import resource
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from orchestrator.logs.compare import compare
from orchestrator.paths import ROOT
from tests.support.hostile_faults import ended, frictwin, one_line, start, wait_until
from tests.support.logs_make import cut, official


def topics(n: int) -> tuple[str, ...]:
    return tuple(f"/t{i}" for i in range(n))


def limited(files: int):
    """A child's open-files limit (soft and hard)."""
    return lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (files, files))


def test_export_of_thousands_of_topics_under_a_low_open_files_limit(tmp_path):
    log = official(tmp_path / "many.mcap", 3, topics=topics(2000))
    out = tmp_path / "csv"
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "logs", "export", log, "--csv", out],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limited(128),
    )
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    files = sorted(out.iterdir())
    assert len(files) == 2000 and not list(out.glob("*.part"))
    with open(out / "t1234.csv", newline="") as f:
        assert list(csv.reader(f)) == [
            ["t", "x", "y"],
            ["0.0", "0.0", "-0.0"],
            ["0.001", "0.125", "-1.0"],
            ["0.002", "0.25", "-2.0"],
        ]


@pytest.mark.slow
def test_export_of_65535_channels_writes_every_file(tmp_path):
    log = official(tmp_path / "max.mcap", 2, topics=topics(65535))
    out = tmp_path / "csv"
    proc = subprocess.run(
        [sys.executable, "-m", "orchestrator", "logs", "export", log, "--csv", out],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        preexec_fn=limited(1024),
    )
    assert proc.returncode == 0 and not proc.stderr, proc.stderr[-2000:]
    assert len(os.listdir(out)) == 65535 and (out / "t65534.csv").read_text().count("\n") == 3


@pytest.mark.slow
def test_compare_time_grows_linearly_with_the_topics(tmp_path):
    """CPU time of compare for 1000 and 4000 topics: quadratic growth (16x) was 3.2 s at 4000."""
    cpu = {}
    for n in (1000, 4000):
        log = official(tmp_path / f"t{n}.mcap", 3, topics=topics(n))
        compare(log, log)  # warm: imports, caches
        began = time.process_time()
        result = compare(log, log)
        cpu[n] = time.process_time() - began
        assert len(result) == 2 * n and result.passed and all(d.samples == 3 for d in result)
    assert cpu[4000] < 7 * cpu[1000], cpu


@pytest.mark.parametrize(
    "depth", [100_000, pytest.param(2000, marks=pytest.mark.slow), pytest.param(65, marks=pytest.mark.slow)]
)
def test_a_deeply_nested_payload_is_left_out_in_one_line(tmp_path, depth):
    def message(i: int, _: str) -> bytes:
        return b'{"t": %r, "x": %r, "y": %s}' % (i / 1000, i / 8, b"[" * (depth - 1) + b"]" * (depth - 1))

    log = official(tmp_path / "deep.mcap", 4, message=message, schema={"type": "object"})
    proc = frictwin("logs", "export", log, "--csv", tmp_path / "csv")
    assert proc.returncode == 1, proc.stderr
    assert "messages that are not JSON objects of at most 64 levels are left out" in one_line(proc.stderr)
    proc = frictwin("compare", log, log)
    assert proc.returncode == 2 and "no signal frictwin can compare" in one_line(proc.stderr)
    assert frictwin("logs", "info", log).returncode == 0


def test_a_payload_64_levels_deep_is_read(tmp_path):
    log = official(
        tmp_path / "deep.mcap",
        4,
        message=lambda i, _: b'{"t": %r, "x": %r, "y": %s}' % (i / 1000, i / 8, b"[" * 63 + b"]" * 63),
        schema={"type": "object"},
    )
    proc = frictwin("logs", "export", log, "--csv", tmp_path / "csv")
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    assert (tmp_path / "csv" / "a.csv").read_text().splitlines()[2].startswith("0.001,0.125,")


def test_a_schema_nested_thousands_deep_is_not_recursed_into(tmp_path):
    schema = b'{"type": "object", "properties": {"x": {"type": "number"}, "z": ' + b"[" * 5000 + b"]" * 5000 + b"}}"
    log = official(tmp_path / "schema.mcap", 3, schema=schema)
    proc = frictwin("logs", "export", log, "--csv", tmp_path / "csv")
    assert proc.returncode == 1
    assert "its jsonschema is not JSON of at most 64 levels; fields taken from the data" in one_line(proc.stderr)
    assert (tmp_path / "csv" / "a.csv").read_text().splitlines()[:2] == ["t,x,y", "0.0,0.0,-0.0"]


def test_export_of_a_truncated_log_writes_what_it_read_and_exits_1(tmp_path):
    full = official(tmp_path / "full.mcap", 20_000, topics=("/a", "/b"), chunk_size=32 << 10)
    part = cut(full, full.stat().st_size // 2, "half.mcap")
    proc = frictwin("logs", "export", part, "--csv", tmp_path / "csv")
    assert proc.returncode == 1
    line = one_line(proc.stderr)
    assert "the writer did not finish (no footer)" in line and "the CSVs hold what it had written" in line, line
    with open(full, "rb") as f:  # the same rows as the full log's first ones, by mcap's reader
        expected = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/a"]
    rows = (tmp_path / "csv" / "a.csv").read_text().splitlines()[1:]
    assert 1000 < len(rows) < 20_000
    assert [float(r.split(",")[1]) for r in rows] == [e["x"] for e in expected[: len(rows)]]
    assert not list((tmp_path / "csv").glob("*.part"))


def test_recover_refuses_a_part_whose_run_is_still_writing_it(tmp_path):
    log = tmp_path / "live.mcap"
    part = tmp_path / "live.mcap.part"
    proc = start("run", "t1-sine-ii", "--stop-time", "60", "--realtime", "-o", log)
    try:
        wait_until(lambda: part.exists() and part.stat().st_size > 10_000, proc, 60)
        for extra in ([], ["-o", tmp_path / "copy.mcap"]):
            got = frictwin("logs", "recover", part, *extra)
            assert got.returncode == 2, got.stderr
            line = one_line(got.stderr)
            assert f"{part}: a run is still writing this log (process {proc.pid}" in line, line
        assert not log.exists() and not (tmp_path / "copy.mcap").exists()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        code, _, _, _ = ended(proc, timeout=30)
    assert code == 130 and log.exists() and not part.exists()
