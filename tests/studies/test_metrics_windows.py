"""The shortcuts of the study metrics give the values of the plain computations they replace:
a window as a slice (``window_index``) selects what ``window_mask`` selects, and the sliding
excitation window's first samples (``_first_at_or_after``) are ``np.searchsorted``'s, and the
excitation of the window's samples only is that of every sample there."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.studies import metrics


def _times() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    even = np.arange(0, 10_000_000_001, 1_000_000, dtype=np.int64) / 1e9  # a run's 1 ms points
    uneven = np.cumsum(rng.exponential(1e-3, 3000))  # no mean step fits: the binary search
    repeated = np.repeat(np.arange(0.0, 2.0, 0.01), 3)  # equal times: the first of them
    return {
        "even": even,
        "offset": even + 3.0,
        "uneven": uneven,
        "repeated": repeated,
        "one": np.array([4.0]),
        "two": np.array([1.0, 1.5]),
    }


@pytest.mark.parametrize("name", list(_times()))
@pytest.mark.parametrize("span", [1.2566370614359172, 0.01, 0.0, 50.0])
def test_the_first_sample_of_each_sliding_window_is_searchsorteds(name, span):
    t = _times()[name]
    q = t - span - 1e-9
    assert np.array_equal(metrics._first_at_or_after(t, q), np.searchsorted(t, q))
    q = t - span + 1e-9  # query times on the samples themselves, a hair after
    assert np.array_equal(metrics._first_at_or_after(t, q), np.searchsorted(t, q))


@pytest.mark.parametrize("window", [(5.0, np.inf), (0.0, 3.0), (2.5, 2.5), (11.0, 12.0), (-1.0, 0.0)])
def test_a_window_slice_selects_what_the_mask_selects(window):
    t = _times()["even"]
    x = np.sin(t)
    index = metrics.window_index(t, window)
    assert isinstance(index, slice)
    assert np.array_equal(x[index], x[metrics.window_mask(t, window)])
    twice = np.concatenate([t, t])  # times out of order, the window's samples in two runs: the mask itself
    index, mask = metrics.window_index(twice, window), metrics.window_mask(twice, window)
    assert isinstance(index, slice) == (mask.sum() == 0) and np.array_equal(
        np.arange(len(twice))[index], np.flatnonzero(mask)
    )


@pytest.mark.parametrize("times", ["even", "offset", "uneven"])
@pytest.mark.parametrize(
    "at", [slice(2500, 10001), slice(0, 700), slice(1500, 1501), slice(9000, 9000), slice(1200, 1300)]
)
def test_the_excitation_of_some_samples_is_that_of_every_sample_there(times, at):
    """A sweep asks for the window's excitation only (``at``), summed from where the window of its
    first sample starts: NaN elsewhere, and there the values of every sample's to rounding, each
    the eigenvalues of the windowed Gram matrix by ``np.trapezoid``."""
    t = _times()[times]
    at = slice(*at.indices(len(t)))
    span, vartheta = 1.2566370614359172, 50.0
    x2 = 2.0 * np.sin(5 * t) + 0.3 * np.sin(13 * t)
    whole = metrics.excitation(t, x2, vartheta, span)
    part = metrics.excitation(t, x2, vartheta, span, at)
    outside = np.ones(len(t), dtype=bool)
    outside[at] = False
    scale = np.nanmax(whole[1])
    for w, p in zip(whole, part, strict=True):
        assert np.isnan(p[outside]).all() and np.array_equal(np.isnan(w[at]), np.isnan(p[at]))
        assert np.allclose(p[at], w[at], rtol=1e-12, atol=1e-13 * scale, equal_nan=True)
    phi = np.stack([x2, np.tanh(vartheta * x2)])
    for k in range(at.start, at.stop, max(1, (at.stop - at.start) // 5)):
        if t[k] - t[0] < span - 1e-9:
            assert np.isnan(part[0][k])
            continue
        sel = (t >= t[k] - span - 1e-9) & (t <= t[k])
        gram = np.array([[np.trapezoid(phi[i, sel] * phi[j, sel], t[sel]) for j in range(2)] for i in range(2)])
        lam = np.linalg.eigvalsh(gram / span)
        assert part[0][k] == pytest.approx(lam[0], rel=1e-9, abs=1e-12 * scale)
        assert part[1][k] == pytest.approx(lam[1], rel=1e-9)
