"""The Model Exchange interface of the continuous FMUs: fmpy integrates them with its CVODE,
our master with its ME slave, against Radau references written independently here and in
benchmarks/references.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from scipy.integrate import solve_ivp

from benchmarks import references as ref
from components import all_components
from orchestrator import read_log, run_scenario
from orchestrator.paths import SCENARIO_DIR
from tests.support.harness import fmu_file

H = 1e-3
#: (states, event indicators) of every FMU with Model Exchange; the others are Co-Simulation only
ME = {
    "Pendulum": (["x1", "x2"], ["indicator_u_upper", "indicator_u_lower"]),
    "HydroMechanical": (["x1", "x2", "x3"], []),
    "StribeckPendulum": (["x1", "x2"], ["indicator_u_upper", "indicator_u_lower"]),
    "IIObserverPendulum": (["x2I", "theta1I", "theta2I"], []),
    "IIObserverHydro": (["x2I", "x3_hat", "theta1I", "theta2I"], []),
}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", list(all_components()))
def test_continuous_models_have_model_exchange(name, fmi):
    md = read_model_description(fmu_file(name, fmi))
    if name not in ME:
        assert md.modelExchange is None and md.coSimulation is not None
        return
    states, indicators = ME[name]
    assert md.coSimulation is not None and md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier
    assert [d.variable.derivative.name for d in md.derivatives] == states
    if fmi == 2:
        assert md.numberOfEventIndicators == len(indicators)
    else:
        assert [e.variable.name for e in md.eventIndicators] == indicators


def held(u: list[float], T: float) -> np.ndarray:
    """An fmpy input table that holds u[k] over [kH, (k+1)H): a repeated time is a jump."""
    rows = [(0.0, u[0])]
    for k in range(1, len(u)):
        if u[k] != u[k - 1]:
            rows += [(k * H, u[k - 1]), (k * H, u[k])]
    rows.append((T, u[-1]))
    return np.array(rows, dtype=[("time", float), ("u", float)])


def me_run(name: str, fmi: int, u: list[float], T: float, outputs: list[str], **params) -> np.ndarray:
    """fmpy's Model Exchange simulation (CVODE, rtol 1e-10) sampled at every kH, k = 0..N."""
    result = simulate_fmu(
        str(fmu_file(name, fmi)),
        fmi_type="ModelExchange",
        stop_time=T,
        output_interval=H,
        input=held(u, T),
        relative_tolerance=1e-10,
        start_values=params,
        output=outputs,
    )
    k = np.round(result["time"] / H).astype(int)[::-1]
    _, last = np.unique(k, return_index=True)  # at a jump: the value after the event
    last = len(k) - 1 - last
    assert np.array_equal(np.round(result["time"][last] / H), np.arange(len(u) + 1))
    return np.column_stack([result[o][last] for o in outputs])


def worst_of_range(x: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.max(np.abs(x - reference), axis=0) / np.ptp(reference, axis=0)))


def t1_square(T: float) -> list[float]:
    return [14.0 * np.sign(math.sin(math.pi / 3 * k * H)) for k in range(int(round(T / H)))]


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_me_pendulum_t1_square_matches_radau(fmi):
    u = t1_square(6.5)  # two switches and the stick phases after them
    x = me_run("Pendulum", fmi, u, 6.5, ["x1", "x2"], vartheta=500.0)
    assert worst_of_range(x, ref.pendulum_zoh(u, H, 500.0)) < 1e-7


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_me_saturation_uses_its_event_indicators(fmi):
    """tau_max = 10 clips the T1 square wave: the reference integrates the clipped input."""
    u = t1_square(7.0)
    x = me_run("Pendulum", fmi, u, 7.0, ["x1", "x2", "u_applied", "indicator_u_upper"], vartheta=500.0, tau_max=10.0)
    clipped = [max(-10.0, min(10.0, v)) for v in u]
    assert worst_of_range(x[:, :2], ref.pendulum_zoh(clipped, H, 500.0)) < 1e-7
    assert np.array_equal(x[:-1, 2], clipped)
    assert np.allclose(x[:-1, 3], 10.0 - np.array(u), rtol=0, atol=1e-12)  # fmpy interpolates the input
    assert np.max(np.abs(clipped)) == 10.0


