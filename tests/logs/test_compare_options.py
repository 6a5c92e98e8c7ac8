"""compare --window and --common: coverage and missing signals are checked where asked."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

CLI = [sys.executable, "-m", "orchestrator"]


def _log(tmp_path, name: str, t: np.ndarray, **columns: np.ndarray):
    npz = tmp_path / f"{name}.npz"
    np.savez(npz, time=t, **columns)
    out = tmp_path / f"{name}.mcap"
    subprocess.run(
        [*CLI, "logs", "import", str(npz), "--format", "columns", "-o", str(out)], check=True, capture_output=True
    )
    return out


@pytest.fixture
def logs(tmp_path):
    t = np.arange(0, 11) * 0.1
    a = _log(tmp_path, "a", t, **{"p.x": np.sin(t), "p.extra": t})
    b = _log(tmp_path, "b", t[1:], **{"p.x": np.sin(t[1:])})  # lacks t = 0 and p.extra
    return a, b


def _compare(a, b, *options):
    return subprocess.run([*CLI, "compare", str(a), str(b), *options], capture_output=True, text=True)


def test_a_missing_sample_and_signal_fail_by_default(logs):
    proc = _compare(*logs)
    assert proc.returncode == 1
    assert "B LACKS 1 SAMPLES (t 0 .. 0 s)" in proc.stdout and "ONLY IN A" in proc.stdout


def test_window_and_common_restrict_the_verdict_to_what_both_cover(logs):
    assert _compare(*logs, "--window", "0.1", "1.0").returncode == 1  # p.extra is still only in A
    assert _compare(*logs, "--common").returncode == 1  # t = 0 is still lacking
    proc = _compare(*logs, "--window", "0.1", "1.0", "--common")
    assert proc.returncode == 0, proc.stdout
    assert "not compared: p.extra (only in A)" in proc.stdout


def test_a_window_is_still_checked_for_coverage(logs):
    proc = _compare(*logs, "--window", "0.0", "1.0", "--common")
    assert proc.returncode == 1 and "B LACKS 1 SAMPLES" in proc.stdout


@pytest.mark.parametrize("window", [["1", "0"], ["nan", "1"], ["0", "inf"]])
def test_a_bad_window_is_one_line(logs, window):
    proc = _compare(*logs, "--window", *window)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--window" in proc.stderr
