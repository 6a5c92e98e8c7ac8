"""The FMUs against independent references: scipy at tight tolerance, analytic solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from benchmarks import references as ref
from tests.support.harness import Fmu, rms

H = 1e-3


def square(t: float) -> float:
    s = math.sin(math.pi * t / 3)
    return 14.0 * ((s > 0) - (s < 0))


def open_loop(observer: str, fmi: int, steps: int, source: dict, plant: dict, obs: dict, plant_name: str = "Pendulum"):
    """source -> plant.u, observer.u; plant.x1 -> observer.y, sampled and held at H."""
    src = Fmu("SignalSource", fmi, "source", **source).start()
    pl = Fmu(plant_name, fmi, "plant", **plant).start()
    ob = Fmu(observer, fmi, "observer", **obs).start()
    rows = []
    for k in range(steps + 1):
        t = k * H
        u = src.get("u")
        pl.set("u", u)
        ob.set("u", u)
        ob.set("y", pl.get("x1"))
        rows.append([t, pl.get("x2"), *ob.get_many(["x2_hat", "theta1_hat", "theta2_hat"])])
        if k < steps:
            for f in (src, pl, ob):
                f.do_step(t, H)
    return np.array(rows)


def square_wave_error(fmi: int, T: float) -> float:
    """max |x2 - Radau| of the 1 ms co-simulated pendulum on the T1 square wave (vartheta = 500)."""
    steps = int(round(T / H))
    src = Fmu("SignalSource", fmi, kind=1, A=14.0, omega=math.pi / 3).start()
    plant = Fmu("Pendulum", fmi, vartheta=500.0).start()
    inputs, x2 = [], [plant.get("x2")]
    for k in range(steps):
        u = src.get("u")
        inputs.append(u)
        plant.set("u", u)
        plant.do_step(k * H, H)
        src.do_step(k * H, H)
        x2.append(plant.get("x2"))
    mismatched = [k for k in range(steps) if inputs[k] != square(k * H)]
    assert all(k % 3000 == 0 for k in mismatched)  # only exactly at a switching instant
    reference = ref.pendulum_zoh(inputs, H, 500.0)
    return float(np.max(np.abs(np.array(x2) - reference[:, 1])))


@pytest.mark.parametrize("fmi", [2, 3])
def test_pendulum_square_wave_matches_stiff_reference(fmi):
    """T1 square wave, vartheta = 500: 1 ms co-simulated plant vs Radau (rtol 1e-12) with the
    same held input, over 12 s (four switches and the stick phases at zero speed)."""
    error = square_wave_error(fmi, 12.0)
    assert error < 1e-5, f"max |x2 - reference| = {error:.3g} rad/s"


def test_pendulum_free_swing_conserves_energy():
    """No friction, no input: E = J x2²/2 + m l_b g (1 - cos x1) is constant."""
    plant = Fmu("Pendulum", 2, theta1=0.0, theta2=0.0, x1_start=1.0).start()

    def energy():
        return 0.5 * ref.J * plant.get("x2") ** 2 + ref.MLG * (1 - math.cos(plant.get("x1")))

    e0 = energy()
    drift = 0.0
    for k in range(10_000):
        plant.do_step(k * H, H)
        drift = max(drift, abs(energy() - e0))
    assert e0 > 5.0
    assert drift / e0 < 1e-8, f"relative energy drift {drift / e0:.2e}"


def test_hydro_without_friction_matches_linear_solution():
    """theta = 0 makes eq. (hydro) linear: compare with the exact zero-order-hold solution."""
    plant = Fmu("HydroMechanical", 3, theta1=0.0, theta2=0.0).start()
    A = np.array([[0, 1, 0], [0, 0, 1.0], [0, -1.0, -1.0]])
    B = np.array([0, 0, 1.0])
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3] = A * H, B * H
    phi = expm(aug)
    x = np.zeros(3)
    worst = 0.0
    for k in range(2000):
        u = 15 * math.sin(200 * k * H)
        plant.set("u", u)
        plant.do_step(k * H, H)
        x = phi[:3, :3] @ x + phi[:3, 3] * u
        worst = max(worst, np.max(np.abs(np.array(plant.get_many(["x1", "x2", "x3"])) - x)))
    assert worst < 1e-10, f"max deviation from the linear solution {worst:.2e}"


@pytest.mark.parametrize("form", [0, 1, 2])
def test_reference_derivatives_match_finite_differences(form):
    f = Fmu("Reference", 2, form=form, A=0.3, b=2.0, omega=7.0).start()
    d = 1e-5
    t = 0.0
    for target in (0.13, 0.7, 1.9, 3.4):
        samples = []
        for tt in (target - d, target, target + d):
            f.do_step(t, tt - t)
            t = tt
            samples.append(f.get_many(["xd", "xd_dot", "xd_ddot"]))
        (xm, vm, _), (x0, v0, a0), (xp, vp, _) = samples
        assert (xp - xm) / (2 * d) == pytest.approx(v0, rel=1e-6, abs=1e-8)
        assert (vp - vm) / (2 * d) == pytest.approx(a0, rel=1e-5, abs=1e-6)
    if form == 0:
        f0 = Fmu("Reference", 2, form=0).start()
        assert f0.get_many(["xd", "xd_dot", "xd_ddot"]) == [0.0, 0.0, 0.0]  # starts from rest


CASES = {
    # name: (source, plant, observer params, window start, stop, continuous RMS in docs/model-notes.md)
    "t1-sine": (
        dict(kind=0, A=25.0, omega=5.0),
        dict(vartheta=50.0),
        dict(k1=1.0, gamma1=1.0, gamma2=1.0, vartheta=50.0),
        10.0,
        40.0,
    ),
    "t1-square": (
        dict(kind=1, A=14.0, omega=math.pi / 3),
        dict(vartheta=500.0),
        dict(k1=0.7, gamma1=0.7, gamma2=1.0, vartheta=500.0),
        10.0,
        45.0,
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ii_observer_reproduces_continuous_time_theory(case):
    """RMS(x2_hat - x2) of the 1 ms observer FMU within 1.5x of the continuous-time observer;
    on the exciting sine input its estimates reach Table 1 within 1%."""
    source, plant, obs, t0, T = CASES[case]
    rows = open_loop("IIObserverPendulum", 2, int(round(T / H)), source, plant, obs)
    if source["kind"] == 0:
        u_of_t = lambda t: 25 * math.sin(5 * t)  # noqa: E731
    else:
        u_of_t = square
    t, x2, xh, t1h, t2h = ref.ii_pendulum_continuous(
        u_of_t, T, obs["vartheta"], obs["k1"], obs["gamma1"], obs["gamma2"]
    )
    window = rows[:, 0] >= t0
    sampled = rms(rows[window, 2] - rows[window, 1])
    continuous = rms((xh - x2)[t >= t0])
    assert sampled <= 1.5 * continuous, f"1 ms {sampled:.3g} vs continuous {continuous:.3g}"
    if case == "t1-sine":
        assert 3.0e-4 < continuous < 3.8e-4  # docs/model-notes.md#ii-observer-pendulum: 3.4e-4
        assert rows[-1, 3] == pytest.approx(ref.THETA1, rel=0.01)
        assert rows[-1, 4] == pytest.approx(ref.THETA2, rel=0.01)


def test_hydro_ii_observer_reproduces_continuous_time_theory():
    src = dict(kind=0, A=15.0, omega=200.0)
    rows = open_loop("IIObserverHydro", 3, 2000, src, {}, dict(k1=0.005), plant_name="HydroMechanical")
    t, x2, xh = ref.ii_hydro_continuous(2.0)
    window = rows[:, 0] >= 1.0
    sampled = rms(rows[window, 2] - rows[window, 1])
    continuous = rms((xh - x2)[t >= 1.0])
    assert 5e-4 < continuous < 8e-4  # docs/model-notes.md#ii-observer-hydro: 6.6e-4
    assert sampled <= 1.5 * continuous, f"1 ms {sampled:.3g} vs continuous {continuous:.3g}"


def test_lncosh_does_not_overflow():
    """vartheta x2_hat = 1000: cosh overflows a double, ln cosh must not."""
    ob = Fmu("IIObserverPendulum", 2, vartheta=500.0, x2_hat_start=2.0).start()
    assert ob.get("theta2I") == pytest.approx(1000.0 - math.log(2.0), rel=1e-12)
    assert ob.get("theta2_hat") == 0.0
    ob.set("u", 0.0)
    for k in range(100):
        ob.do_step(k * H, H)
    assert all(math.isfinite(v) for v in ob.get_many(["x2_hat", "theta1_hat", "theta2_hat"]))


def test_sm_observer_with_large_initial_gain_stays_finite():
    """T1 square settings, Gamma(0) = 1000 I: the information form keeps every signal finite."""
    rows = open_loop(
        "SMObserverPendulum",
        2,
        20_000,
        dict(kind=1, A=14.0, omega=math.pi / 3),
        dict(vartheta=500.0),
        dict(alpha1=200.0, alpha2=2000.0, gamma0=1000.0, vartheta=500.0, theta1_bar=7.0, theta2_bar=15.0),
    )
    assert np.all(np.isfinite(rows))
    assert np.max(np.abs(rows[:, 3:])) < 1e3
