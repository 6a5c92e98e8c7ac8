"""The study metrics' C loops (``studies.native``, ``native/metrics.c``) give the bits of the
numpy code that runs without them, so a metric or a sweep row does not depend on whether the
machine that computed it had built the library: every function, and the metrics of real runs, with
the library and without it, compared bit for bit (NaN where NaN)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run as run_master
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.native import build
from orchestrator.paths import SCENARIO_DIR
from orchestrator.studies import metrics, native

SPAN = 1.2566370614359172


@pytest.fixture(scope="module")
def lib():
    build()
    library = native.library()
    if library is None:
        pytest.fail("libfrictwin_metrics is not loadable after frictwin build")
    return library


def without_native(f, monkeypatch):
    """f() computed by the numpy code."""
    with monkeypatch.context() as m:
        m.setattr(native, "library", lambda: None)
        return f()


def same(a, b) -> bool:
    """Equal bit for bit (any NaN equal to any NaN): floats, arrays, or (nested) tuples, lists and
    dicts of them."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray | float):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        nan = np.isnan(a)
        return (
            a.shape == b.shape
            and np.array_equal(nan, np.isnan(b))
            and np.array_equal(a[~nan].view(np.int64), b[~nan].view(np.int64))
        )
    return a == b


def _times() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    even = np.arange(0, 10_000_000_001, 1_000_000, dtype=np.int64) / 1e9
    return {
        "even": even,
        "offset": even + 3.0,
        "uneven": np.cumsum(rng.exponential(1e-3, 3000)),
        "repeated": np.repeat(np.arange(0.0, 2.0, 0.01), 3),
        "two": np.array([1.0, 1.5]),
    }


def _signals(t: np.ndarray) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(len(t))
    smooth = 2.0 * np.sin(5 * t) + 0.3 * np.sin(13 * t)
    spiky = smooth.copy()
    spiky[len(t) // 2] = np.nan
    huge = smooth * 1e160  # φφᵀ overflows: infinities and NaN through the eigenvalues
    return {
        "smooth": smooth,
        "noisy": smooth + 1e-3 * rng.standard_normal(len(t)),
        "zero": np.zeros(len(t)),
        "nan": spiky,
        "huge": huge,
    }


@pytest.mark.parametrize("times", list(_times()))
@pytest.mark.parametrize("signal", ["smooth", "noisy", "zero", "nan", "huge"])
@pytest.mark.parametrize("at", [None, (0.6, 1.0), (0.0, 0.1), (0.5, 0.5001), (0.9, 0.9)])
def test_the_excitation_is_the_numpy_codes(lib, monkeypatch, times, signal, at):
    t = _times()[times]
    x = _signals(t)[signal]
    part = slice(None) if at is None else slice(int(at[0] * len(t)), int(at[1] * len(t)))

    def f():
        with np.errstate(all="ignore"):
            return metrics.excitation(t, x, 50.0, SPAN, part)

    got = f()
    assert same(got, without_native(f, monkeypatch))
    if at == (0.6, 1.0) and signal in ("smooth", "noisy") and t[part][0] - t[0] > SPAN:  # numbers, not NaN
        assert np.isfinite(got[0][part]).all() and np.isfinite(got[1][part]).all()


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 1000, 1001, 5001])
@pytest.mark.parametrize("kind", ["random", "ties", "nan", "zeros", "all-nan"])
def test_the_excitation_medians_are_numpys(lib, monkeypatch, n, kind):
    rng = np.random.default_rng(n)
    lam_max = rng.uniform(0.5, 2.0, n)
    lam_min = {
        "random": rng.uniform(0, 0.5, n),
        "ties": np.round(rng.uniform(0, 0.5, n), 1),
        "nan": np.where(rng.uniform(size=n) < 0.3, np.nan, rng.uniform(0, 0.5, n)),
        "zeros": np.zeros(n),
        "all-nan": np.full(n, np.nan),
    }[kind]
    if kind == "zeros":
        lam_max[::2] = 0.0  # no ratio there
    got = metrics._excitation_medians(lam_min, lam_max)
    assert same(got, without_native(lambda: metrics._excitation_medians(lam_min, lam_max), monkeypatch))
    finite = lam_min[np.isfinite(lam_min)]
    assert same(got[0], float(np.median(finite)) if len(finite) else math.nan)


@pytest.mark.parametrize("name", list(_times()))
def test_the_median_step_is_numpys(lib, name):
    t = _times()[name]
    for part in (t, t[:-1], t[:3], t[:2]):  # even and odd counts of steps
        if len(part) > 1:
            assert same(native.median_step(lib, part), float(np.median(np.diff(part))))
    assert math.isnan(native.median_step(lib, t[:1]))


@pytest.mark.parametrize("n", [*range(1, 300), 1000, 1001, 5001, 8191, 8192, 8193, 10001, 100_000])
def test_the_sum_is_numpys_pairwise_sum(lib, n):
    """The library's copy of numpy's summation, on which the chattering indices' bits rest."""
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n)  # rounding in every addition
    assert same(native.pairwise_sum(lib, x), float(np.sum(x)))
    assert same(native.pairwise_sum(lib, x * x), float(np.sum(x * x)))


