"""The signals of a study run, taken from its MCAP log, and the metrics computed from them.

``signals(log)`` names what the figures and metrics need (speed error, parameter errors,
tracking error, control, ...) whatever the observer; ``compute(...)`` gives the metrics over an
evaluation window, each defined in docs/metrics.md#metric-definitions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection
from dataclasses import dataclass, field
from functools import cache, lru_cache

import numpy as np

from orchestrator.cosim.fmi.model_description import describe
from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.logs.reader import Log
from orchestrator.paths import model_fmu
from orchestrator.studies import native, spectra

CHATTER_HZ = 50.0
PENDULUM, HYDRO = "pendulum", "hydro"
II, SM = "ii", "sm"


@dataclass
class RunSignals:
    """Aligned time series of one run, named by what they mean."""

    name: str
    label: str
    system: str  # PENDULUM or HYDRO
    family: str  # II or SM
    closed_loop: bool
    t: np.ndarray
    series: dict[str, np.ndarray]
    units: dict[str, str]
    truth: dict[str, float]  # the plant's theta1, theta2 and the observer's vartheta
    status: str = RunStatus.COMPLETED
    message: str = ""
    stop_time: float = math.nan
    extra: dict[str, float] = field(default_factory=dict)

    def has(self, name: str) -> bool:
        return name in self.series


def _parameter(log: Log, instance: str, name: str) -> float:
    """A parameter's value in the run: the scenario's (with overrides) or the model's start value."""
    values = json.loads(log.run.get(f"{instance}.parameters", "{}") or "{}")
    if name in values:
        return float(values[name])
    return float(_variables(log.run[f"{instance}.model"])[name].start)


@cache
def _variables(model: str) -> dict:
    """name -> variable (start value, unit) of one of our models, from its FMI 2.0 FMU's
    modelDescription (the declaration's values, the same in both FMI versions)."""
    return {v.name: v for v in describe(model_fmu(model, 2), f"model {model}").modelVariables}


def _unit(model: str, name: str) -> str:
    return _variables(model)[name].unit or ""


def signals(log: Log, name: str = "", label: str = "") -> RunSignals:
    """The named signals of a pendulum or hydro run with a plant, a sensor and an observer."""
    plant_model, obs_model = log.run.get("plant.model", ""), log.run.get("observer.model", "")
    system = HYDRO if plant_model == "HydroMechanical" else PENDULUM
    family = SM if obs_model.startswith("SM") else II
    closed = "/controller" in log.topics
    plant, obs = log.topic("plant"), log.topic("observer")
    drive = log.topic("controller") if closed else log.topic("source")
    n = min(len(plant.times_ns), len(obs.times_ns), len(drive.times_ns))  # Topic.t divides every time
    cut = slice(0, n)
    s: dict[str, np.ndarray] = {"x1": plant["x1"][cut], "x2": plant["x2"][cut], "u": drive["u"][cut]}
    units = {"x1": _unit(plant_model, "x1"), "x2": _unit(plant_model, "x2"), "u": _unit(plant_model, "u")}
    speed = "zeta2_hat" if system == HYDRO and family == SM else "x2_hat"
    s["x2_hat"] = obs[speed][cut]
    s["x2_error"] = s["x2_hat"] - s["x2"]
    truth = {k: _parameter(log, "plant", k) for k in ("theta1", "theta2")}
    obs_vars = _variables(obs_model)
    truth["vartheta"] = _parameter(log, "observer" if "vartheta" in obs_vars else "plant", "vartheta")
    if "theta1_hat" in obs.fields:
        for k in ("theta1", "theta2"):
            s[f"{k}_hat"] = obs[f"{k}_hat"][cut]
            s[f"{k}_error"] = s[f"{k}_hat"] - truth[k]
            units[f"{k}_error"] = _unit(plant_model, k)
    if closed:
        s["xd"] = log.topic("reference")["xd"][cut]
        s["e1"] = s["x1"] - s["xd"]
        units["e1"] = units["x1"]
    if "u_applied" in plant.fields:
        s["u_applied"] = plant["u_applied"][cut]
    if system == HYDRO:
        s["x3"], s["x2_dot"] = plant["x3"][cut], plant["x2_dot"][cut]
        units["x3"], units["x2_dot"] = _unit(plant_model, "x3"), _unit(plant_model, "x2_dot")
        if "x3_hat" in obs.fields:
            s["x3_error"] = obs["x3_hat"][cut] - s["x3"]
            units["x3_error"] = units["x3"]
        if "zeta3_hat" in obs.fields:
            s["accel_error"] = obs["zeta3_hat"][cut] - s["x2_dot"]
            units["accel_error"] = units["x2_dot"]
    units["x2_error"] = units["x2_hat"] = units["x2"]
    # hydro: the largest |output| of the observer, the largest of each field's (no stacked copy; the same value)
    peaks = [np.max(np.abs(obs[k][cut])) for k in obs.fields] if obs.fields and n and system == HYDRO else [0.0]
    return RunSignals(
        name=name,
        label=label or name,
        system=system,
        family=family,
        closed_loop=closed,
        t=plant.times_ns[cut] / NS,
        series=s,
        units=units,
        truth=truth,
        status=log.status,
        message=log.result.get("message", ""),
        stop_time=float(log.run.get("stop_time", "nan")),
        extra={"max_abs_estimate": float(np.max(peaks)) if n else math.nan} if system == HYDRO else {},
    )


