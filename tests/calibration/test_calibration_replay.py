"""The observers on recorded data: the study twin-replay, and the logs it generates first.

The replay scenarios feed a log's y and u through input tables into the observers beside the
calibrated twin. Checked from the logs: the replayed signals are the recorded ones, the I&I
observer reaches the offline fit on same-model data, both observers' estimates against the fit,
and the twin's predicted speed against the synthetic rig's true speed (which only a synthetic rig
gives).
"""

from __future__ import annotations

import os
import shutil
import time

import numpy as np
import pytest

from orchestrator import cli, read_log
from orchestrator.paths import DATA_DIR
from orchestrator.studies import definitions, prepare
from orchestrator.studies.runner import run_studies


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin-replay")
    metrics = run_studies([definitions.load("twin-replay")], out, jobs=1, progress=False)["twin-replay"]
    return out / "twin-replay", metrics


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_the_replayed_signals_are_the_recorded_ones(replay):
    out, _ = replay
    for run, data in (("rig-ii", "stribeck-rig"), ("hydro-sm", "hydro-rig")):
        log, recorded = read_log(out / f"{run}.mcap"), read_log(DATA_DIR / "calibrations" / "measured" / f"{data}.mcap")
        for signal in ("sensor.y", "source.u"):
            assert np.array_equal(log.signal(signal)[1], recorded.signal(signal)[1]), (run, signal)


def test_ii_reaches_the_offline_fit_on_same_model_data(replay):
    _, m = replay
    ii = m["sines-ii"]
    assert ii["status"] == "completed"
    assert abs(ii["final_theta1_error"]) < 0.01 * 5.317 and abs(ii["final_theta2_error"]) < 0.01 * 11.6403
    assert ii["rms_speed_error"] < 1e-3  # rad/s, against the twin's speed over 10-20 s


def test_ii_estimates_are_closer_to_the_fit_than_sm_on_both_pendulum_data(replay):
    _, m = replay
    for data in ("rig", "sines"):
        ii, sm = m[f"{data}-ii"], m[f"{data}-sm"]
        assert ii["rms_speed_error"] < sm["rms_speed_error"], data
        for k in ("final_theta1_error", "final_theta2_error"):
            assert abs(ii[k]) < abs(sm[k]), (data, k)


def test_the_twin_predicts_the_rig_speed_and_the_hydro_observers_follow_it(replay):
    out, m = replay
    log = read_log(out / "rig-ii.mcap")
    t, twin = log.signal("plant.x2")
    truth = log.signal("truth.x2")[1]
    late = t >= 10e9
    error = rms(twin[late] - truth[late])
    print(f"twin speed against the rig's true speed over 10-20 s: RMS {error:.3g} rad/s of {rms(truth[late]):.3g}")
    assert error < 0.1 * rms(truth[late])
    for run in ("hydro-ii", "hydro-sm"):
        assert m[run]["rms_speed_error"] < 1e-3, run  # m/s, against the hydro twin over 1-2 s


def test_prepare_generates_a_log_when_missing_or_stale(tmp_path):
    scenario = tmp_path / "data.toml"
    shutil.copy(DATA_DIR / "calibrations" / "hydro-rig-data.toml", scenario)
    log = tmp_path / "measured" / "data.mcap"
    assert prepare.ensure_log(scenario, log)
    assert read_log(log).status == "completed"
    made = log.stat().st_mtime_ns
    assert not prepare.ensure_log(scenario, log) and log.stat().st_mtime_ns == made
    later = time.time() + 5
    os.utime(scenario, (later, later))
    assert prepare.ensure_log(scenario, log)
    assert not list(log.parent.glob(".*"))  # no temporary file left behind


def test_a_bad_prepare_entry_is_one_line(tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text('[[prepare]]\nscenario = "missing.toml"\nlog = "x.mcap"\n[runs.a]\nscenario = "t1-sine-ii.toml"\n')
    assert cli.main(["study", str(study), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "prepare[0].scenario" in err
