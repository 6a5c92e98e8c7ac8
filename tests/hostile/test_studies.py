"""``frictwin study`` under signals: any number of Ctrl-C or SIGTERM, at any pace, ends it within
seconds with exit 130, the runs under way finished as ``interrupted`` logs, no ``.part`` and no
worker left behind (issue 28: a double Ctrl-C hung the parent on workers that ignored SIGINT)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.support.hostile_faults import assert_none_left, descendants, ended, start, wait_until

STUDY = """name = "long"
title = "long runs"
paper = "-"
paper_findings = "-"
window = [1.0, inf]
""" + "".join(f'[runs.r{i}]\nscenario = "t2-tracking-ii.toml"\nlabel = "r{i}"\nstop_time = 300.0\n' for i in range(6))


def result(path: Path) -> dict[str, str]:
    """The frictwin.result of a finished log, read by mcap's reader with its CRCs checked."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}["frictwin.result"]


def _running_study(tmp_path: Path, env: dict, background: bool = False):
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "long.toml").write_text(STUDY)
    out = tmp_path / "out"
    proc = start("study", tmp_path / "long.toml", "-o", out, "--jobs", "2", env=env, background=background)
    folder = out / "long"
    wait_until(lambda: len([p for p in folder.glob("*.mcap.part") if p.stat().st_size > 100_000]) >= 2, proc, 60)
    return proc, folder


@pytest.fixture
def env(tmp_path):
    return {**os.environ, "FRICTWIN_CACHE": str(tmp_path / "cache")}


@pytest.mark.parametrize(
    "sig,count,gap",
    [(signal.SIGINT, 2, 0.02), (signal.SIGINT, 6, 0.004), (signal.SIGTERM, 3, 0.0)],
    ids=["ctrl-c-twice", "ctrl-c-six-times", "sigterm-thrice"],
)
def test_any_number_of_signals_ends_a_study_within_seconds(tmp_path, env, sig, count, gap):
    proc, folder = _running_study(tmp_path, env)
    processes = descendants(proc.pid)
    assert len(processes) >= 2  # the two workers
    sent = time.monotonic()
    for _ in range(count):
        os.killpg(proc.pid, sig)  # as a terminal sends it: to the foreground process group
        time.sleep(gap)
    code, _, err, _ = ended(proc, timeout=30)
    took = time.monotonic() - sent
    assert code == 130 and took < 5, (code, took, err)
    assert "Traceback" not in err and err.strip().endswith("frictwin: interrupted"), err
    assert "study interrupted: 2 run(s) under way stopped" in err, err
    assert_none_left(processes)
    assert not list(folder.glob("*.part"))
    logs = sorted(folder.glob("*.mcap"))
    assert len(logs) == 2 and all(result(p)["status"] == "interrupted" for p in logs)
    assert all(int(result(p)["samples"]) > 1000 for p in logs)


@pytest.mark.slow
def test_repeated_ctrl_c_never_hangs_a_study(tmp_path, env):
    """Ten studies, each sent 2 to 4 Ctrl-C 0 to 30 ms apart (the hang was 4 times in 6)."""
    for k in range(10):
        proc, folder = _running_study(tmp_path / f"s{k}", env)
        processes = descendants(proc.pid)
        for i in range(2 + k % 3):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep((k * 7 + i * 3) % 31 / 1000)
        code, _, err, took = ended(proc, timeout=30)
        assert code == 130 and took < 5 and "Traceback" not in err, (k, code, took, err)
        assert_none_left(processes)
        assert all(result(p)["status"] == "interrupted" for p in folder.glob("*.mcap"))
        assert not list(folder.glob("*.part"))
