"""The fit: bounded nonlinear least squares on the output residuals, and what the data determines.

scipy's ``least_squares`` (trust-region reflective, forward-difference Jacobian, ``x_scale="jac"``)
minimises the scaled residuals over the window; at the optimum s² (JᵀJ)⁻¹ gives the standard
errors and correlations, which assume white residuals (their lag-1 autocorrelation checks it),
and ``condition`` is that of J with unit columns. ``_undetermined`` names the parameters the data
does not hold: too large a standard error, a bound that stops the fit, a weak singular direction.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from orchestrator.calibration.data import Measured
from orchestrator.calibration.definition import Calibration
from orchestrator.calibration.simulator import Simulator
from orchestrator.cosim.slaves import SlaveError
from orchestrator.errors import UserError

DIFF_STEP = 1e-6
WEAK_COMPONENT = 0.3
FTOL_SAMPLES = 0.01  # ftol = 0.01/m: the last step changed the cost by less than 0.1 standard error


@dataclass
class Fit:
    names: list[str]  # every fitted value: the parameters, then the estimated initial states' parameters
    values: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    condition: float
    rms_residual: dict[str, float]  # per output, in the output's unit
    autocorrelation: dict[str, float]  # per output: lag-1 autocorrelation of the residuals (0: white)
    simulated: np.ndarray  # (n+1, outputs) at the optimum
    residuals: np.ndarray  # simulated − measured, unscaled
    nfev: int  # least_squares' function evaluations (without the Jacobian's)
    njev: int
    simulations: int  # every simulation run, the Jacobian's included
    status: int
    message: str
    wall_seconds: float
    undetermined: dict[str, str] = field(default_factory=dict)  # name -> why
    initial_parameters: dict[str, str] = field(default_factory=dict)  # state -> its start parameter

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


def fit(
    cal: Calibration, measured: Measured, sim: Simulator, progress: Callable[[int, float], None] | None = None
) -> Fit:
    """Fit ``cal.parameters`` (and ``cal.estimate_initial``) to the measured outputs."""
    estimated = {s: sim.initial[s] for s in cal.estimate_initial}
    names = [p.name for p in cal.parameters] + list(estimated.values())
    x0 = np.array([p.start for p in cal.parameters] + [measured.initial[s] for s in estimated])
    low = [p.low for p in cal.parameters] + [-math.inf] * len(estimated)
    high = [p.high for p in cal.parameters] + [math.inf] * len(estimated)
    held = {sim.initial[s]: measured.initial[s] for s in cal.initial if s not in estimated}
    scales = np.array([o.scale for o in cal.outputs])
    start_ns, wall = int(measured.times_ns[0]), time.perf_counter()
    penalty: list[np.ndarray] = []

    def residuals(x: np.ndarray) -> np.ndarray:
        try:
            y = sim.run({**held, **dict(zip(names, x.tolist(), strict=True))}, measured.inputs, start_ns)
        except SlaveError as exc:
            if not penalty:
                raise UserError(f"{cal.path}: parameters: the model fails at the start values: {exc}") from None
            return penalty[0]  # a failing trial point: the trust region shrinks away from it
        r = ((y - measured.outputs) / scales).ravel()
        if not penalty:
            penalty.append(np.full(r.shape, 10 * float(np.max(np.abs(r))) + 1.0))
        if progress is not None:
            progress(sim.evaluations, 0.5 * float(r @ r))
        return r

    first = sim.evaluations
    result = least_squares(
        residuals,
        x0,
        bounds=(low, high),
        x_scale="jac",
        diff_step=DIFF_STEP,
        method="trf",
        ftol=max(1e-10, FTOL_SAMPLES / len(measured.outputs.ravel())),
    )
    simulations = sim.evaluations - first
    y = sim.run({**held, **dict(zip(names, result.x.tolist(), strict=True))}, measured.inputs, start_ns)
    out = _statistics(cal, names, result, y, measured)
    out.simulations, out.wall_seconds = simulations, time.perf_counter() - wall
    out.initial_parameters = estimated
    return out


def _statistics(cal: Calibration, names: list[str], result, y: np.ndarray, measured: Measured) -> Fit:
    J = np.asarray(result.jac, dtype=float)
    m, p = J.shape
    s2 = 2 * float(result.cost) / max(m - p, 1)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    null = sv <= sv[0] * 1e-15
    cov = s2 * (vt[~null].T / sv[~null] ** 2) @ vt[~null]
    blind = np.any(np.abs(vt[null]) > 1e-8, axis=0)  # parameters with a share in a direction of no effect
    cov[blind, :] = cov[:, blind] = math.inf
    stderr = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    norms = np.linalg.norm(J, axis=0)
    scaled = J / np.where(norms > 0, norms, 1)
    _, ssv, svt = np.linalg.svd(scaled, full_matrices=False)
    condition = float(ssv[0] / ssv[-1]) if ssv[-1] > 0 else math.inf
    residual = y - measured.outputs
    fit = Fit(
        names,
        np.asarray(result.x, dtype=float),
        stderr,
        corr,
        condition,
        {o.name: float(np.sqrt(np.mean(residual[:, i] ** 2))) for i, o in enumerate(cal.outputs)},
        {o.name: _lag1(residual[:, i]) for i, o in enumerate(cal.outputs)},
        y,
        residual,
        int(result.nfev),
        int(result.njev or 0),
        0,
        int(result.status),
        str(result.message),
        0.0,
    )
    step = np.linalg.lstsq(J, -np.asarray(result.fun, dtype=float), rcond=None)[0]  # Gauss-Newton, from the end
    fit.undetermined = _undetermined(cal, fit, result.active_mask, step, ssv, svt)
    return fit


def _lag1(r: np.ndarray) -> float:
    """Lag-1 autocorrelation of the residuals: about 0 for measurement noise, near 1 for model error."""
    r = r - np.mean(r)
    den = float(r @ r)
    return float(r[1:] @ r[:-1]) / den if den > 0 else math.nan


def _bound_side(p, value: float, step: float, active: int) -> str | None:
    """'lower'/'upper' when the fit ends at that bound, or a Gauss-Newton step from the end would
    cross it (the bound, not the data, stops the fit); else None."""
    if active:
        return "lower" if active < 0 else "upper"
    if value + step < p.low:
        return "lower"
    return "upper" if value + step > p.high else None


def _undetermined(
    cal: Calibration, fit: Fit, active: np.ndarray, step: np.ndarray, sv: np.ndarray, vt: np.ndarray
) -> dict[str, str]:
    """The fitted parameters the data does not determine, with the reason."""
    why: dict[str, str] = {}
    for i, p in enumerate(cal.parameters):
        value, se = fit.values[i], fit.stderr[i]
        reasons = []
        if not math.isfinite(se) or se > cal.relative_stderr_limit * abs(value):
            share = f"{100 * se / abs(value):.3g} %" if value and math.isfinite(se) else "no finite value"
            reasons.append(f"standard error {share} of the value (limit {100 * cal.relative_stderr_limit:g} %)")
        side = _bound_side(p, value, float(step[i]), int(active[i]))
        if side:
            reasons.append(
                f"ends at its {side} bound ({p.low if side == 'lower' else p.high:g}), the fit would go beyond it"
            )
        if reasons:
            why[p.name] = "; ".join(reasons)
    if fit.condition > cal.condition_limit:
        for k in np.flatnonzero(sv < sv[0] / cal.condition_limit):
            for i in np.flatnonzero(np.abs(vt[k]) >= WEAK_COMPONENT):
                name = fit.names[i]
                why.setdefault(
                    name,
                    f"in a direction the data hardly sees (condition {fit.condition:.3g} > {cal.condition_limit:g})",
                )
    return why
