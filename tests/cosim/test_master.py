"""The master algorithm against hand-computed tiny systems, and the closed loop T2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from components.core.declare import Component
from components.core.fmu_build import build_all, fmu_path
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import Observer, run
from orchestrator.paths import SCENARIO_DIR

H = 1e-3


class Capture(Observer):
    """Keeps every sample in memory."""

    def begin(self, info):
        self.columns = {inst: dict(cols) for inst, cols in info.columns.items()}
        self.times, self.values = [], []

    def samples(self, times_ns, values):
        self.times.append(times_ns.copy())
        self.values.append(values.copy())

    def end(self, result):
        self.t_ns = np.concatenate(self.times)
        self.all = np.concatenate(self.values)

    def __getitem__(self, spec: str) -> np.ndarray:
        inst, var = spec.split(".")
        return self.all[:, self.columns[inst][var]]


def simulate(s: sc.Scenario) -> tuple:
    cap = Capture()
    return run(s, [cap]), cap


@pytest.fixture(scope="session")
def tiny_fmus(tmp_path_factory) -> Path:
    """y = k u (direct feedthrough) and x' = u (one Euler step per communication step)."""
    gain = Component("Gain", "y = k u")
    u = gain.input("u", "", "Input")
    k = gain.parameter("k", 2.0, "", "Gain")
    gain.output("y", k * u, "", "Output")
    integ = Component("Integrator", "x' = u", integrator="euler")
    v = integ.input("u", "", "Input")
    x = integ.state("x", 0.0, "", "Integral of u", output=True)
    integ.der(x, v)
    out = tmp_path_factory.mktemp("tiny")
    build_all(out, components=[gain, integ])
    return out


def chain(tiny: Path, coupling: str) -> sc.Scenario:
    return sc.from_dict(
        {
            "name": "chain",
            "stop_time": 0.05,
            "coupling": coupling,
            "connections": ["source.u -> gain.u", "gain.y -> integ.u"],
            "instances": {
                "source": {"model": "SignalSource", "parameters": {"kind": 0, "A": 1.0, "omega": 40.0}},
                "gain": {"fmu": str(fmu_path(tiny, "Gain", 2)), "parameters": {"k": 3.0}},
                "integ": {"fmu": str(fmu_path(tiny, "Integrator", 3))},
            },
        }
    )


@pytest.mark.parametrize("coupling", ["ordered", "jacobi"])
def test_gain_and_integrator_against_hand_computation(tiny_fmus, coupling):
    """ordered: x_{k+1} = x_k + h 3 u(t_k); jacobi: the integrator sees the gain's output of the
    previous step, x_{k+1} = x_k + h 3 u(t_{k-1}) (u(t_{-1}) := u(t_0) from initialisation)."""
    result, cap = simulate(chain(tiny_fmus, coupling))
    assert result.completed and len(cap.t_ns) == 51
    u = cap["source.u"].tolist()
    assert np.allclose(u, np.sin(40.0 * cap.t_ns / 1e9), rtol=0, atol=1e-15)
    x = [0.0]
    for k in range(50):
        seen = u[k] if coupling == "ordered" else u[max(k - 1, 0)]
        x.append(x[-1] + H * (3.0 * seen))
    assert np.array_equal(cap["integ.x"], np.array(x))
    expected_gain = [3.0 * (u[k] if coupling == "ordered" else u[max(k - 1, 0)]) for k in range(51)]
    assert np.array_equal(cap["gain.y"], np.array(expected_gain))


def test_ordered_and_jacobi_differ_by_exactly_one_step(tiny_fmus):
    _, ordered = simulate(chain(tiny_fmus, "ordered"))
    _, jacobi = simulate(chain(tiny_fmus, "jacobi"))
    assert np.array_equal(jacobi["gain.y"][2:], ordered["gain.y"][1:-1])
    assert not np.array_equal(jacobi["integ.x"], ordered["integ.x"])


def test_time_base_is_integer_nanoseconds():
    s = sc.load(SCENARIO_DIR / "hydro-1-ii.toml")
    sc.apply_overrides(s, stop_time=60.0, step=1e-3)
    assert s.n_steps == 60_000
    s.stop_ns = 10**9 * 3  # keep the test short: 3 s, but from a 0.1 ms step
    s.step_ns = 100_000
    result, cap = simulate(s)
    assert result.completed and len(cap.t_ns) == 30_001
    assert np.array_equal(cap.t_ns, np.arange(30_001, dtype=np.int64) * 100_000)


def test_closed_loop_t2_with_ii_observer_tracks():
    result, cap = simulate(sc.load(SCENARIO_DIR / "t2-tracking-ii.toml"))
    assert result.completed
    t = cap.t_ns / 1e9
    e1 = cap["plant.x1"] - cap["reference.xd"]
    rms = float(np.sqrt(np.mean(e1[t > 5] ** 2)))
    assert rms < 0.012  # about 0.008 rad expected; the 0.3 rad reference is tracked within a few %
    assert rms < 0.05 * float(np.sqrt(np.mean(cap["reference.xd"][t > 5] ** 2)))
    speed_error = cap["observer.x2_hat"] - cap["plant.x2"]
    assert float(np.sqrt(np.mean(speed_error[t > 5] ** 2))) < 0.1


def test_fmi2_fmi3_and_python_implementations_mix_in_one_system():
    """The same T1 system with every instance on FMI 2, or mixed FMI 3 / Python: identical runs."""
    base = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    base.stop_ns = 2 * 10**9
    reference, ref_cap = simulate(base)
    mixed = sc.load(SCENARIO_DIR / "t1-sine-ii.toml")
    mixed.stop_ns = 2 * 10**9
    mixed.instances["plant"].fmi_version = 3
    mixed.instances["sensor"].implementation = "python"
    mixed.instances["observer"].implementation = "python"
    result, cap = simulate(mixed)
    assert reference.completed and result.completed
    assert np.array_equal(ref_cap.all, cap.all)


def test_noise_injection_on_a_connection_is_seeded():
    def noisy(seed: int) -> sc.Scenario:
        s = sc.load(SCENARIO_DIR / "hydro-1-ii.toml")
        s.connections[1].noise_variance = 1e-4
        s.connections[1].quantum = 1e-5
        s.seed = seed
        s.record = {"sensor": ["x", "y"], "plant": ["x1"]}
        return s

    _, a = simulate(noisy(5))
    _, b = simulate(noisy(5))
    _, c = simulate(noisy(6))
    assert np.array_equal(a.all, b.all)
    assert not np.array_equal(a.all, c.all)
    noise = a["sensor.x"] - a["plant.x1"]
    assert np.std(noise) == pytest.approx(0.01, rel=0.1)
    assert np.allclose(a["sensor.x"] / 1e-5, np.round(a["sensor.x"] / 1e-5), atol=1e-6)


def test_divergence_stops_the_run_and_names_the_culprit():
    s = sc.load(SCENARIO_DIR / "t2-tracking-ii.toml")
    sc.apply_overrides(s, sets=["controller.kv=-200"])
    result, cap = simulate(s)
    assert result.status == "diverged"
    assert "instance '" in result.message and "t=" in result.message
    assert result.samples == len(cap.t_ns) > 0
    assert np.all(np.isfinite(cap.all))
    assert cap.t_ns[-1] == result.end_ns < s.stop_ns