@pytest.mark.parametrize("n", [3, 4, 5, 64, 1000, 1001, 5001, 10001])
@pytest.mark.parametrize("rows", [(0,), (0, 1), (0, 1, 3), (2, 0, 1), (3, 0, 2, 1, 4), (1e-150, 1e150, 4), (2, 3)])
def test_the_chattering_indices_are_the_numpy_codes(lib, monkeypatch, n, rows):
    """Rows alone, paired and odd; a constant row and a non-finite one before, between and after the
    others (they take no transform); scales far apart (each row is scaled to unit norm first)."""
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(3)
    made = {
        0: np.sin(7 * t) + 1e-4 * rng.standard_normal(n),
        1: np.sign(np.sin(300 * t)),
        2: np.full(n, 2.0),
        3: np.where(t > t[n // 2], np.inf, t),
        4: rng.standard_normal(n),
    }
    xs = [made[r] if r in made else r * made[0] for r in rows]

    def f():
        with np.errstate(invalid="ignore"):
            return metrics.high_frequency_fractions(xs, 1e-3)

    got = f()
    assert same(got, without_native(f, monkeypatch))
    if n > 1000 and rows == (0, 1, 3):  # long enough for a spectrum with content
        assert math.isnan(got[2]) and 0 < got[0] < got[1] < 1
    if n > 1000 and rows == (2, 0, 1):
        assert got[0] == 0.0 and 0 < got[1] < got[2] < 1


@pytest.mark.parametrize("scenario", ["t1-sine-ii", "t1-square-sm", "t2-tracking-sm", "hydro-1-ii"])
def test_the_metrics_of_a_run_are_the_numpy_codes(lib, monkeypatch, scenario):
    """Every metric and series of the studies (``compute`` without ``only``: the excitation
    figure's series too), and the sweep's window-only way, on real runs."""
    s = sc.load(SCENARIO_DIR / f"{scenario}.toml")
    sc.apply_overrides(s, stop_time=6.0, sets=[], seed=2)
    memory = MemoryLog()
    run_master(s, [memory])

    def scored(only):
        sig = metrics.signals(memory.log(), scenario)
        return metrics.compute(sig, (2.0, math.inf), SPAN, only=only), sig.series

    for only in (None, ("chattering_index", "excitation_lambda_min", "excitation_ratio")):
        got = scored(only)
        assert same(got, without_native(lambda: scored(only), monkeypatch))  # noqa: B023 - called at once
        assert math.isfinite(got[0]["excitation_lambda_min"]) and math.isfinite(got[0]["chattering_index"])


@pytest.mark.parametrize("native_built", [True, False])
def test_the_metrics_of_runs_computed_together_are_each_ones_alone(lib, monkeypatch, native_built):
    """``compute_runs`` (a sweep's scoring group: the chattering transforms of runs of one window
    length made together) gives every run's ``compute`` bit for bit: open and closed loop (two and
    three chattering rows), windows of other lengths between them, a constant and a non-finite
    signal (they take no transform), one run alone."""
    sigs = []
    for scenario, stop, seed in [
        ("t1-sine-ii", 4.0, 1),
        ("t2-tracking-sm", 4.0, 2),
        ("t1-sine-ii", 3.0, 3),
        ("t1-sine-ii", 4.0, 4),
        ("t2-tracking-sm", 4.0, 5),
        ("t1-square-sm", 4.0, 6),
    ]:
        s = sc.load(SCENARIO_DIR / f"{scenario}.toml")
        sc.apply_overrides(s, stop_time=stop, sets=[], seed=seed)
        memory = MemoryLog()
        run_master(s, [memory])
        sigs.append(metrics.signals(memory.log(), scenario))
    sigs[3].series["x2_hat"] = np.full(len(sigs[3].t), 0.5)
    sigs[4].series["x2_error"] = np.where(sigs[4].t > 3.0, np.inf, sigs[4].series["x2_error"])
    only = (
        "rms_speed_error",
        "chattering_index",
        "speed_chattering_index",
        "speed_error_chattering_index",
        "control_chattering_index",
        "excitation_ratio",
    )

    def scored():
        with np.errstate(invalid="ignore"):
            return (
                metrics.compute_runs(sigs, (1.0, math.inf), SPAN, only=only),
                [metrics.compute(sig, (1.0, math.inf), SPAN, only=only) for sig in sigs],
            )

    together, alone = scored() if native_built else without_native(scored, monkeypatch)
    assert same(together, alone) and [list(a) for a in together] == [list(a) for a in alone]
    assert together[3]["speed_chattering_index"] == 0.0 and math.isnan(together[4]["speed_error_chattering_index"])
    assert all(0 < a["chattering_index"] < 1 for i, a in enumerate(together) if i != 3)
    assert together[0]["chattering_index"] != together[5]["chattering_index"]