def _radau_zoh(rhs, u: list[float], x0: list[float]) -> np.ndarray:
    """Any plant under a held input, Radau at rtol 1e-12 piece by piece."""
    out, x = [np.array(x0)], np.array(x0, dtype=float)
    for k, uk in enumerate(u):
        sol = solve_ivp(lambda t, s, uk=uk: rhs(s, uk), (k * H, (k + 1) * H), x, method="Radau", rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def hydro_rhs(s, u):
    x1, x2, x3 = s
    return [x2, -0.01 * x2 - 0.01 * math.tanh(100.0 * x2) + x3, -x2 - x3 + u]


def stribeck_rhs(s, u):
    x1, x2 = s
    friction = 5.317 * x2 + (11.6403 + (15.1324 - 11.6403) * math.exp(-((x2 / 0.05) ** 2))) * math.tanh(330.0 * x2)
    return [x2, (u * (1 + 0.02 * math.sin(40.0 * x1)) - friction - ref.MLG * math.sin(x1)) / ref.J]


SINE = [25.0 * math.sin(5.0 * k * H) for k in range(40_000)]
HYDRO = [15.0 * math.sin(200.0 * k * H) for k in range(2000)]
#: every plant on its test's input at full length: T1 sine (40 s, vartheta 50) and square (45 s,
#: vartheta 500), the hydro input 15 sin 200t (2 s), the rig on the square wave (20 s)
PLANTS = {
    "Pendulum sine": ("Pendulum", SINE, ["x1", "x2"], dict(vartheta=50.0), lambda: ref.pendulum_zoh(SINE, H, 50.0)),
    "Pendulum square": (
        "Pendulum",
        t1_square(45.0),
        ["x1", "x2"],
        dict(vartheta=500.0),
        lambda: ref.pendulum_zoh(t1_square(45.0), H, 500.0),
    ),
    "HydroMechanical": (
        "HydroMechanical",
        HYDRO,
        ["x1", "x2", "x3"],
        {},
        lambda: _radau_zoh(hydro_rhs, HYDRO, [0.0] * 3),
    ),
    "StribeckPendulum": (
        "StribeckPendulum",
        t1_square(20.0),
        ["x1", "x2"],
        {},
        lambda: _radau_zoh(stribeck_rhs, t1_square(20.0), [0.0] * 2),
    ),
}
_REFERENCES: dict[str, np.ndarray] = {}


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("case", list(PLANTS))
def test_fmpy_me_plants_on_t1_inputs_match_radau(case, fmi):
    model, u, outputs, params, reference = PLANTS[case]
    if case not in _REFERENCES:
        _REFERENCES[case] = reference()
    error = worst_of_range(me_run(model, fmi, u, len(u) * H, outputs, **params), _REFERENCES[case])
    assert error < 1e-7, f"{case}: {error:.2e} of range"


def me_scenario(tmp_path, name: str, instances: list[str]):
    """A shipped scenario with these instances run through the master's Model Exchange slave."""
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    for inst in instances:
        text = text.replace(f"[instances.{inst}]\n", f'[instances.{inst}]\ninterface = "model-exchange"\n')
    path = tmp_path / f"{name}-me.toml"
    path.write_text(text)
    return path


def test_master_runs_the_pendulum_through_its_model_exchange_slave(tmp_path):
    log = tmp_path / "me.mcap"
    assert run_scenario(me_scenario(tmp_path, "t1-square-ii", ["plant"]), log, stop_time=6.5).completed
    lg = read_log(log)
    assert (lg.run["plant.interface"], lg.run["plant.tolerance"]) == ("model-exchange", "1e-10")
    u = lg.topic("source")["u"]
    x = np.column_stack([lg.topic("plant")["x1"], lg.topic("plant")["x2"]])
    assert worst_of_range(x, ref.pendulum_zoh(list(u[:-1]), H, 500.0)) < 1e-7


@pytest.mark.slow
def test_master_runs_the_ii_observer_through_its_model_exchange_slave(tmp_path):
    """The ME observer sees y held between samples (the master's ME inputs are piecewise
    constant): it converges to Table 1, with the larger error of a held y (docs/model-notes.md)."""
    log = tmp_path / "me.mcap"
    assert run_scenario(me_scenario(tmp_path, "t1-sine-ii", ["observer"]), log, stop_time=40.0).completed
    lg = read_log(log)
    observer, plant = lg.topic("observer"), lg.topic("plant")
    assert observer["theta1_hat"][-1] == pytest.approx(ref.THETA1, rel=0.05)
    assert observer["theta2_hat"][-1] == pytest.approx(ref.THETA2, rel=0.01)
    window = plant.t >= 10.0
    assert math.sqrt(np.mean((observer["x2_hat"] - plant["x2"])[window] ** 2)) < 5e-3
