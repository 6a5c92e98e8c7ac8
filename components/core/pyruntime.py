"""Python definitions of the runtime helpers, operation for operation as in fw_runtime.c.

math's functions call the same C library as the FMU binaries, so generated Python and
generated C give bit-identical results.
"""

from __future__ import annotations

import math

_MASK = 0xFFFFFFFFFFFFFFFF


def fw_sign(x: float) -> float:
    return float((x > 0.0) - (x < 0.0))


def fw_lncosh(x: float) -> float:
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - 0.6931471805599453


def fw_saturate(u: float, limit: float) -> float:
    if limit <= 0.0:
        return u
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return u


def fw_quantize(x: float, quantum: float) -> float:
    if quantum <= 0.0:
        return x
    return quantum * math.floor(x / quantum + 0.5)


def _splitmix(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def fw_gauss(seed: float, k: float) -> float:
    key = _splitmix(_splitmix(int(seed) & _MASK) ^ (int(k) & _MASK))
    u1 = float((_splitmix(key ^ 1) >> 11) + 1) * 1.1102230246251565e-16
    u2 = float(_splitmix(key ^ 2) >> 11) * 1.1102230246251565e-16
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(6.283185307179586 * u2)
