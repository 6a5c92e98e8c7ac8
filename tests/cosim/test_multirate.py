"""Instances of their own step (``step`` on an instance, a multiple of the scenario's).

T1 with its observer at 10 ms against a hand-written fmpy loop over the same FMUs (the observer
stepped every 10th point with h = 10 ms, its inputs sampled at its points), bit for bit; the
kernel against the Python loop, both couplings; a run resumed from a state saved between the
observer's points; the fields' checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.cosim.run import fork
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.errors import UserError
from orchestrator.paths import SCENARIO_DIR
from tests.cosim.test_kernel import assert_same, both
from tests.support.harness import Fmu
from tests.support.rows import Rows

EVERY = 10  # the observer steps every 10th point: 10 ms against the scenario's 1 ms
STOP = 2.0


def t1(stop: float = STOP, coupling: str = "ordered", observer_step: float | None = 0.01) -> sc.Scenario:
    s = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    s.coupling = coupling
    s.instances["observer"].step_ns = None if observer_step is None else round(observer_step * 1e9)
    sc.apply_overrides(s, stop_time=stop)
    return s


class HandLoop:
    """T1 stepped by a plain loop over fmpy (tests/support/harness.py), as the master's plan does:
    the initial exchange in initialisation mode, then per point k the steps from t_k (the
    observer's only at every 10th point, over 10 ms) and the exchange of point k + 1 (the
    observer's inputs set and its outputs read at its points only)."""

    def __init__(self, fmi: int, coupling: str) -> None:
        self.s = s = t1(coupling=coupling)
        self.jacobi = coupling == "jacobi"
        p = {name: s.instances[name].parameters for name in s.instances}
        self.source = Fmu("SignalSource", fmi, "source", **p["source"])
        self.plant = Fmu("Pendulum", fmi, "plant", **p["plant"])
        self.sensor = Fmu("Sensor", fmi, "sensor")
        self.observer = Fmu("IIObserverPendulum", fmi, "observer", **p["observer"])
        self.outs = [n for n, v in self.observer.vars.items() if v.causality == "output"]
        self.held: dict[str, float] = {}
        self.rows = {"plant.x1": [], "sensor.y": [], **{f"observer.{o}": [] for o in self.outs}}

    def ordered(self, k: int) -> None:
        held = self.held
        held["u"] = self.source.get("u")
        self.plant.set("u", held["u"])
        held["x1"] = self.plant.get("x1")
        self.sensor.set("x", held["x1"])
        held["y"] = self.sensor.get("y")
        if k % EVERY == 0:
            self.observer.set("y", held["y"])
            self.observer.set("u", held["u"])
            held.update((o, self.observer.get(o)) for o in self.outs)

    def sets(self, k: int) -> None:  # Jacobi: every input from the outputs read after the last step
        self.plant.set("u", self.held["u"])
        self.sensor.set("x", self.held["x1"])
        if k % EVERY == 0:
            self.observer.set("y", self.held["y"])
            self.observer.set("u", self.held["u"])

    def gets(self, k: int) -> None:
        held = self.held
        held["u"], held["x1"], held["y"] = self.source.get("u"), self.plant.get("x1"), self.sensor.get("y")
        if k % EVERY == 0:
            held.update((o, self.observer.get(o)) for o in self.outs)

    def record(self) -> None:
        self.rows["plant.x1"].append(self.held["x1"])
        self.rows["sensor.y"].append(self.held["y"])
        for o in self.outs:
            self.rows[f"observer.{o}"].append(self.held[o])

    def run(self) -> dict[str, np.ndarray]:
        s, fmus = self.s, (self.source, self.plant, self.sensor, self.observer)
        if self.jacobi:  # the initial outputs, the inputs set from them, in initialisation mode
            self.gets(0)
            self.sets(0)
        else:
            self.ordered(0)
        for fmu in fmus:
            fmu.start()
        if self.jacobi:
            self.gets(0)
        self.record()
        for k in range(s.n_steps):
            t = (s.start_ns + k * s.step_ns) / 1e9
            for fmu in fmus[:3]:
                fmu.do_step(t, s.step_ns / 1e9)
            if k % EVERY == 0:
                self.observer.do_step(t, EVERY * s.step_ns / 1e9)
            if self.jacobi:
                self.gets(k + 1)
                self.sets(k + 1)
            else:
                self.ordered(k + 1)
            self.record()
        for fmu in fmus:
            fmu.free()
        return {key: np.array(v) for key, v in self.rows.items()}


def _by_hand(fmi: int, coupling: str = "ordered") -> dict[str, np.ndarray]:
    return HandLoop(fmi, coupling).run()


def _column(rows: Rows, info_columns: dict, key: str) -> np.ndarray:
    inst, name = key.split(".", 1)
    return rows.all[:, dict(info_columns[inst])[name]]


@pytest.mark.parametrize("fmi", [2, 3])
def test_t1_observer_at_10_ms_equals_a_hand_written_loop(fmi):
    s = t1()
    for inst in s.instances.values():
        inst.fmi_version = fmi
    rows = Rows()
    result = run(s, [rows])
    assert result.completed, result.message
    expected = _by_hand(fmi)
    for key, values in expected.items():
        got = _column(rows, rows.columns, key)
        assert got.shape == values.shape
        assert got.tobytes() == values.tobytes(), key
    assert rows.info.metadata["observer.step_size"] == "0.01" and "plant.step_size" not in rows.info.metadata
    # the observer's outputs hold between its points, and the plant's do not
    xhat = _column(rows, rows.columns, "observer.x2_hat")
    assert (xhat[1:EVERY] == xhat[0]).all() and xhat[EVERY] != xhat[EVERY - 1]
    x1 = _column(rows, rows.columns, "plant.x1")
    assert len(set(x1[:EVERY].tolist())) > 2


def test_a_slower_observer_differs_from_the_1_ms_one():
    """Negative control: the 10 ms observer is not the 1 ms one (the step reaches the FMU)."""
    slow, fast = Rows(), Rows()
    run(t1(), [slow])
    run(t1(observer_step=None), [fast])
    a, b = (_column(r, r.columns, "observer.x2_hat") for r in (slow, fast))
    assert a[0] == b[0] and not np.array_equal(a, b)


@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_kernel_and_python_loop_give_the_same_bits(caplog, coupling):
    s = t1(coupling=coupling)
    out = both(s, caplog)
    assert out["kernel"][2] == "kernel"
    assert_same(out)


def test_jacobi_equals_a_hand_written_loop():
    s = t1(coupling="jacobi")
    rows = Rows()
    assert run(s, [rows]).completed
    for key, values in _by_hand(2, "jacobi").items():
        assert _column(rows, rows.columns, key).tobytes() == values.tobytes(), key


def test_a_run_resumed_between_the_observers_points_is_the_same(tmp_path):
    """A twin advanced to 1.005 s (inside the observer's step from 1.0 s) and saved; the run
    continued from that state to 2 s, and a fork continued in process: the uninterrupted run's
    rows from 1.005 s, bit for bit."""
    whole = Rows()
    assert run(t1(), [whole]).completed
    state = tmp_path / "t1.state"
    with fork.start(t1()) as twin:
        twin.advance_to(1.005)
        twin.save_state(state)
        branch = Rows()
        twin.fork(1)[0].run(observers=[branch])
    resumed = Rows()
    assert run(t1(), [resumed], from_state=state).completed
    at = int(np.searchsorted(whole.t_ns, 1_005_000_000))
    for rows in (resumed, branch):
        assert rows.t_ns.tobytes() == whole.t_ns[at:].tobytes()
        assert rows.all.tobytes() == whole.all[at:].tobytes()


@pytest.mark.parametrize(
    ("step", "stop", "says"),
    [
        (0.0015, 2.0, "instances.observer.step: 0.0015 s is not a whole multiple of the step (0.001 s)"),
        (0.03, 2.0, "stop_time: the run of 2.0 s is not a whole number of 0.03 s steps (instances.observer.step)"),
        (-0.01, 2.0, "instances.observer.step: expected a positive step, got -0.01"),
    ],
)
def test_bad_steps_are_refused_in_one_line(tmp_path, step, stop, says):
    text = (SCENARIO_DIR / "t1-sine-ii.toml").read_text().replace("stop_time = 40.0", f"stop_time = {stop}")
    text = text.replace('model = "IIObserverPendulum"', f'model = "IIObserverPendulum"\nstep = {step}')
    path = tmp_path / "t1.toml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        sc.load(path)
    assert str(err.value) == f"{path}: {says}"


def test_a_table_has_no_step_of_its_own():
    with pytest.raises(UserError, match=r"instances\.u: unknown key 'step'|step"):
        sc.from_dict({"instances": {"u": {"table": "u.csv", "step": 0.01}}})


@pytest.mark.parametrize(
    "how",
    [{"process": "isolated"}, {"implementation": "python"}],
    ids=["isolated", "python-implementation"],
)
def test_the_observer_at_10_ms_runs_the_same_in_a_child_process_and_as_python(how):
    """The isolated FMU (its own process) and the observer's Python implementation (its model's
    other product, bit-identical to the FMU) give the in-process FMU's bits at 10 ms."""
    plain, other = Rows(), Rows()
    assert run(t1(), [plain]).completed
    s = t1()
    for key, value in how.items():
        setattr(s.instances["observer"], key, value)
    assert run(s, [other]).completed
    assert other.all.tobytes() == plain.all.tobytes()
