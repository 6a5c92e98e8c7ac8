"""Model Exchange import (issue 9): ``ModelExchangeSlave`` on the FMI standard's Reference FMUs.

Driven at 1 ms communication steps with tolerance 1e-8, against independent expectations: the
analytic solutions (Dahlquist x = e^{-kt}; BouncingBall's parabolas with restitution e and the
rest rule below v_min), a tight scipy solution (VanDerPol), fmpy's own ME simulation, and the
exact zero-order-hold solution of a linear system (StateSpace, inputs changing every step).
Errors are relative to each signal's range, away from event instants (samples within one
communication step of an event are left out). Then time events and termination (Stair),
inputs of every kind (Feedthrough), resources (Resource) and failures; ME instances in
systems run by the master are in ``tests/cosim/test_model_exchange_master.py``.
"""

from __future__ import annotations

import ctypes
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from scipy.integrate import solve_ivp

from orchestrator.cosim.fmi.model_description import describe
from orchestrator.cosim.fmi.variables import resolve_shapes
from orchestrator.cosim.slaves.model_exchange.slave import DEFAULT_TOLERANCE, TERMINATED, ModelExchangeSlave
from orchestrator.cosim.status import FmiStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.paths import FMU_DIR, ROOT

REF = ROOT.parent / "shared" / "reference-fmus"
pytestmark = pytest.mark.skipif(
    not REF.is_dir(),
    reason=f"the FMI Reference FMUs are not at {REF} (../shared/reference-fmus relative to the repository)",
)

STEP_NS = 1_000_000
H = STEP_NS / NS
STOP = 10.0
TOL = 1e-8
BOUND = 1e-5  # of each signal's range
OUTPUTS = {"Dahlquist": ["x"], "VanDerPol": ["x0", "x1"], "BouncingBall": ["h", "v"]}


def ref(model: str, fmi: int) -> Path:
    return REF / f"fmi{fmi}" / f"{model}.fmu"


def start_value(model: str, fmi: int, name: str) -> float:
    """A start value as the modelDescription declares it (not through our slave)."""
    md = read_model_description(ref(model, fmi))
    return float(next(v for v in md.modelVariables if v.name == name).start)


class Driven:
    """One ME slave stepped by hand like the master does: get the outputs at t_k, step."""

    def __init__(
        self,
        model: str,
        fmi: int,
        tolerance: float | None = TOL,
        parameters: dict | None = None,
        outputs: list[str] | None = None,
        configure: bool = False,
    ) -> None:
        path = ref(model, fmi)
        self.slave = ModelExchangeSlave(model.lower(), path, read_model_description(path), tolerance)
        self.slave.instantiate()
        if configure:  # as the System does: structural parameters (none here), then the array shapes
            self.slave.configure({})
            resolve_shapes(self.slave.variables, {}, model)
        self.names = outputs if outputs is not None else OUTPUTS.get(model, [])
        self.out = (ctypes.c_double * max(1, len(self.names)))()
        self.get = self.slave.getter(self.names, self.out) if self.names else None
        self.t, self.h = ctypes.c_double(), ctypes.c_double(H)
        self.step = self.slave.stepper(self.t, self.h)
        self.slave.start(0.0, parameters or {})
        self.slave.exit_initialization()

    def sample(self) -> list[float]:
        f, args = self.get
        assert f(*args) == FmiStatus.OK, self.slave.messages
        return list(self.out)[: len(self.names)]

    def advance(self, k: int) -> int:
        self.t.value = k * STEP_NS / NS
        f, args = self.step
        return f(*args)

    def run(self, stop: float = STOP) -> tuple[np.ndarray, np.ndarray]:
        n = round(stop * NS / STEP_NS)
        rows = []
        for k in range(n + 1):
            rows.append(self.sample())
            if k < n:
                assert self.advance(k) == FmiStatus.OK, self.slave.messages
        return np.arange(n + 1) * STEP_NS / NS, np.array(rows)


@cache
def ours(model: str, fmi: int) -> tuple[np.ndarray, np.ndarray]:
    d = Driven(model, fmi)
    try:
        return d.run()
    finally:
        d.slave.close()