def window_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """Samples with window[0] <= t <= window[1]."""
    return (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)


def window_index(t: np.ndarray, window: tuple[float, float]) -> slice | np.ndarray:
    """``window_mask`` as a slice when its samples are contiguous (a run's times are in order), so
    that the window's values are views, not copies (the same values); else the mask."""
    m = window_mask(t, window)
    count = int(np.count_nonzero(m))
    first = int(m.argmax()) if count else 0
    return slice(first, first + count) if m[first : first + count].all() else m


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def high_frequency_fraction(x: np.ndarray, dt: float, cutoff_hz: float = CHATTER_HZ) -> float:
    """Fraction of the power of x (mean removed, Hann window) above cutoff_hz."""
    return high_frequency_fractions([x], dt, cutoff_hz)[0]


@cache
def _hann(n: int) -> np.ndarray:
    window = np.hanning(n)
    window.flags.writeable = False
    return window


def high_frequency_fractions(xs: list[np.ndarray], dt: float, cutoff_hz: float = CHATTER_HZ) -> list[float]:
    """``high_frequency_fraction`` of signals of one length (``spectra.power_spectra``: two per
    transform; ``native`` when it is built, the same bits); NaN for a signal with a value that is
    not finite, 0 for a constant one."""
    return _fractions([xs], dt, cutoff_hz)[0]


def _fractions(groups: list[list[np.ndarray]], dt: float, cutoff_hz: float = CHATTER_HZ) -> list[list[float]]:
    """``high_frequency_fractions`` of each group of signals, all of one length, each group's
    paired among themselves (the same values as one group at a time); ``native`` transforms all
    the groups' pairs in one call."""
    n = len(groups[0][0]) if groups and groups[0] else 0
    if n < 4:
        return [[math.nan] * len(xs) for xs in groups]
    window = _hann(n)
    first_high = _first_high(n, dt, cutoff_hz)
    lib = native.library()
    if lib is not None:
        return native.chattering_fractions(lib, groups, window, first_high, spectra.dft)
    return [_numpy_fractions(xs, window, first_high) for xs in groups]


def _numpy_fractions(xs: list[np.ndarray], window: np.ndarray, first_high: int) -> list[float]:
    n = len(window)
    rows = [(x - np.mean(x)) * window for x in xs]
    finite = [bool(np.isfinite(r).all()) for r in rows]
    power = iter(spectra.power_spectra([r for r, ok in zip(rows, finite, strict=True) if ok]) if any(finite) else ())
    out = []
    for ok in finite:
        if not ok:
            out.append(math.nan)
            continue
        p = next(power)
        p[1 : n - len(p) + 1] *= 2  # one-sided: every bin but DC (and Nyquist, for even length)
        total = float(p.sum())
        out.append(float(p[first_high:].sum() / total) if total > 0 else 0.0)
    return out


