"""A sweep scores a run from its samples in memory (``--logs none``): the in-memory log must be
the log the recorder writes, so that its study metrics equal those from the MCAP file exactly,
and a run replayed into the recorder afterwards (``--logs failed``) is the same file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.logs.reader import read_log
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import ROOT, SCENARIO_DIR
from orchestrator.studies import metrics
from orchestrator.sweeps.points import Point
from orchestrator.sweeps.worker import Scoring, run_point

#: (scenario, stop time, overrides, window, excitation window): open loop, closed loop, hydro with
#: noise, and a run that diverges
RUNS = [
    ("t1-sine-sm-good-prior", 2.0, [], (1.0, math.inf), 1.2566370614359172),
    ("t2-tracking-ii", 1.5, [], (0.5, math.inf), 0.8975979010256552),
    ("hydro-2-sm", 0.5, [], (0.2, math.inf), 0.031415926535897934),
    ("t1-sine-ii", 1.0, ["plant.theta1=-1000"], (0.0, math.inf), 0.01),
]


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@pytest.mark.parametrize("name, stop, sets, window, span", RUNS)
def test_the_memory_log_scores_exactly_like_the_mcap_file(tmp_path, name, stop, sets, window, span):
    s = sc.load(SCENARIO_DIR / f"{name}.toml")
    sc.apply_overrides(s, stop_time=stop, sets=sets)
    memory = MemoryLog()
    result = run(s, [McapRecorder(tmp_path / "run.mcap"), memory])
    on_disk, in_memory = read_log(tmp_path / "run.mcap"), memory.log()
    assert in_memory.metadata == on_disk.metadata
    assert in_memory.status == on_disk.status == str(result.status)
    assert list(in_memory.topics) == list(on_disk.topics)
    for topic, t in on_disk.topics.items():
        m = in_memory.topics[topic]
        assert np.array_equal(m.times_ns, t.times_ns) and m.times_ns.dtype == t.times_ns.dtype
        assert list(m.fields) == list(t.fields) and m.schema == t.schema
        for f, values in t.fields.items():
            assert m.fields[f].dtype == values.dtype and np.array_equal(m.fields[f], values), (topic, f)
    expected = metrics.compute(metrics.signals(on_disk, "r"), window, span)
    got = metrics.compute(metrics.signals(in_memory, "r"), window, span)
    assert list(got) == list(expected)
    assert all(same(got[k], expected[k]) for k in expected), {
        k: (got[k], expected[k]) for k in expected if not same(got[k], expected[k])
    }
    replayed = tmp_path / "replayed.mcap"
    memory.replay(McapRecorder(replayed))
    assert replayed.read_bytes() == (tmp_path / "run.mcap").read_bytes()


def test_run_point_gives_the_row_of_the_studies_metrics(tmp_path):
    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    sc.apply_overrides(s, stop_time=1.0, sets=["sensor.noise_variance=1e-6", "sensor.seed=3"], seed=3)
    keys = ("rms_speed_error", "final_theta1_error", "rms_tracking_error", "excitation_lambda_min")
    point = Point("ii-x-s3", "ii", 3, {"sensor.noise_variance": 1e-6}, 0)
    outcome = run_point(s, point, Scoring((0.5, math.inf), 0.25, keys, "all"))
    row = outcome.row
    assert list(row) == ["run", "arm", "seed", "sensor.noise_variance", "status", "message", *keys, "wall_s"]
    assert row["status"] == "completed" and row["message"] == "" and row["wall_s"] > 0
    assert row["rms_tracking_error"] is None  # an open-loop run has no tracking error
    (tmp_path / "row.mcap").write_bytes(outcome.log)
    expected = metrics.compute(metrics.signals(read_log(tmp_path / "row.mcap"), "r"), (0.5, math.inf), 0.25)
    assert read_log(tmp_path / "row.mcap").run["seed"] == "3"
    for key in ("rms_speed_error", "final_theta1_error", "excitation_lambda_min"):
        assert row[key] == expected[key]
    quiet = run_point(s, point, Scoring((0.5, math.inf), 0.25, keys, "failed"))
    assert quiet.log is None and quiet.row["rms_speed_error"] == row["rms_speed_error"]


@pytest.mark.parametrize("name, stop, sets, window, span", RUNS[:3])
def test_a_sweep_computes_only_its_metrics_with_the_same_values(name, stop, sets, window, span):
    s = sc.load(SCENARIO_DIR / f"{name}.toml")
    sc.apply_overrides(s, stop_time=stop, sets=sets)
    memory = MemoryLog()
    run(s, [memory])
    full = metrics.compute(metrics.signals(memory.log(), "r"), window, span)
    for only in (("rms_speed_error",), ("chattering_index", "max_abs_u"), ("excitation_ratio",)):
        got = metrics.compute(metrics.signals(memory.log(), "r"), window, span, only=only)
        assert set(only) <= set(got) and all(same(got[k], full[k]) for k in got), only
        assert ("speed_chattering_index" in got) == ("chattering_index" in only)
        assert ("excitation_lambda_min" in got) == ("excitation_ratio" in only)
    point = Point("only", "a", 0, {}, 0)
    row = run_point(s, point, Scoring(window, span, ("rms_speed_error", "excitation_ratio"))).row
    assert row["rms_speed_error"] == full["rms_speed_error"] and row["excitation_ratio"] == full["excitation_ratio"]


@pytest.mark.parametrize("group, held", [(8, 64 << 20), (2, 64 << 20), (8, 1)])
def test_a_task_scored_in_groups_gives_each_run_its_own_row(tmp_path, monkeypatch, group, held):
    """``run_points`` co-simulates a group of runs before it scores them: every row (and log) is
    that of ``run_point`` alone, whatever the group's size and memory bound, a diverged run
    among them too; each one's time is its own, the master and the scoring."""
    from orchestrator.sweeps import worker

    monkeypatch.setattr(worker, "SCORE_GROUP", group)
    monkeypatch.setattr(worker, "SCORE_BYTES", held)
    keys = ("rms_speed_error", "final_theta1_error", "chattering_index", "excitation_ratio")
    runs = []
    for i, (seed, theta1) in enumerate([(1, 4.0), (2, 4.0), (3, -1000.0), (1, 6.0), (5, 4.0)]):
        s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
        sc.apply_overrides(
            s,
            stop_time=1.0,
            sets=["sensor.noise_variance=1e-6", f"sensor.seed={seed}", f"plant.theta1={theta1}"],
            seed=seed,
        )
        runs.append(
            (s, Point(f"r{i}", "a", seed, {"plant.theta1": theta1}, i), Scoring((0.5, math.inf), 0.25, keys, "failed"))
        )
    alone = [run_point(*r) for r in runs]
    grouped = worker.run_points(iter(runs))
    assert [o.row["status"] for o in grouped] == ["completed", "completed", "diverged", "completed", "completed"]
    for a, g in zip(alone, grouped, strict=True):
        assert [k for k in g.row] == [k for k in a.row]
        assert all(same(g.row[k], a.row[k]) for k in a.row if k != "wall_s"), (a.row, g.row)
        assert (g.log is None) == (a.log is None) and g.master_s < g.call_s < g.row["wall_s"]
    assert grouped[0].row["rms_speed_error"] != grouped[1].row["rms_speed_error"]
    logs = []
    for name, outcome in (("alone", alone[2]), ("grouped", grouped[2])):
        (tmp_path / f"{name}.mcap").write_bytes(outcome.log)
        logs.append(read_log(tmp_path / f"{name}.mcap"))
    assert logs[0].topics.keys() == logs[1].topics.keys() and logs[1].status == "diverged"
    for topic, t in logs[0].topics.items():
        assert all(np.array_equal(v, logs[1].topics[topic].fields[f], equal_nan=True) for f, v in t.fields.items())


