"""Numerical fidelity of the FMUs at full study length (the tests run shorter versions).

Plant: the T1 square wave (vartheta = 500, 45 s) co-simulated at 1 ms against Radau at rtol
1e-12 with the same held input. Observers: RMS(x2_hat - x2) of the 1 ms FMU co-simulation
over the evaluation window against the continuous-time plant+observer (LSODA).

The FMI 2.0 FMUs are driven by fmpy's FMU2Slave directly, nothing of ours in between.

    .venv/bin/python -m benchmarks.fidelity
"""

from __future__ import annotations

import math
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from benchmarks import references as ref
from orchestrator.paths import FMU_DIR

H = 1e-3
CASES = {
    # name: (source, plant, observer parameters, window start, stop)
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


class Fmu:
    """One FMI 2.0 instance of ``fmus/fmi2/<name>.fmu``, parameters set, initialised."""

    def __init__(self, name: str, instance: str = "a", **params: float) -> None:
        path = FMU_DIR / "fmi2" / f"{name}.fmu"
        md = read_model_description(path)
        self.vars = {v.name: v for v in md.modelVariables}
        self.slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(path),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance,
        )
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for key, value in params.items():
            self.set(key, value)
        self.slave.exitInitializationMode()

    def set(self, name: str, value: float) -> None:
        v = self.vars[name]
        if v.type == "Integer":
            self.slave.setInteger([v.valueReference], [int(value)])
        else:
            self.slave.setReal([v.valueReference], [float(value)])

    def get(self, name: str) -> float:
        return self.slave.getReal([self.vars[name].valueReference])[0]

    def do_step(self, t: float, h: float) -> None:
        self.slave.doStep(t, h)


def rms(values) -> float:
    values = np.asarray(values)
    return float(np.sqrt(np.mean(values * values)))


def square(t: float) -> float:
    s = math.sin(math.pi * t / 3)
    return 14.0 * ((s > 0) - (s < 0))


def open_loop(
    observer: str, steps: int, source: dict, plant: dict, obs: dict, plant_name: str = "Pendulum"
) -> np.ndarray:
    """source -> plant.u, observer.u; plant.x1 -> observer.y, sampled and held at H.
    Rows: t, x2, x2_hat, theta1_hat, theta2_hat."""
    src, pl, ob = (
        Fmu("SignalSource", "source", **source),
        Fmu(plant_name, "plant", **plant),
        Fmu(observer, "observer", **obs),
    )
    rows = []
    for k in range(steps + 1):
        t = k * H
        u = src.get("u")
        pl.set("u", u)
        ob.set("u", u)
        ob.set("y", pl.get("x1"))
        rows.append([t, pl.get("x2"), *(ob.get(n) for n in ("x2_hat", "theta1_hat", "theta2_hat"))])
        if k < steps:
            for f in (src, pl, ob):
                f.do_step(t, H)
    return np.array(rows)


def square_wave_error(T: float) -> float:
    """max |x2 - Radau| of the 1 ms co-simulated pendulum on the T1 square wave (vartheta = 500)."""
    steps = int(round(T / H))
    src = Fmu("SignalSource", kind=1, A=14.0, omega=math.pi / 3)
    plant = Fmu("Pendulum", vartheta=500.0)
    inputs, x2 = [], [plant.get("x2")]
    for k in range(steps):
        u = src.get("u")
        inputs.append(u)
        plant.set("u", u)
        plant.do_step(k * H, H)
        src.do_step(k * H, H)
        x2.append(plant.get("x2"))
    reference = ref.pendulum_zoh(inputs, H, 500.0)
    return float(np.max(np.abs(np.array(x2) - reference[:, 1])))


def main() -> None:
    start = time.perf_counter()
    print(f"Pendulum, T1 square wave, vartheta = 500, 45 s: max |x2 - Radau| = {square_wave_error(45.0):.2e} rad/s")
    for case, (source, plant, obs, t0, T) in CASES.items():
        rows = open_loop("IIObserverPendulum", int(round(T / H)), source, plant, obs)
        u_of_t = (lambda t: 25 * math.sin(5 * t)) if source["kind"] == 0 else square
        t, x2, xh, _, _ = ref.ii_pendulum_continuous(
            u_of_t, T, obs["vartheta"], obs["k1"], obs["gamma1"], obs["gamma2"]
        )
        w = rows[:, 0] >= t0
        sampled, continuous = rms(rows[w, 2] - rows[w, 1]), rms((xh - x2)[t >= t0])
        print(
            f"I&I pendulum, {case}: RMS x2_hat - x2 over [{t0:g}, {T:g}] s: 1 ms {sampled:.3e}, "
            f"continuous {continuous:.3e}, ratio {sampled / continuous:.3f}; theta_hat({T:g}) = "
            f"({rows[-1, 3]:.5f}, {rows[-1, 4]:.5f}) vs Table 1 ({ref.THETA1}, {ref.THETA2})"
        )
    rows = open_loop(
        "IIObserverHydro", 2000, dict(kind=0, A=15.0, omega=200.0), {}, dict(k1=0.005), plant_name="HydroMechanical"
    )
    t, x2, xh = ref.ii_hydro_continuous(2.0)
    w = rows[:, 0] >= 1.0
    sampled, continuous = rms(rows[w, 2] - rows[w, 1]), rms((xh - x2)[t >= 1.0])
    print(
        f"I&I hydro: RMS x2_hat - x2 over [1, 2] s: 1 ms {sampled:.3e}, continuous {continuous:.3e}, "
        f"ratio {sampled / continuous:.3f}"
    )
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
