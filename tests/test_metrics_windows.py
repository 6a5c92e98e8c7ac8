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
    return {"even": even, "offset": even + 3.0, "uneven": uneven, "repeated": repeated,
            "one": np.array([4.0]), "two": np.array([1.0, 1.5])}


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
    assert isinstance(index, slice) == (mask.sum() == 0) and np.array_equal(np.arange(len(twice))[index],
                                                                             np.flatnonzero(mask))


@pytest.mark.parametrize("at", [slice(4000, 10001), slice(0, 700), slice(1500, 1501), slice(9000, 9000)])
def test_the_excitation_of_some_samples_is_that_of_every_sample_there(at):
    """A sweep asks for the window's excitation only (``at``): the same bits there, NaN elsewhere."""
    t = _times()["even"]
    x2 = 2.0 * np.sin(5 * t) + 0.3 * np.sin(13 * t)
    whole = metrics.excitation(t, x2, 50.0, 1.2566370614359172)
    part = metrics.excitation(t, x2, 50.0, 1.2566370614359172, at)
    outside = np.ones(len(t), dtype=bool)
    outside[at] = False
    for w, p in zip(whole, part, strict=True):
        assert w[at].tobytes() == p[at].tobytes() and np.isnan(p[outside]).all()