def test_a_run_whose_metrics_fail_fails_alone_in_its_group(monkeypatch):
    """The metrics of a scoring group are computed together; when one run's cannot be (here its
    signals raise), that run's row says so and the others' rows are those of each run alone."""
    from orchestrator.studies import metrics
    from orchestrator.sweeps import worker

    keys = ("rms_speed_error", "chattering_index")
    runs = []
    for i in range(3):
        s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
        sc.apply_overrides(s, stop_time=1.0, sets=["sensor.noise_variance=1e-6", f"sensor.seed={i + 1}"], seed=i + 1)
        runs.append((s, Point(f"r{i}", "a", i + 1, {}, i), Scoring((0.5, math.inf), 0.25, keys)))
    alone = [run_point(*r) for r in runs]
    signals = metrics.signals

    def failing(log, name="", label=""):
        if name == "r1":
            raise ValueError("no such topic")
        return signals(log, name, label)

    monkeypatch.setattr(metrics, "signals", failing)
    grouped = worker.run_points(iter(runs))
    assert grouped[1].row["message"] == "metrics: ValueError: no such topic"
    assert grouped[1].row["rms_speed_error"] is None and grouped[1].row["status"] == "completed"
    for i in (0, 2):
        assert all(same(grouped[i].row[k], alone[i].row[k]) for k in alone[i].row if k != "wall_s")
        assert math.isfinite(grouped[i].row["chattering_index"])


REFERENCE = ROOT.parent / "shared" / "reference-fmus"


@pytest.mark.skipif(not REFERENCE.exists(), reason=f"the Reference FMUs are not at {REFERENCE}")
@pytest.mark.parametrize("fmi, model", [(3, "Feedthrough"), (2, "Feedthrough"), (3, "StateSpace")])
def test_a_log_in_memory_types_every_value_as_the_reader_does(tmp_path, fmi, model):
    """Integers (exactly, 64 bits too), booleans, strings, binary values and arrays: the in-memory
    log has the reader's columns, dtypes and values (``run_scenario(s, None).log``)."""
    from orchestrator import run_scenario

    starts = {"Int32_input": -7, "Boolean_input": True, "String_input": 'ünï "q"'}
    if fmi == 3:
        starts |= {"Int64_input": -(2**63), "UInt64_input": 2**64 - 1, "Binary_input": "00ff10"}
    parameters = ", ".join(f"{k} = {json.dumps(v)}" for k, v in starts.items()) if model == "Feedthrough" else ""
    path = tmp_path / "s.toml"
    path.write_text(
        f'stop_time = 0.5\nstep = 0.01\n[instances.m]\nfmu = "{REFERENCE / f"fmi{fmi}" / f"{model}.fmu"}"\n'
        + (f"parameters = {{ {parameters} }}\n" if parameters else "")
    )
    memory, recorded = run_scenario(path, None), run_scenario(path, tmp_path / "s.mcap")
    assert memory.completed and recorded.completed
    a, b = memory.log.topic("/m"), read_log(tmp_path / "s.mcap").topic("/m")
    assert list(a.fields) == list(b.fields) and len(b.fields) > 0 and np.array_equal(a.times_ns, b.times_ns)
    for name, column in b.fields.items():
        assert a.fields[name].dtype == column.dtype and a.fields[name].shape == column.shape, name
        assert a.fields[name].tolist() == column.tolist(), name
    if model == "Feedthrough":
        assert b.fields["String_output"][-1] == starts["String_input"] and b.fields["Int32_output"].dtype == np.int64
