"""Power spectra of real signals of one length, two signals per complex transform.

Two real rows x, y share the transform Z of z = x + iy: X_k = (Z_k + conj Z_{n-k}) / 2 and
Y_k = (Z_k - conj Z_{n-k}) / 2i. Each row is scaled to unit norm first, so neither loses
precision to the other and the chattering indices, power fractions, do not depend on scale. A
length pocketfft has no fast passes for (an inclusive window at 1 ms has 1000 T + 1 samples) is
transformed by Bluestein's chirp convolution with the chirp kept per length, which numpy's own
recomputes at every call. ``studies.native`` does the same passes in C, with these bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np


def power_spectra(rows: Sequence[np.ndarray]) -> list[np.ndarray]:
    """|DFT|² at the bins 0 … n // 2 of each finite real row of length n, scaled to unit norm (its
    two-sided power sums to n); a row of zeros has zeros (it shares no transform)."""
    n = len(rows[0])
    half = n // 2 + 1
    units = [_unit(row) for row in rows]
    live = [i for i, u in enumerate(units) if u is not None]
    out = [np.zeros(half) if u is None else None for u in units]  # zeros for a row of zeros, the others below
    for pair in (live[i : i + 2] for i in range(0, len(live), 2)):
        z = np.empty(n, complex)
        z.real = units[pair[0]]
        z.imag = units[pair[1]] if len(pair) > 1 else 0.0
        spectrum = dft(z)
        if len(pair) == 1:  # a real row alone: its own spectrum
            out[pair[0]] = _power(spectrum[:half])
            continue
        mirror = np.empty(half, complex)  # conj Z_{n-k}, k = 0 … n // 2
        mirror[0] = spectrum[0]
        mirror[1:] = spectrum[: n - half : -1]
        np.conjugate(mirror, out=mirror)
        out[pair[0]], out[pair[1]] = _power(spectrum[:half] + mirror) / 4, _power(spectrum[:half] - mirror) / 4
    return out


def dft(z: np.ndarray) -> np.ndarray:
    """The discrete Fourier transform of a complex sequence, or of each row of a 2-D array, all in one
    call (numpy's sign and scale; a row's bits do not depend on the others)."""
    from scipy import fft  # scipy's plans are cached (numpy's are made at every call); imported when used

    n = z.shape[-1]
    if fft.next_fast_len(n) == n:
        return fft.fft(z, axis=-1)
    m, chirp, kernel = _bluestein(n)
    a = fft.fft(z * chirp, m, axis=-1, overwrite_x=True)
    a *= kernel
    out = fft.ifft(a, axis=-1, overwrite_x=True)[..., :n]
    out *= chirp
    return out


@cache
def _bluestein(n: int) -> tuple[int, np.ndarray, np.ndarray]:
    """(fast length m >= 2n - 1, chirp w_k = exp(-iπk²/n), spectrum of the conjugate chirp's
    circular kernel): X_j = w_j Σ_k (x_k w_k) conj(w_{j-k}), since 2jk = j² + k² - (j - k)²."""
    from scipy import fft

    m = fft.next_fast_len(2 * n - 1)
    k = np.arange(n, dtype=np.int64)
    chirp = np.exp(-1j * np.pi * ((k * k) % (2 * n)) / n)  # k² reduced exactly: the phase keeps its bits
    kernel = np.zeros(m, complex)
    kernel[:n] = chirp.conj()
    kernel[m - n + 1 :] = chirp[:0:-1].conj()
    kernel = fft.fft(kernel)
    for a in (chirp, kernel):
        a.flags.writeable = False
    return m, chirp, kernel


def _unit(x: np.ndarray) -> np.ndarray | None:
    """x over its norm (computed without overflow: over its largest |value| first, then over the
    square root of the sum of its squares, np.sum's); None for zeros."""
    top = float(np.max(np.abs(x)))
    if not top > 0:
        return None
    x = x / top
    return x / np.sqrt(np.sum(x * x))


def _power(z: np.ndarray) -> np.ndarray:
    return z.real * z.real + z.imag * z.imag
