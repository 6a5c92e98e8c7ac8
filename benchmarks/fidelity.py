"""Numerical fidelity of the FMUs at full study length (the tests run shorter versions).

Plant: the T1 square wave (vartheta = 500, 45 s) co-simulated at 1 ms against Radau at rtol
1e-12 with the same held input. Observers: RMS(x2_hat - x2) of the 1 ms FMU co-simulation
over the evaluation window against the continuous-time plant+observer (LSODA).

    .venv/bin/python -m benchmarks.fidelity
"""

from __future__ import annotations

import math
import time

from tests import references as ref
from tests.harness import rms
from tests.test_numerics import CASES, H, open_loop, square, square_wave_error


def main() -> None:
    start = time.perf_counter()
    print(f"Pendulum, T1 square wave, vartheta = 500, 45 s: max |x2 - Radau| = {square_wave_error(2, 45.0):.2e} rad/s")
    for case, (source, plant, obs, t0, T) in CASES.items():
        rows = open_loop("IIObserverPendulum", 2, int(round(T / H)), source, plant, obs)
        u_of_t = (lambda t: 25 * math.sin(5 * t)) if source["kind"] == 0 else square
        t, x2, xh, _, _ = ref.ii_pendulum_continuous(u_of_t, T, obs["vartheta"], obs["k1"], obs["gamma1"],
                                                     obs["gamma2"])
        w = rows[:, 0] >= t0
        sampled, continuous = rms(rows[w, 2] - rows[w, 1]), rms((xh - x2)[t >= t0])
        print(f"I&I pendulum, {case}: RMS x2_hat - x2 over [{t0:g}, {T:g}] s: 1 ms {sampled:.3e}, "
              f"continuous {continuous:.3e}, ratio {sampled / continuous:.3f}; theta_hat({T:g}) = "
              f"({rows[-1, 3]:.5f}, {rows[-1, 4]:.5f}) vs Table 1 ({ref.THETA1}, {ref.THETA2})")
    rows = open_loop("IIObserverHydro", 2, 2000, dict(kind=0, A=15.0, omega=200.0), {}, dict(k1=0.005),
                     plant_name="HydroMechanical")
    t, x2, xh = ref.ii_hydro_continuous(2.0)
    w = rows[:, 0] >= 1.0
    sampled, continuous = rms(rows[w, 2] - rows[w, 1]), rms((xh - x2)[t >= 1.0])
    print(f"I&I hydro: RMS x2_hat - x2 over [1, 2] s: 1 ms {sampled:.3e}, continuous {continuous:.3e}, "
          f"ratio {sampled / continuous:.3f}")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
