"""A sweep whose runs start from a saved state (``from_state``): T2 saved at 5 s, swept to 10 s.

Each row is checked against an independent path: the point that keeps the scenario's gains
against the same sweep from t = 0 (the uninterrupted run: its metrics over [5, 10] s bit for
bit), a changed point against a fork of a run paused at 5 s in this process (``cosim.run.fork``,
FMU get/set state in memory, no state file) scored by the studies' metric code; ``frictwin
sweep`` on 2 Dask workers (the state travels with the runs) gives the same rows; then the sweep
file's refusals, one line each.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cosim.run import master
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.fork import start
from orchestrator.errors import UserError
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.paths import ROOT, SCENARIO_DIR
from orchestrator.studies import metrics
from orchestrator.sweeps import definitions, probe
from orchestrator.sweeps.points import expand, scenario_for
from orchestrator.sweeps.worker import Scoring, run_point

METRICS = ("rms_tracking_error", "u_total_variation", "chattering_index", "max_abs_u")
WINDOW = (5.0, 10.0)


def sweep_file(folder: Path, from_state: str | None, **extra: str) -> Path:
    lines = [
        'name = "t2-from-5s"',
        "stop_time = 10.0",
        "window = [5.0, 10.0]",
        f"metrics = {list(METRICS)!r}".replace("'", '"'),
        *([f'from_state = "{from_state}"'] if from_state else []),
        "[arms.ii]",
        f'scenario = "{extra.get("scenario", "t2-tracking-ii")}"',
        "[grid]",
        f'"{extra.get("swept", "controller.kp")}" = [1600.0, 3200.0]',
    ]
    path = folder / f"sweep-{len(list(folder.glob('sweep-*')))}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def rows(path: Path) -> dict[float, dict]:
    """Every point of the sweep file run in this process as a worker runs it, by its kp."""
    sweep = definitions.load(path)
    probe.check(sweep)
    scoring = Scoring(WINDOW, 1.0, METRICS)
    out = {}
    for point in expand(sweep):
        s = scenario_for(point, sweep.probes[point.arm], sweep.scales)
        out[point.values["controller.kp"]] = run_point(s, point, scoring, fresh=True).row
    return out


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("from-state")
    s = sc.load(SCENARIO_DIR / "t2-tracking-ii.toml")
    sc.apply_overrides(s, stop_time=5.0)
    assert master.run(s, [], save_state=folder / "t2-5s.state").completed
    return folder


def test_every_run_continues_the_state_as_a_run_from_t0_and_a_fork_would(saved):
    from_state = rows(sweep_file(saved, "t2-5s.state"))
    from_zero = rows(sweep_file(saved, None))
    assert all(r["status"] == "completed" for r in [*from_state.values(), *from_zero.values()])
    assert {k: from_state[1600.0][k] for k in METRICS} == {k: from_zero[1600.0][k] for k in METRICS}
    s = sc.load(SCENARIO_DIR / "t2-tracking-ii.toml")
    sc.apply_overrides(s, stop_time=10.0)
    log = MemoryLog()
    with start(s) as twin:
        twin.advance_to(5.0)
        (branch,) = twin.fork(1)
        branch.set("controller.kp", 3200.0)
        assert branch.run(observers=[log]).completed
    expected = metrics.compute(metrics.signals(log.log(), "fork"), WINDOW, 1.0, only=METRICS)
    assert {k: from_state[3200.0][k] for k in METRICS} == {k: expected[k] for k in METRICS}
    assert from_state[3200.0]["rms_tracking_error"] != from_zero[3200.0]["rms_tracking_error"]
    assert not math.isnan(from_state[3200.0]["rms_tracking_error"])


@pytest.mark.slow
def test_the_sweep_command_on_dask_workers_gives_the_same_rows(saved):
    path = sweep_file(saved, "t2-5s.state")
    out = saved / "out"
    done = subprocess.run(
        [sys.executable, "-m", "orchestrator", "sweep", str(path), "-o", str(out), "--workers", "2"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    with open(out / "results.csv", newline="") as f:
        got = {float(r["controller.kp"]): r for r in csv.DictReader(f)}
    expected = rows(path)
    assert set(got) == set(expected) == {1600.0, 3200.0}
    for kp, row in expected.items():
        assert [float(got[kp][m]) for m in METRICS] == [row[m] for m in METRICS], kp


@pytest.mark.parametrize(
    "state, extra, message",
    [
        ("missing.state", {}, r"from_state: .*missing\.state: no such state file$"),
        ("t2-5s.state", {"scenario": "t2-tracking-sm"}, r"from_state: .*a state of another scenario \(name: "),
        ("t2-5s.state", {"swept": "plant.x1_start"}, r'from_state: "plant\.x1_start": .*not a tunable parameter'),
    ],
)
def test_the_sweep_file_is_refused_in_one_line(saved, state, extra, message):
    with pytest.raises(UserError, match=message) as error:
        definitions.load(sweep_file(saved, state, **extra))
    assert "\n" not in str(error.value)
