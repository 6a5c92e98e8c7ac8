"""The chattering indices' spectra (``studies.spectra``) against numpy's FFT of each row alone:
Bluestein's transform at awkward lengths, two real rows per complex transform, whatever their
scales, and the power fractions that the metrics take from them."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.studies import metrics, spectra

LENGTHS = [4, 5, 7, 64, 1000, 1001, 4999, 5000, 5001, 10001]


@pytest.mark.parametrize("n", LENGTHS)
def test_the_transform_is_numpys(n):
    rng = np.random.default_rng(n)
    z = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    got, want = spectra.dft(z), np.fft.fft(z)
    assert np.max(np.abs(got - want)) <= 1e-13 * np.linalg.norm(z) * np.sqrt(n)


@pytest.mark.parametrize("n", [7, 64, 5001])
def test_the_rows_of_an_array_transformed_together_are_each_ones_alone(n):
    """One call for the rows of a 2-D array (pocketfft's SIMD lanes), the bits of each row alone."""
    rng = np.random.default_rng(n)
    z = rng.standard_normal((5, n)) + 1j * rng.standard_normal((5, n))
    z[2] *= 1e-200
    together = spectra.dft(z)
    assert together.shape == z.shape
    for row, got in zip(z, together, strict=True):
        assert np.array_equal(got.view(np.float64), spectra.dft(row).view(np.float64))


@pytest.mark.parametrize("n", LENGTHS)
@pytest.mark.parametrize("scales", [(1.0,), (1.0, 1.0), (1e-150, 1e150, 3.0), (1.0, 0.0), (0.0, 2.0, 1e-9, 1e9)])
def test_each_rows_power_is_that_of_its_own_transform(n, scales):
    rng = np.random.default_rng(7)
    rows = [s * rng.standard_normal(n) for s in scales]
    got = spectra.power_spectra(rows)
    assert len(got) == len(rows)
    for row, p in zip(rows, got, strict=True):
        norm = np.linalg.norm(row / max(np.max(np.abs(row)), 1e-300)) * max(np.max(np.abs(row)), 1e-300)
        want = np.abs(np.fft.rfft(row / norm)) ** 2 if norm > 0 else np.zeros(n // 2 + 1)
        assert p.shape == want.shape
        assert np.max(np.abs(p - want)) <= 1e-13 * n


def test_a_small_smooth_signal_keeps_its_precision_beside_a_large_noisy_one():
    """Packed with a row a million times larger, a sine's tiny power above 50 Hz (the noise of its
    sensor) is what numpy gives for it alone, as it would not be without the scaling."""
    t = np.arange(5001) * 1e-3
    rng = np.random.default_rng(3)
    smooth = np.sin(2 * np.pi * 0.5 * t) + 1e-7 * rng.standard_normal(len(t))
    noisy = 1e6 * rng.standard_normal(len(t))
    alone = _fraction(smooth, 1e-3)
    assert 1e-16 < alone < 1e-12
    packed = metrics.high_frequency_fractions([noisy, smooth], 1e-3)
    assert packed[1] == pytest.approx(alone, rel=1e-6, abs=0)
    assert packed[0] == pytest.approx(_fraction(noisy, 1e-3), rel=1e-12, abs=0)


def test_a_signal_that_is_not_finite_has_no_index_and_leaves_the_others_theirs():
    x = np.sin(np.arange(1001) * 0.7)
    bad = x.copy()
    bad[10] = np.nan
    with np.errstate(invalid="ignore"):
        got = metrics.high_frequency_fractions([bad, x, np.full(1001, 4.0), x * np.inf], 1e-3)
    assert np.isnan(got[0]) and np.isnan(got[3]) and got[2] == 0.0
    assert got[1] == pytest.approx(_fraction(x, 1e-3), rel=1e-12, abs=0)


def _fraction(x: np.ndarray, dt: float, cutoff: float = 50.0) -> float:
    """The power above the cutoff over all of it, from numpy's two-sided transform of x alone."""
    y = (x - x.mean()) * np.hanning(len(x))
    power = np.abs(np.fft.fft(y)) ** 2
    return float(power[np.abs(np.fft.fftfreq(len(x), dt)) > cutoff].sum() / power.sum())
