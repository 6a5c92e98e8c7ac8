"""The study metrics' inner loops in C (``cosim/native/metrics.c``, built by ``frictwin build``),
called from ``metrics`` and ``spectra``. Each gives the bits of the numpy code beside its call,
which runs when the library is not built (``library()`` is None), so a row or a metric does not
depend on which of the two computed it (``tests/test_metrics_native.py`` compares them).
Arguments are contiguous float64 arrays (complex: interleaved).
"""

from __future__ import annotations

import ctypes
import math
from functools import cache

import numpy as np

from orchestrator.cosim.guard import METRICS_LIBRARY, load

_VERSION = 1  # frictwin_metrics_version() of the sources this module speaks to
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
    lib.frictwin_unit.argtypes = [_P, _N, _P]
    lib.frictwin_unit.restype = _D
    lib.frictwin_pack.argtypes = [_P, _D, _P, _D, _N, _P]
    lib.frictwin_pack.restype = None
    lib.frictwin_pair_power.argtypes = [_P, _N, _P, _P]
    lib.frictwin_pair_power.restype = None
    return lib


def _c(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def excitation(lib: ctypes.CDLL, t: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, lo: int, first: int,
               stop: int, span: float) -> tuple[np.ndarray, np.ndarray]:
    """(λmin, λmax) at the samples first … stop − 1 (``metrics.excitation``'s numpy lines);
    phi1, phi2: the samples lo … stop − 1."""
    t, phi1, phi2 = _c(t), _c(phi1), _c(phi2)
    cum, lam_min, lam_max = np.empty(3 * (stop - lo)), np.empty(stop - first), np.empty(stop - first)
    lib.frictwin_excitation(t.ctypes.data, phi1.ctypes.data, phi2.ctypes.data, lo, first, stop, span,
                            cum.ctypes.data, lam_min.ctypes.data, lam_max.ctypes.data)
    return lam_min, lam_max


def excitation_medians(lib: ctypes.CDLL, lam_min: np.ndarray, lam_max: np.ndarray) -> tuple[float, float]:
    """(median of the finite λmin, median of the finite λmin/λmax there), NaN for none."""
    lam_min, lam_max = _c(lam_min), _c(lam_max)
    scratch, out = np.empty(2 * len(lam_min)), np.empty(2)
    lib.frictwin_excitation_medians(lam_min.ctypes.data, lam_max.ctypes.data, len(lam_min), scratch.ctypes.data,
                                    out.ctypes.data)
    return float(out[0]), float(out[1])


def median_step(lib: ctypes.CDLL, t: np.ndarray) -> float:
    """np.median(np.diff(t)); NaN for fewer than 2 times."""
    if len(t) < 2:
        return math.nan
    t, scratch = _c(t), np.empty(len(t) - 1)  # kept alive for the call
    return lib.frictwin_median_step(t.ctypes.data, len(t), scratch.ctypes.data)


def unit(lib: ctypes.CDLL, x: np.ndarray) -> tuple[np.ndarray, float]:
    """(x / max|x|, max|x|) of a finite row; (x, 0.0) for a row of zeros."""
    x = _c(x)
    out = np.empty(len(x))
    top = lib.frictwin_unit(x.ctypes.data, len(x), out.ctypes.data)
    return (out if top > 0 else x), top


def pack(lib: ctypes.CDLL, x: np.ndarray, sx: float, y: np.ndarray | None, sy: float) -> np.ndarray:
    """x / sx + i y / sy (y None: 0) as a complex array."""
    z = np.empty(len(x), complex)
    lib.frictwin_pack(x.ctypes.data, sx, None if y is None else y.ctypes.data, sy, len(x), z.ctypes.data)
    return z


def pair_power(lib: ctypes.CDLL, spectrum: np.ndarray, paired: bool) -> list[np.ndarray]:
    """|DFT|² at the bins 0 … n // 2 of the rows packed in a transform (``spectra``): two when
    ``paired``, else the one real row alone."""
    spectrum = np.ascontiguousarray(spectrum, dtype=complex)
    n = len(spectrum)
    half = n // 2 + 1
    px, py = np.empty(half), np.empty(half) if paired else None
    lib.frictwin_pair_power(spectrum.ctypes.data, n, px.ctypes.data, None if py is None else py.ctypes.data)
    return [px, py] if paired else [px]
