"""A sweep's sampled points: from ``scipy.stats.qmc`` (``lhs``: Latin hypercube, ``sobol``:
scrambled Sobol' points) or numpy's generator (``random``), seeded by the sample's ``seed``,
mapped to each name's distribution through its inverse CDF."""

from __future__ import annotations

import math
import warnings

import numpy as np

from orchestrator.sweeps.definitions import Sample


def unit_sample(sample: Sample) -> np.ndarray:
    """``sample.n`` points in the unit cube of ``len(distributions)`` dimensions, seeded."""
    from scipy.stats import qmc

    d = len(sample.distributions)
    if sample.method == "random":
        return np.random.default_rng(sample.seed).random((sample.n, d))
    if sample.method == "lhs":
        return qmc.LatinHypercube(d, rng=np.random.default_rng(sample.seed)).random(sample.n)
    with warnings.catch_warnings():  # Sobol' balance is best at powers of 2; other n are still valid points
        warnings.simplefilter("ignore", UserWarning)
        return qmc.Sobol(d, scramble=True, rng=np.random.default_rng(sample.seed)).random(sample.n)


def sample_matrix(sample: Sample) -> np.ndarray:
    """The sample's points as an (n, names) array, each name's unit coordinate mapped through
    its distribution."""
    from scipy import stats

    u = np.clip(unit_sample(sample), 1e-12, 1 - 1e-12)  # normal's inverse CDF is infinite at 0 and 1
    out = np.empty_like(u)
    for j, dist in enumerate(sample.distributions):
        if dist.kind == "uniform":
            out[:, j] = dist.a + (dist.b - dist.a) * u[:, j]
        elif dist.kind == "loguniform":
            out[:, j] = np.exp(math.log(dist.a) + (math.log(dist.b) - math.log(dist.a)) * u[:, j])
        else:
            out[:, j] = stats.norm.ppf(u[:, j], loc=dist.a, scale=dist.b)
    return out


def sampled_values(sample: Sample) -> list[dict[str, float]]:
    """The sample's points as dicts (``sample_matrix``)."""
    names = [d.name for d in sample.distributions]
    return [dict(zip(names, row, strict=True)) for row in sample_matrix(sample).tolist()]
