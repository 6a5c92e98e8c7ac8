"""The study metrics' inner loops in C (``native/metrics.c``, built by ``frictwin build``),
called from ``metrics`` and ``spectra``. Each gives the bits of the numpy code beside its call,
which runs when the library is not built (``library()`` is None), so a row or a metric does not
depend on which of the two computed it (``tests/studies/test_metrics_native.py`` compares them).
Arguments are contiguous float64 arrays (complex: interleaved).
"""

from __future__ import annotations

import ctypes
import math
from functools import cache

import numpy as np

from orchestrator.native import METRICS_LIBRARY, load

_VERSION = 2  # frictwin_metrics_version() of the sources this module speaks to
_P, _N, _D = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double


@cache
def library() -> ctypes.CDLL | None:
    """The loaded library, or None when it is not built (or is of another version)."""
    lib = load(METRICS_LIBRARY, _VERSION)
    if lib is None:
        return None
    lib.frictwin_excitation.argtypes = [_P, _P, _P, _N, _N, _N, _D, _P, _P, _P]
    lib.frictwin_excitation.restype = None
    lib.frictwin_excitation_medians.argtypes = [_P, _P, _N, _P, _P]
    lib.frictwin_excitation_medians.restype = None
    lib.frictwin_median_step.argtypes = [_P, _N, _P]
    lib.frictwin_median_step.restype = _D
    lib.frictwin_sum.argtypes = [_P, _N]
    lib.frictwin_sum.restype = _D
    lib.frictwin_chatter_pack.argtypes = [_P, _N, _N, _P, _P, _P, _P]
    lib.frictwin_chatter_pack.restype = _N
    lib.frictwin_chatter_fractions.argtypes = [_P, _N, _N, _N, _P, _P]
    lib.frictwin_chatter_fractions.restype = None
    return lib


def _c(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def excitation(
    lib: ctypes.CDLL, t: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, lo: int, first: int, stop: int, span: float
) -> tuple[np.ndarray, np.ndarray]:
    """(λmin, λmax) at the samples first … stop − 1 (``metrics.excitation``'s numpy lines);
    phi1, phi2: the samples lo … stop − 1."""
    t, phi1, phi2 = _c(t), _c(phi1), _c(phi2)
    cum, lam_min, lam_max = np.empty(3 * (stop - lo)), np.empty(stop - first), np.empty(stop - first)
    lib.frictwin_excitation(
        t.ctypes.data,
        phi1.ctypes.data,
        phi2.ctypes.data,
        lo,
        first,
        stop,
        span,
        cum.ctypes.data,
        lam_min.ctypes.data,
        lam_max.ctypes.data,
    )
    return lam_min, lam_max


def excitation_medians(lib: ctypes.CDLL, lam_min: np.ndarray, lam_max: np.ndarray) -> tuple[float, float]:
    """(median of the finite λmin, median of the finite λmin/λmax there), NaN for none."""
    lam_min, lam_max = _c(lam_min), _c(lam_max)
    scratch, out = np.empty(2 * len(lam_min)), np.empty(2)
    lib.frictwin_excitation_medians(
        lam_min.ctypes.data, lam_max.ctypes.data, len(lam_min), scratch.ctypes.data, out.ctypes.data
    )
    return float(out[0]), float(out[1])


def median_step(lib: ctypes.CDLL, t: np.ndarray) -> float:
    """np.median(np.diff(t)); NaN for fewer than 2 times."""
    if len(t) < 2:
        return math.nan
    t, scratch = _c(t), np.empty(len(t) - 1)  # kept alive for the call
    return lib.frictwin_median_step(t.ctypes.data, len(t), scratch.ctypes.data)


def pairwise_sum(lib: ctypes.CDLL, x: np.ndarray) -> float:
    """np.sum of a float64 array, by the library's copy of numpy's pairwise summation."""
    x = _c(x)
    return lib.frictwin_sum(x.ctypes.data, len(x))


#: complex rows transformed in one ``dft`` call: pocketfft transforms two at once in SIMD lanes, and
#: four with their Bluestein buffers stay in a core's L2 cache (docs/performance.md)
TRANSFORMS = 4


def chattering_fractions(
    lib: ctypes.CDLL, groups: list[list[np.ndarray]], window: np.ndarray, first_high: int, dft
) -> list[list[float]]:
    """``metrics.high_frequency_fractions`` of each group of rows, all of one length n: the fraction
    of each row's power at the bins from ``first_high``; NaN for a row with a value that is not
    finite, 0 for a constant one. A group's rows are paired among themselves (a pair per complex
    row), and ``dft`` (the transform of each row of a complex 2-D array) transforms the pairs of
    consecutive groups together, about ``TRANSFORMS`` at a time."""
    out: list[list[float]] = []
    chunk: list[list[np.ndarray]] = []
    for i, xs in enumerate(groups):
        chunk.append([_c(x) for x in xs])
        if i + 1 == len(groups) or sum((len(rows) + 1) // 2 for rows in chunk) >= TRANSFORMS:
            out += _fractions(lib, chunk, window, first_high, dft)
            chunk = []
    return out


def _fractions(
    lib: ctypes.CDLL, groups: list[list[np.ndarray]], window: np.ndarray, first_high: int, dft
) -> list[list[float]]:
    n = len(window)
    z = np.empty((sum((len(rows) + 1) // 2 for rows in groups), n), complex)
    scratch = np.empty(max(n, 2 * (n // 2 + 1)))
    packed = []  # a group's (row statuses, first pair, pairs)
    at = 0
    for rows in groups:
        status = np.empty(len(rows), dtype=np.int32)
        pairs = lib.frictwin_chatter_pack(
            (ctypes.c_void_p * len(rows))(*[r.ctypes.data for r in rows]),
            len(rows),
            n,
            window.ctypes.data,
            status.ctypes.data,
            z[at:].ctypes.data,
            scratch.ctypes.data,
        )
        packed.append((status, at, pairs))
        at += pairs
    spectra = dft(z[:at]) if at else z[:0]  # rows of n contiguous values each
    out = []
    for status, first, pairs in packed:
        live = int(np.count_nonzero(status == 0))
        fractions = np.empty(max(1, live))
        rows = (ctypes.c_void_p * max(1, pairs))(*[spectra[c].ctypes.data for c in range(first, first + pairs)])
        lib.frictwin_chatter_fractions(rows, live, n, first_high, scratch.ctypes.data, fractions.ctypes.data)
        found = iter(fractions[:live].tolist())
        out.append([next(found) if code == 0 else 0.0 if code == 1 else math.nan for code in status.tolist()])
    return out