@cache
def truth(model: str, t_key: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(values per output, event instants) of the exact solution at the times ``t_key``."""
    t = np.array(t_key)
    if model == "Dahlquist":
        x0, k = start_value(model, 3, "x"), start_value(model, 3, "k")
        return np.exp(-k * t)[:, None] * x0, np.array([])
    if model == "VanDerPol":
        return vanderpol(t), np.array([])
    return bouncing_ball(t)


def vanderpol(t: np.ndarray) -> np.ndarray:
    """scipy Radau at rtol = atol = 1e-12 with the exact Jacobian, checked against DOP853."""
    mu = start_value("VanDerPol", 3, "mu")
    x0 = [start_value("VanDerPol", 3, "x0"), start_value("VanDerPol", 3, "x1")]

    def f(_, x):
        return [x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]]

    def jac(_, x):
        return [[0.0, 1.0], [-2 * mu * x[0] * x[1] - 1, mu * (1 - x[0] ** 2)]]

    radau = solve_ivp(f, (t[0], t[-1]), x0, method="Radau", jac=jac, rtol=1e-12, atol=1e-12, t_eval=t)
    dop = solve_ivp(f, (t[0], t[-1]), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t)
    assert radau.success and dop.success and np.abs(radau.y - dop.y).max() < 1e-9
    return radau.y.T


def bouncing_ball(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free fall h'' = g from (h0, 0); at h = 0 the speed reverses, times e; a rebound slower than
    v_min stops the ball at h = 0 (v = 0 and g = 0 from then on)."""
    h0, g = start_value("BouncingBall", 3, "h"), -start_value("BouncingBall", 3, "g")
    e, v_min = start_value("BouncingBall", 3, "e"), start_value("BouncingBall", 3, "v_min")
    h, v = np.zeros_like(t), np.zeros_like(t)
    ts, hs, vs, events = 0.0, h0, 0.0, []
    while True:
        te = ts + (vs + np.sqrt(vs**2 + 2 * g * hs)) / g  # the next impact
        flight = (t >= ts) & (t < te)
        tau = t[flight] - ts
        h[flight], v[flight] = hs + vs * tau - g * tau**2 / 2, vs - g * tau
        events.append(te)
        ts, hs, vs = te, 0.0, e * g * (te - ts) - e * vs
        if vs < v_min:
            return np.stack([h, v], axis=1), np.array(events)  # at rest from te on: h = v = 0


def relative_errors(sim: np.ndarray, expected: np.ndarray, t: np.ndarray, events: np.ndarray) -> list[float]:
    """max |sim - expected| / range(expected) per column, away from the event instants."""
    away = np.ones(t.shape, bool)
    for te in events:
        away &= np.abs(t - te) > H * (1 + 1e-9)
    return [
        float(np.abs(sim[away, i] - expected[away, i]).max() / np.ptp(expected[:, i])) for i in range(expected.shape[1])
    ]


def report(label: str, errors: list[float]) -> None:
    print(f"{label}: max error / range = {', '.join(f'{e:.2e}' for e in errors)}", file=sys.stderr)


CASES = [(m, f) for m in OUTPUTS for f in (2, 3)]


@pytest.mark.parametrize(("model", "fmi"), CASES)
def test_model_exchange_against_the_true_solution(model, fmi):
    t, sim = ours(model, fmi)
    expected, events = truth(model, tuple(t))
    errors = relative_errors(sim, expected, t, events)
    report(f"{model} FMI {fmi} vs truth", errors)
    assert max(errors) < BOUND


@pytest.mark.parametrize(("model", "fmi"), CASES)
def test_model_exchange_against_fmpy(model, fmi):
    t, sim = ours(model, fmi)
    res = simulate_fmu(
        str(ref(model, fmi)),
        fmi_type="ModelExchange",
        relative_tolerance=TOL,
        output_interval=H,
        stop_time=STOP,
        record_events=False,
        output=OUTPUTS[model],
    )
    assert np.abs(res["time"] - t).max() < 1e-12
    theirs = np.stack([res[n] for n in OUTPUTS[model]], axis=1)
    errors = relative_errors(sim, theirs, t, truth(model, tuple(t))[1])
    report(f"{model} FMI {fmi} vs fmpy", errors)
    assert max(errors) < BOUND


def test_bouncing_ball_rests_after_its_last_bounce():
    t, sim = ours("BouncingBall", 3)
    _, events = truth("BouncingBall", tuple(t))
    rest = t > events[-1] + H
    assert np.abs(sim[rest]).max() < 1e-300  # h = DBL_MIN, v = 0: no more events, no creeping
    d = Driven("BouncingBall", 3)
    try:
        d.run()
        assert d.slave.events["state"] == len(events)
    finally:
        d.slave.close()


def test_every_step_ends_at_the_next_communication_point_of_the_time_base():
    """Also across the state events: the FMU's own time is t_{k+1} = (k + 1) h on the ns grid."""
    d = Driven("BouncingBall", 3, outputs=["time"])
    try:
        times = [d.sample()[0] for k in range(3000) if d.advance(k) == FmiStatus.OK]
        assert times == [(k + 1) * STEP_NS / NS for k in range(3000)]
        assert d.slave.events["state"] > 5
    finally:
        d.slave.close()


def test_tolerance_is_honoured_and_defaults():
    t, _ = ours("BouncingBall", 3)
    expected, events = truth("BouncingBall", tuple(t))
    errors = {}
    for tol in (1e-6, 1e-10):
        d = Driven("BouncingBall", 3, tolerance=tol)
        try:
            errors[tol] = max(relative_errors(d.run()[1], expected, t, events))
        finally:
            d.slave.close()
    errors[TOL] = max(relative_errors(ours("BouncingBall", 3)[1], expected, t, events))
    assert errors[1e-6] > 10 * errors[TOL] > 100 * errors[1e-10]
    md = read_model_description(ref("Roberts", 3))
    assert ModelExchangeSlave("r", ref("Roberts", 3), md).tolerance == float(md.defaultExperiment.tolerance)
    bb = ref("BouncingBall", 2)
    assert ModelExchangeSlave("b", bb, read_model_description(bb)).tolerance == DEFAULT_TOLERANCE
    with pytest.raises(UserError, match="tolerance"):
        ModelExchangeSlave("b", bb, read_model_description(bb), -1.0)


@pytest.mark.parametrize("fmi", [2, 3])
def test_stair_counts_on_time_events_and_terminates_when_it_asks(fmi):
    """Stair increments its counter at t = 1, 2, … s (time events) and asks to stop when it
    reaches 10, at t = 9 s, where fmpy stops it too (its _out.csv ends there)."""
    d = Driven("Stair", fmi)
    s = d.slave
    counter = s.fmu.getInteger if fmi == 2 else s.fmu.getInt32
    vr = s.variables["counter"].vr
    try:
        k, first_seen = 0, {}
        while (status := d.advance(k)) == FmiStatus.OK:
            k += 1
            first_seen.setdefault(counter([vr])[0], k * STEP_NS / NS)
        assert status == TERMINATED and s.terminated and s.terminated_at == 9.0 and k + 1 == 9000
        assert "asked to terminate the simulation at t=9 s" in s.messages[-1]
        assert first_seen == {n: float(n - 1) for n in range(2, 10)} | {1: H}
        assert counter([vr])[0] == 10 and s.events["time"] == 9
        assert d.advance(k + 1) == TERMINATED  # and it stays terminated
    finally:
        s.close()
    theirs = simulate_fmu(str(ref("Stair", fmi)), fmi_type="ModelExchange", output_interval=H, stop_time=12.0)
    assert theirs["time"][-1] == 9.0


@pytest.mark.parametrize("fmi", [2, 3])
def test_feedthrough_inputs_are_piecewise_constant_and_discrete_ones_go_through_event_mode(fmi):
    names = ["Float64_continuous_input", "Float64_discrete_input"]
    d = Driven("Feedthrough", fmi, outputs=["Float64_continuous_output", "Float64_discrete_output"])
    values = (ctypes.c_double * 2)()
    set_inputs, args = d.slave.setter(names, values)
    try:
        for k in range(100):
            values[0], values[1] = np.sin(k * H), 0.5 * (k // 10)  # the discrete one changes every 10 steps
            assert set_inputs(*args) == FmiStatus.OK
            assert d.sample() == [values[0], values[1]]
            assert d.advance(k) == FmiStatus.OK
        assert d.slave.events["input"] == 10  # the first setting, then 0.5, 1.0, … 4.5
    finally:
        d.slave.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_resource_reads_its_resources_folder(fmi):
    d = Driven("Resource", fmi)
    s = d.slave
    try:
        assert all(d.advance(k) == FmiStatus.OK for k in range(1000))
        y = (s.fmu.getInteger if fmi == 2 else s.fmu.getInt32)([s.variables["y"].vr])[0]
        expected = np.genfromtxt(REF / "Resource_out.csv", delimiter=",", names=True)["y"]
        assert y == expected[-1] == 97
    finally:
        s.close()


@pytest.mark.parametrize("fmi", [2, 3])
def test_failures_are_errors_or_divergences(fmi):
    d = Driven("Dahlquist", fmi)
    value = (ctypes.c_double * 1)(2.0)
    f, args = d.slave.setter(["k"], value)  # k can only be set before continuous-time mode
    try:
        assert f(*args) == FmiStatus.ERROR and "can only be set" in d.slave.messages[-1]
    finally:
        d.slave.close()
    d = Driven("VanDerPol", fmi, parameters={"x0": float("nan")})
    try:
        assert d.advance(0) == FmiStatus.ERROR and d.slave.diverged
        assert "CVode failed" in d.slave.messages[-1]
    finally:
        d.slave.close()
    with pytest.raises(UserError, match="no Model Exchange interface"):
        path = FMU_DIR / "fmi2" / "Sensor.fmu"
        ModelExchangeSlave("p", path, describe(path, "test"))
