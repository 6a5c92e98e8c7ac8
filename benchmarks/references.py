"""Independent references for the fidelity benchmark: the paper's equations written again in plain
numpy for scipy.

Nothing here imports the declarations: these are the independent expectations of the fidelity
benchmark and of tests/components/test_numerics.py.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

# Table 1
J, M, LB, G = 0.7013, 22.4466, 0.0641, 9.81
THETA1, THETA2 = 5.317, 11.6403
MLG = M * LB * G


def lncosh(z: float) -> float:
    a = abs(z)
    return a + math.log1p(math.exp(-2.0 * a)) - math.log(2.0)


def pendulum_rhs(x1: float, x2: float, u: float, vartheta: float, theta1=THETA1, theta2=THETA2):
    return x2, (u - theta1 * x2 - theta2 * math.tanh(vartheta * x2) - MLG * math.sin(x1)) / J


def pendulum_jac(x1: float, x2: float, vartheta: float) -> np.ndarray:
    return np.array(
        [
            [0.0, 1.0],
            [-MLG * math.cos(x1) / J, -(THETA1 + THETA2 * vartheta / math.cosh(min(vartheta * x2, 700.0)) ** 2) / J],
        ]
    )


def pendulum_zoh(inputs: list[float], h: float, vartheta: float) -> np.ndarray:
    """Pendulum from rest under a sample-and-hold input, Radau at rtol 1e-12, solved segment by
    segment where the held input is constant. Returns x at every sample, shape (N+1, 2)."""
    n = len(inputs)
    out = np.zeros((n + 1, 2))
    x = np.zeros(2)
    k = 0
    while k < n:
        j = k
        while j < n and inputs[j] == inputs[k]:
            j += 1
        u = inputs[k]
        sol = solve_ivp(
            lambda t, y, u=u: pendulum_rhs(y[0], y[1], u, vartheta),
            (k * h, j * h),
            x,
            method="Radau",
            rtol=1e-12,
            atol=1e-14,
            t_eval=np.arange(k, j + 1) * h,
            jac=lambda t, y: pendulum_jac(y[0], y[1], vartheta),
        )
        out[k : j + 1] = sol.y.T
        x = sol.y[:, -1]
        k = j
    return out


def ii_pendulum_continuous(u_of_t, T: float, vartheta: float, k1: float, gamma1: float, gamma2: float, h: float = 1e-3):
    """Plant and I&I observer (Prop. 1) solved together in continuous time (LSODA, rtol 1e-8).
    Returns times, x2, x2_hat, theta1_hat, theta2_hat at every h."""
    kappa = k1 / J

    def rhs(t, s):
        x1, x2, x2I, t1I, t2I = s
        u = u_of_t(t)
        xh = x2I + kappa * x1
        t1h = t1I - gamma1 * vartheta / (2 * k1) * xh * xh
        t2h = t2I - gamma2 / k1 * lncosh(vartheta * xh)
        th = math.tanh(vartheta * xh)
        d = u / J - MLG / J * math.sin(x1) - (t1h + k1) * xh / J - t2h * th / J
        q = kappa * xh + d
        return [*pendulum_rhs(x1, x2, u, vartheta), d, gamma1 * vartheta / k1 * xh * q, gamma2 * vartheta / k1 * th * q]

    t = np.arange(0, int(round(T / h)) + 1) * h
    sol = solve_ivp(rhs, (0, T), [0, 0, 0, 0, 0], method="LSODA", rtol=1e-8, atol=1e-10, t_eval=t)
    x1, x2, x2I, t1I, t2I = sol.y
    xh = x2I + kappa * x1
    t1h = t1I - gamma1 * vartheta / (2 * k1) * xh**2
    t2h = t2I - gamma2 / k1 * np.array([lncosh(vartheta * v) for v in xh])
    return t, x2, xh, t1h, t2h


def ii_hydro_continuous(T: float, k1: float = 0.005, h: float = 1e-3):
    """Hydro plant (eq. hydro, paper values) with u = 15 sin 200t and the I&I observer
    (Prop. 10), solved together (LSODA, rtol 1e-9). Returns times, x2, x2_hat."""
    a1 = a2 = a3 = 1.0
    th1 = th2 = 0.01
    vt = 100.0

    def rhs(t, s):
        x1, x2, x3, x2I, x3h, t1I, t2I = s
        u = 15 * math.sin(200 * t)
        xh = x2I + k1 * x1
        t1h = t1I - vt / (2 * k1) * xh * xh
        t2h = t2I - lncosh(vt * xh) / k1
        th = math.tanh(vt * xh)
        d = a1 * x3h - (t1h + k1) * xh - t2h * th
        q = k1 * xh + d
        return [
            x2,
            -th1 * x2 - th2 * math.tanh(vt * x2) + a1 * x3,
            -a2 * x2 - a3 * x3 + u,
            d,
            -a2 * xh - a3 * x3h + u,
            vt / k1 * xh * q,
            vt / k1 * th * q,
        ]

    t = np.arange(0, int(round(T / h)) + 1) * h
    sol = solve_ivp(rhs, (0, T), [0.0] * 7, method="LSODA", rtol=1e-9, atol=1e-12, t_eval=t, max_step=1e-3)
    return t, sol.y[1], sol.y[3] + k1 * sol.y[0]
