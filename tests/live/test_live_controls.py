"""Run controls (``cosim.controls``): what may be set while a run goes on, and exactly when a
change takes effect, for FMI 2.0, FMI 3.0 and Python instances, without a server in between."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.algorithm import Algorithm
from orchestrator.cosim.run.master import Observer, run
from orchestrator.cosim.run.scenario import apply_overrides
from orchestrator.cosim.run.system import System
from orchestrator.cosim.supervision.controls import Refused, RunControls, read_value
from orchestrator.logs.reader import read_log
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import SCENARIO_DIR

T2 = SCENARIO_DIR / "t2-tracking-ii.toml"
KINDS = {"fmi2": "", "fmi3": "fmi_version = 3\n", "python": 'implementation = "python"\n'}


def t2(tmp_path: Path, kind: str) -> sc.Scenario:
    """T2 with the controller as ``kind``, recording u and kp, 1 s."""
    text = T2.read_text().replace(
        'model = "AdaptiveTrackingController"\n', f'model = "AdaptiveTrackingController"\n{KINDS[kind]}'
    )
    path = tmp_path / f"t2-{kind}.toml"
    path.write_text(text + '\n[record]\nplant = ["x1"]\ncontroller = ["u", "kp"]\n')
    s = sc.load(path)
    apply_overrides(s, stop_time=1.0, step=None, sets=[], coupling=None, seed=None)
    return s


@pytest.mark.parametrize("kind", list(KINDS))
def test_what_may_be_set(tmp_path: Path, kind: str) -> None:
    system = System(t2(tmp_path, kind))
    try:
        Algorithm(system, system.scenario).initialize()
        controls = RunControls()
        controls.bind(system)
        kp = controls.parameters["controller.kp"]
        assert kp.tunable and kp.value == 1600.0
        assert not controls.parameters["observer.x2_hat_start"].tunable
        for name, value, says in [
            ("controller.nope", 1.0, "no such parameter"),
            ("observer.x2_hat_start", 1.0, "is a fixed parameter"),
            ("controller.kp", "fast", "expected a number"),
            ("controller.kp", True, "expected a number"),
            ("controller.kp", float("inf"), "finite"),
            ("reference.b", -1.0, "outside its range [0, inf]"),
            ("reference.form", 7, "not an item of its enumeration"),
        ]:
            with pytest.raises(Refused, match=re.escape(says)):
                controls.request(name, value)
        assert not controls.pending.value, "nothing refused is queued"
        assert controls.request("controller.kp", 2000) == 2000.0 and controls.pending.value == 1
        assert controls.request("reference.form", "rich") == 2
        changes = controls.apply(7, 7_000_000)
        assert [(c.name, c.old, c.new, c.k, c.error) for c in changes] == [
            ("controller.kp", 1600.0, 2000.0, 7, ""),
            ("reference.form", 0, 2, 7, ""),
        ]
        assert not controls.pending.value
        slave = system.slaves["controller"]
        assert read_value(slave, slave.variables["kp"]) == 2000.0 == controls.parameters["controller.kp"].value
    finally:
        system.close()


class AskAt(Observer):
    """An observer that asks for a change while handling the batch ending at ``t_ns`` (as a
    live client's request arrives between two communication points) and keeps the changes."""

    def __init__(self, controls: RunControls, t_ns: int, name: str, value) -> None:
        self.controls, self.t_ns, self.name, self.value = controls, t_ns, name, value
        self.changes = []

    def begin(self, info) -> None:
        pass

    def samples(self, times_ns, values) -> None:
        if times_ns[-1] == self.t_ns:
            self.controls.request(self.name, self.value)

    def changed(self, change) -> None:
        self.changes.append(change)

    def end(self, result) -> None:
        pass


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_change_takes_effect_at_the_next_communication_point(tmp_path: Path, kind: str) -> None:
    """Asked for after the sample at 0.349 s (the end of a 50 ms batch): kp is 2500 from 0.35 s
    on, in the log's kp, in the events channel and in the trajectory (u differs from 0.35 s, x1
    from 0.351 s)."""
    controls = RunControls()
    asker = AskAt(controls, 349_000_000, "controller.kp", 2500.0)
    live, same = tmp_path / "live.mcap", tmp_path / "same.mcap"
    r = run(t2(tmp_path, kind), [McapRecorder(live, events=True), asker], controls=controls, batch_ns=50_000_000)
    assert r.completed, r.message
    assert run(t2(tmp_path, kind), [McapRecorder(same)]).completed
    (change,) = asker.changes
    assert (change.k, change.received_k, change.t_ns) == (350, 349, 350_000_000)
    a, b = read_log(live), read_log(same)
    t, kp = a.signal("controller.kp")
    k = int(np.searchsorted(t, 350_000_000))
    assert (kp[:k] == 1600.0).all() and (kp[k:] == 2500.0).all()
    u, u0 = a.signal("controller.u")[1], b.signal("controller.u")[1]
    assert (u[:k] == u0[:k]).all() and u[k] != u0[k]
    x, x0 = a.signal("plant.x1")[1], b.signal("plant.x1")[1]
    assert (x[: k + 1] == x0[: k + 1]).all() and x[k + 1] != x0[k + 1]
    events = a.topics["/frictwin/events"]
    assert list(events.times_ns) == [350_000_000] and events["new"][0] == 2500.0
    assert "/frictwin/events" not in b.topics