@lru_cache(maxsize=64)
def _first_high(n: int, dt: float, cutoff_hz: float) -> int:
    """The first of the bins 0 … n // 2 above cutoff_hz (``np.fft.rfftfreq(n, dt)``, in order)."""
    return int(np.count_nonzero(~(np.fft.rfftfreq(n, dt) > cutoff_hz)))


def total_variation_rate(x: np.ndarray, duration: float) -> float:
    """Σ|Δx| per second."""
    return float(np.abs(np.diff(x)).sum() / duration) if len(x) > 1 and duration > 0 else math.nan


def _sliding_integrals(
    t: np.ndarray, fs: tuple[np.ndarray, ...], span: float, at: slice = slice(None)
) -> list[np.ndarray]:
    """[∫_{t−span}^{t} f ds by the trapezoidal rule for each f] at the samples ``at``, from t[0]'s
    cumulative sums."""
    dt = np.diff(t)
    ts = t[at]
    start = _first_at_or_after(t, ts - span - 1e-9)  # first sample at or after t − span
    out = []
    for f in fs:
        cum = np.empty(len(t))
        cum[0] = 0.0
        np.cumsum(0.5 * (f[1:] + f[:-1]) * dt, out=cum[1:])
        out.append(cum[at] - cum[start])
    return out


