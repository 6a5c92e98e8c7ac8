"""Model Exchange FMUs in systems run by the master (issue 9): Reference FMUs with
``interface = "model-exchange"`` beside co-simulation FMUs (ordered and Jacobi), typed and
discrete inputs, termination, StateSpace against the exact zero-order-hold solution, and step
events and termination from ``completedIntegratorStep`` on a tiny model behind ``MeCalls``.
The helpers and the Reference FMUs' location are those of ``tests/cosim/test_model_exchange.py``.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.cosim.status import FmiStatus, RunStatus
from orchestrator.cosim.timebase import NS
from tests.cosim.test_model_exchange import (
    BOUND,
    REF,
    STEP_NS,
    STOP,
    TOL,
    Driven,
    H,
    ours,
    ref,
    relative_errors,
    report,
    truth,
)

pytestmark = pytest.mark.skipif(
    not REF.is_dir(),
    reason=f"the FMI Reference FMUs are not at {REF} (../shared/reference-fmus relative to the repository)",
)

# -- through the master ---------------------------------------------------------------------


class Capture(Observer):
    def begin(self, info):
        self.columns = {inst: dict(cols) for inst, cols in info.columns.items()}
        self.rows = []

    def samples(self, times_ns, values):
        self.rows.append(values.copy())

    def end(self, result):
        self.all = np.concatenate(self.rows)

    def __getitem__(self, spec: str) -> np.ndarray:
        inst, var = spec.split(".")
        return self.all[:, self.columns[inst][var]]


def me(model: str, fmi: int, **extra) -> dict:
    """A scenario instance of a Reference FMU through its Model Exchange interface."""
    return {"fmu": str(ref(model, fmi)), "interface": "model-exchange", "tolerance": TOL, **extra}


@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_model_exchange_instances_in_a_system_with_co_simulation_fmus(coupling):
    """SignalSource (CS, FMI 2.0) -> Feedthrough (ME, FMI 3.0); VanDerPol (ME, FMI 2.0) -> Sensor
    (CS, FMI 3.0): the same sample under ordered coupling, one step later under Jacobi."""
    scenario = sc.from_dict(
        {
            "name": "me",
            "stop_time": STOP,
            "step": H,
            "coupling": coupling,
            "connections": ["src.u -> ft.Float64_continuous_input", "vdp.x0 -> sensor.x"],
            "instances": {
                "src": {"model": "SignalSource", "fmi_version": 2, "parameters": {"kind": 0, "A": 1.0, "omega": 3.0}},
                "ft": me("Feedthrough", 3),
                "vdp": me("VanDerPol", 2),
                "sensor": {"model": "Sensor", "fmi_version": 3, "parameters": {"noise_variance": 0.0, "quantum": 0.0}},
            },
            "record": {"src": ["u"], "ft": ["Float64_continuous_output"], "vdp": ["x0", "x1"], "sensor": ["y"]},
        }
    )
    cap = Capture()
    result = run(scenario, [cap])
    assert result.completed, result.message
    u, ft = cap["src.u"], cap["ft.Float64_continuous_output"]
    x = np.stack([cap["vdp.x0"], cap["vdp.x1"]], axis=1)
    t = np.arange(len(u)) * STEP_NS / NS
    assert len(u) == 10_001
    np.testing.assert_array_equal(x, ours("VanDerPol", 2)[1])  # the master drives it as the test does
    assert max(relative_errors(x, truth("VanDerPol", tuple(t))[0], t, np.array([]))) < BOUND
    if coupling == "ordered":
        np.testing.assert_array_equal(ft, u)
        np.testing.assert_array_equal(cap["sensor.y"], x[:, 0])
    else:
        np.testing.assert_array_equal(ft[1:], u[:-1])
        np.testing.assert_array_equal(cap["sensor.y"][1:], x[:-1, 0])


@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_typed_and_discrete_inputs_of_a_model_exchange_fmu_through_the_master(coupling):
    """Stair's Int32 counter (CS) and a sine sampled every step drive Feedthrough's Int32,
    discrete Float64 and Boolean inputs (ME, both versions): discrete inputs go through event
    mode at every change, and every output follows its input as under co-simulation."""
    for fmi in (2, 3):
        scenario = sc.from_dict(
            {
                "name": "typed",
                "stop_time": 3.0,
                "step": H,
                "coupling": coupling,
                "connections": [
                    "stair.counter -> ft.Int32_input",
                    "src.u -> ft.Float64_discrete_input",
                    "src.u -> ft.Float64_continuous_input",
                ],
                "instances": {
                    "stair": {"fmu": str(ref("Stair", 3))},
                    "src": {"model": "SignalSource", "parameters": {"kind": 0, "A": 1.0, "omega": 3.0}},
                    "ft": me("Feedthrough", fmi, parameters={"Boolean_input": True}),
                },
                "record": {
                    "stair": ["counter"],
                    "src": ["u"],
                    "ft": ["Int32_output", "Float64_discrete_output", "Float64_continuous_output", "Boolean_output"],
                },
            }
        )
        cap = Capture()
        result = run(scenario, [cap])
        assert result.completed, result.message
        counter, u = cap["stair.counter"], cap["src.u"]
        assert counter[0] == 1 and counter[-1] == 4 and np.all(cap["ft.Boolean_output"] == 1.0)
        lag = 0 if coupling == "ordered" else 1
        for out, source in (
            ("Int32_output", counter),
            ("Float64_discrete_output", u),
            ("Float64_continuous_output", u),
        ):
            np.testing.assert_array_equal(cap[f"ft.{out}"][lag:], source[: len(source) - lag], err_msg=out)


@pytest.mark.parametrize("fmi", [2, 3])
def test_stair_through_the_master_ends_terminated_where_it_asks(fmi):
    """status terminated at t = 9 s, every sample kept, the counter as in Stair_out.csv."""
    scenario = sc.from_dict({"name": "stair", "stop_time": 12.0, "step": H, "instances": {"stair": me("Stair", fmi)}})
    cap = Capture()
    result = run(scenario, [cap])
    assert result.status == RunStatus.TERMINATED and result.ended_well
    assert "stair" in result.message and "t=9 s" in result.message
    assert result.end_ns == 9 * NS and len(cap.all) == 9001
    counter = cap["stair.counter"]
    expected = np.genfromtxt(REF / "Stair_out.csv", delimiter=",", names=True)
    k = np.round(expected["time"] * NS / STEP_NS).astype(int)
    np.testing.assert_array_equal(counter[k], expected["counter"])


def test_state_space_arrays_with_inputs_changing_every_step_against_the_exact_hold_solution():
    """StateSpace (FMI 3.0, ME): x' = A x + B u, y = C x + D u with 3-element arrays, A set from
    the scenario (diag(-1, -2, -5)), B = C = D = I, x(0) = 0, u held over each step (a sine):
    x_{k+1} = e^{a h} x_k + (e^{a h} - 1) / a u_k exactly. The input changes at every point, so
    CVODE restarts at every one."""
    a = np.array([-1.0, -2.0, -5.0])
    d = Driven("StateSpace", 3, parameters={"A": np.diag(a).ravel().tolist()}, outputs=[], configure=True)
    s = d.slave
    u, y = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
    (set_u, set_args), (get_y, get_args) = s.setter(["u"], u), s.getter(["y"], y)
    amplitude = np.array([1.0, 2.0, 3.0])
    x, sim, exact = np.zeros(3), [], []
    try:
        for k in range(10_001):
            uk = amplitude * np.sin(3.0 * k * H)
            u[:] = uk.tolist()
            assert set_u(*set_args) == FmiStatus.OK and get_y(*get_args) == FmiStatus.OK, s.messages
            sim.append(list(y))
            exact.append(x + uk)
            if k < 10_000:
                assert d.advance(k) == FmiStatus.OK, s.messages
                x = np.exp(a * H) * x + (np.exp(a * H) - 1) / a * uk
    finally:
        s.close()
    sim, exact = np.array(sim), np.array(exact)
    errors = [float(e) for e in np.abs(sim - exact).max(axis=0) / np.ptp(exact, axis=0)]
    report("StateSpace FMI 3 (inputs changing every step) vs exact hold", errors)
    assert max(errors) < BOUND


# -- step events: no Reference FMU uses completedIntegratorStep's flags -----------------------


class StepEventModel:
    """A tiny ME model behind the ``MeCalls`` interface: x' = 1 from x = 0; completedIntegratorStep
    asks for an event once x >= 0.4995 (the event resets x to 0), to terminate from t >= 0.7995."""

    version = 3

    def __init__(self) -> None:
        self.t, self.x, self.mode, self.resets = 0.0, 0.0, "init", []

    @staticmethod
    def _array(address: int, n: int):
        return (ctypes.c_double * n).from_address(address)

    def set_time(self, t: float) -> int:
        self.t = t
        return 0

    def set_states(self, x: int, n: int) -> int:
        self.x = self._array(x, n)[0]
        return 0

    def get_states(self, x: int, n: int) -> int:
        self._array(x, n)[0] = self.x
        return 0

    def derivatives(self, dx: int, n: int) -> int:
        self._array(dx, n)[0] = 1.0
        return 0

    def nominals(self, x: int, n: int) -> int:
        self._array(x, n)[0] = 1.0
        return 0

    def indicators(self, z: int, n: int) -> int:
        return 0

    def completed_step(self) -> tuple[int, bool, bool]:
        assert self.mode == "continuous"
        return 0, self.x >= 0.4995, self.t >= 0.7995  # midway: no rounding edge at a point

    def enter_event_mode(self) -> int:
        self.mode = "event"
        return 0

    def enter_continuous_time_mode(self) -> int:
        self.mode = "continuous"
        return 0

    def update_discrete_states(self):
        from orchestrator.cosim.slaves.model_exchange.calls import DiscreteUpdate

        assert self.mode == "event"
        changed = self.x >= 0.4995
        if changed:
            self.resets.append((self.t, self.x))
            self.x = 0.0
        return DiscreteUpdate(0, False, False, False, changed, None)


def test_step_events_and_termination_from_completed_integrator_step():
    from orchestrator.cosim.slaves.model_exchange.events import Integration

    model, log = StepEventModel(), []
    run_ = Integration(model, True, "instance 'fake'", log.append)
    model.mode = "event"  # as exitInitializationMode leaves it
    run_.initial_event(1, 0, TOL)
    try:
        k = 0
        while run_.advance((k + 1) * STEP_NS / NS, 1e-12) == FmiStatus.OK:
            k += 1
        assert [(round(t, 12), round(x, 9)) for t, x in model.resets] == [(0.5, 0.5)]  # x = t, at t = 0.5
        assert run_.events["step"] == 1 and run_.terminated and run_.terminated_at == 0.8 and k + 1 == 800
        assert abs(model.x - 0.3) < 1e-9  # restarted from 0 at t = 0.5: x = t - 0.5
        assert log == ["instance 'fake' asked to terminate the simulation at t=0.8 s"]
    finally:
        run_.free()