def _first_at_or_after(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``np.searchsorted(t, q)`` of times in order: guessed from the mean step and moved until
    t[i - 1] < q <= t[i] (a step or two for a run's even steps, then cheaper than a binary search
    per value), the binary search when the guesses do not settle."""
    n = len(t)
    h = (t[-1] - t[0]) / (n - 1) if n > 1 else 0.0
    if not h > 0 or not np.isfinite(h):
        return np.searchsorted(t, q)
    i = np.clip(np.ceil((q - t[0]) / h), 0, n).astype(np.intp)
    for _ in range(4):
        low = (i > 0) & (t[np.maximum(i - 1, 0)] >= q)  # t[i - 1] already reaches q: too far
        high = (i < n) & (t[np.minimum(i, n - 1)] < q)  # t[i] still below q: not far enough
        if not (low.any() or high.any()):
            return i
        i += high.astype(np.intp) - low.astype(np.intp)
    return np.searchsorted(t, q)


def excitation(
    t: np.ndarray, x2_hat: np.ndarray, vartheta: float, span: float, at: slice = slice(None)
) -> tuple[np.ndarray, np.ndarray]:
    """(λmin, λmax) of (1/span)∫_{t−span}^{t} φφᵀ ds, φ = [x̂2, tanh(ϑ x̂2)], at every sample; NaN before
    t = span. ``at``: only these samples (a slice), NaN at the others, from the samples their
    windows need (the cumulative sums start where the first one's window starts, not at t[0]: the
    same values to rounding)."""
    lam_min, lam_max = np.full(len(t), math.nan), np.full(len(t), math.nan)
    if len(t) < 2:
        return lam_min, lam_max
    first, stop, step = at.indices(len(t))
    if step != 1:
        raise ValueError(f"at: a slice of consecutive samples, not every {step}th")
    if first >= stop:
        return lam_min, lam_max
    lo = int(np.searchsorted(t, t[first] - span - 1e-9))  # where the first window starts
    phi1 = x2_hat[lo:stop]  # the samples the windows of ``at`` need
    phi2 = np.tanh(vartheta * phi1)
    lib = native.library()
    if lib is not None:
        lam_min[at], lam_max[at] = native.excitation(lib, t, phi1, phi2, lo, first, stop, span)
        return lam_min, lam_max
    a, b, c = _sliding_integrals(t[lo:stop], (phi1 * phi1, phi1 * phi2, phi2 * phi2), span, slice(first - lo, None))
    ok = t[first:stop] - t[0] >= span - 1e-9  # a full window since the run's start
    ok = slice(None) if ok.all() else ok
    a, b, c = a[ok] / span, b[ok] / span, c[ok] / span
    top = (a + c) / 2 + np.hypot((a - c) / 2, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        bottom = np.where(top > 0, (a * c - b * b) / top, 0.0)  # det/λmax: no cancellation in the mean
    lam_min[at][ok], lam_max[at][ok] = np.maximum(bottom, 0.0), top  # views: slices of lam_min, lam_max
    return lam_min, lam_max


def effective_window(window: tuple[float, float], stop_time: float) -> tuple[float, float]:
    """The window clipped to the run; a run shorter than the window's start uses its second half."""
    start, end = window
    end = min(end, stop_time)
    if start >= end:
        start = stop_time / 2
    return start, end


CHATTERING_METRICS = (
    "chattering_index",
    "speed_chattering_index",
    "speed_error_chattering_index",
    "control_chattering_index",
)
EXCITATION_METRICS = ("excitation_lambda_min", "excitation_ratio")


def compute(
    sig: RunSignals, window: tuple[float, float], excitation_span: float, only: Collection[str] | None = None
) -> dict[str, float | str]:
    """The metrics of one run over its evaluation window (module docstring); without ``only``, also
    stores λmin(t) and λmin/λmax as the series ``excitation`` and ``excitation_ratio``. ``only``: the
    metrics wanted; the chattering indices and the excitation (the costly ones: FFTs, sliding
    integrals) are computed only if one of theirs is among them (the others always), each with the
    same values as without ``only``."""
    return compute_runs([sig], window, excitation_span, only)[0]


def compute_runs(
    sigs: list[RunSignals], window: tuple[float, float], excitation_span: float, only: Collection[str] | None = None
) -> list[dict[str, float | str]]:
    """``compute`` of each run, the same values; the chattering signals of runs of one window
    length and step are transformed together (``native``)."""
    chatter: dict[tuple[int, float], list[tuple[dict, list[np.ndarray], bool]]] = {}
    outs = [_compute(sig, window, excitation_span, only, chatter) for sig in sigs]
    for (_, dt), runs in chatter.items():
        for (out, _, closed), fractions in zip(runs, _fractions([rows for _, rows, _ in runs], dt), strict=True):
            out["speed_chattering_index"], out["speed_error_chattering_index"], *control = fractions
            if closed:
                out["control_chattering_index"] = control[0]
            out["chattering_index"] = out["control_chattering_index" if closed else "speed_chattering_index"]
    return outs


def _compute(
    sig: RunSignals, window: tuple[float, float], excitation_span: float, only: Collection[str] | None, chatter: dict
) -> dict[str, float | str]:
    """``compute`` but the chattering indices, left to the caller in ``chatter`` (``_chattering``)."""
    w = effective_window(window, sig.stop_time)
    m = window_index(sig.t, w)
    t = sig.t[m]
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    s = sig.series
    out: dict[str, float | str] = {
        "status": sig.status,
        "window_start": w[0],
        "window_end": w[1],
        "rms_speed_error": rms(s["x2_error"][m]),
    }
    if sig.has("theta1_error"):
        for k in ("theta1", "theta2"):
            out[f"final_{k}_error"] = float(s[f"{k}_error"][-1]) if len(sig.t) else math.nan
    if sig.closed_loop:
        out["rms_tracking_error"] = rms(s["e1"][m])
        out["mean_tracking_error"] = float(np.mean(s["e1"][m])) if len(t) else math.nan
    u = s["u"][m]
    out["max_abs_u"] = float(np.max(np.abs(u))) if len(u) else math.nan
    out["peak_abs_u"] = float(np.max(np.abs(s["u"]))) if len(s["u"]) else math.nan
    out["u_total_variation"] = total_variation_rate(u, duration)
    if only is None or not set(only).isdisjoint(CHATTERING_METRICS):
        _chattering(out, sig, m, t, u, chatter)
    if only is None or not set(only).isdisjoint(EXCITATION_METRICS):
        _excitation_metrics(out, sig, m, excitation_span, whole=only is None)
    if sig.has("x3_error"):
        out["rms_x3_error"] = rms(s["x3_error"][m])
    if sig.has("accel_error"):
        out["rms_accel_error"] = rms(s["accel_error"][m])
    if sig.system == HYDRO:
        out["max_abs_estimate"] = sig.extra["max_abs_estimate"]
    return out


def _chattering(out: dict, sig: RunSignals, m: slice | np.ndarray, t: np.ndarray, u: np.ndarray, chatter: dict) -> None:
    """The chattering signals of the window ``m`` (its times ``t``, its control ``u``) into
    ``chatter`` by (length, sampling step), their indices' places in ``out`` kept (NaN until
    ``compute_runs`` fills them)."""
    s = sig.series
    lib = native.library()
    if lib is not None:
        dt = native.median_step(lib, t)  # the window's sampling step
    else:
        dt = float(np.median(np.diff(t))) if len(t) > 1 else math.nan
    rows = [s["x2_hat"][m], s["x2_error"][m]] + ([u] if sig.closed_loop else [])
    control = ("control_chattering_index",) if sig.closed_loop else ()
    for key in ("speed_chattering_index", "speed_error_chattering_index", *control, "chattering_index"):
        out[key] = math.nan
    chatter.setdefault((len(t), dt), []).append((out, rows, sig.closed_loop))


def _excitation_metrics(out: dict, sig: RunSignals, m: slice | np.ndarray, span: float, whole: bool) -> None:
    """The excitation metrics over the window ``m``, from the window's samples (those its sliding
    windows need) when ``m`` is a slice; ``whole``: also the series at every sample, ``excitation``
    and ``excitation_ratio``, for the figure."""
    s = sig.series
    x2_hat, vartheta = s["x2_hat"], sig.truth["vartheta"]
    lam_min, lam_max = excitation(sig.t, x2_hat, vartheta, span, m if isinstance(m, slice) else slice(None))
    out["excitation_lambda_min"], out["excitation_ratio"] = _excitation_medians(lam_min[m], lam_max[m])
    if whole:  # the series of the excitation figure
        if isinstance(m, slice):
            lam_min, lam_max = excitation(sig.t, x2_hat, vartheta, span)
        s["excitation"] = lam_min
        with np.errstate(invalid="ignore", divide="ignore"):
            s["excitation_ratio"] = np.where(lam_max > 0, lam_min / lam_max, np.nan)


def _excitation_medians(lam_min: np.ndarray, lam_max: np.ndarray) -> tuple[float, float]:
    """(median of the finite λmin, median of the finite λmin/λmax at those samples), NaN for none."""
    lib = native.library()
    if lib is not None:
        return native.excitation_medians(lib, lam_min, lam_max)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(lam_max > 0, lam_min / lam_max, np.nan)
    sel = np.isfinite(lam_min)  # the window's samples with a full excitation window, in order
    ratio = ratio[sel]
    finite = np.isfinite(ratio)
    return (
        float(np.median(lam_min[sel])) if sel.any() else math.nan,
        float(np.median(ratio[finite])) if finite.any() else math.nan,
    )


RATIO_METRICS = ("rms_speed_error", "rms_x3_error", "rms_accel_error")


def add_baseline_ratios(metrics: dict, baseline: dict, baseline_name: str) -> None:
    """``<metric>_ratio``: this run's RMS error over the baseline run's (e.g. noisy / noise-free)."""
    metrics["baseline"] = baseline_name
    for key in RATIO_METRICS:
        if key in metrics and key in baseline:
            a, b = metrics[key], baseline[key]
            metrics[f"{key}_ratio"] = a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan
