"""The runs of a sweep: grid points × sampled points × seeds per arm, their ids and scenarios.

Sampled points come from ``scipy.stats.qmc`` (``lhs``: Latin hypercube, ``sobol``: scrambled
Sobol' points) or numpy's generator (``random``), seeded by the sample's ``seed``, mapped to
each name's distribution through its inverse CDF. A run's id is ``<arm>-<digest>-s<seed>``,
the digest a hash of the swept values: the same point keeps its id when other points are added
or the order changes, which ``--resume`` relies on.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.cosim.run.scenario import Scenario
from orchestrator.errors import UserError
from orchestrator.sweeps.definitions import Sample, Sweep
from orchestrator.sweeps.probe import ArmModel

if TYPE_CHECKING:
    from orchestrator.cosim.run.state import SavedState


@dataclass(frozen=True)
class Point:
    """One run of a sweep."""

    run: str  # the stable id
    arm: str
    seed: int
    values: dict[str, float]  # swept name -> value
    index: int  # position in the sweep's order
    from_state: SavedState | None = field(default=None, compare=False)  # the arm's (one object: pickled once a task)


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


def sampled_values(sample: Sample) -> list[dict[str, float]]:
    """The sample's points, each name's unit coordinate mapped through its distribution."""
    from scipy import stats

    u = np.clip(unit_sample(sample), 1e-12, 1 - 1e-12)  # normal's inverse CDF is infinite at 0 and 1
    columns = []
    for j, dist in enumerate(sample.distributions):
        if dist.kind == "uniform":
            columns.append(dist.a + (dist.b - dist.a) * u[:, j])
        elif dist.kind == "loguniform":
            columns.append(np.exp(math.log(dist.a) + (math.log(dist.b) - math.log(dist.a)) * u[:, j]))
        else:
            columns.append(stats.norm.ppf(u[:, j], loc=dist.a, scale=dist.b))
    return [{d.name: float(columns[j][i]) for j, d in enumerate(sample.distributions)} for i in range(sample.n)]


def run_id(arm: str, values: dict[str, float], seed: int) -> str:
    """``<arm>-<10 hex digits of the swept values>-s<seed>``."""
    canonical = json.dumps(sorted((k, repr(float(v))) for k, v in values.items()))
    return f"{arm}-{hashlib.sha1(canonical.encode()).hexdigest()[:10]}-s{seed}"


def expand(sweep: Sweep) -> list[Point]:
    """Every run of the sweep: per arm, grid × sample × seeds, in that order."""
    points: list[Point] = []
    for arm in sweep.arms.values():
        grid = [dict(zip(arm.grid, combo, strict=True)) for combo in itertools.product(*arm.grid.values())]
        sampled = sampled_values(arm.sample) if arm.sample else [{}]
        for g in grid:
            for extra in sampled:
                values = {**g, **extra}
                points += [
                    Point(run_id(arm.name, values, seed), arm.name, seed, values, len(points) + i, arm.from_state)
                    for i, seed in enumerate(sweep.seeds)
                ]
    seen: dict[str, Point] = {}
    for p in points:
        if p.run in seen:
            raise UserError(f"{sweep.path}: arms.{p.arm}: two runs have the same values and seed ({p.values})")
        seen[p.run] = p
    return points


def scenario_for(point: Point, model: ArmModel, scales: dict[str, list[str]]) -> Scenario:
    """The arm's scenario with the point's values and seed: what ``frictwin run`` would run with
    ``--seed SEED`` and ``--set`` for every swept and seed parameter. It shares with the arm's
    scenario what the point leaves as it is (the instances it sets nothing of, the connections,
    the text), so a task's runs pickle those once; nothing changes a scenario once it is made (a
    worker copies one before it points its FMU paths at the shipped files)."""
    base = model.scenario
    s = copy.copy(base)
    s.instances = dict(base.instances)

    def parameters(inst: str) -> dict:
        own = s.instances[inst]
        if own is base.instances[inst]:
            own = s.instances[inst] = copy.copy(own)
            own.parameters = dict(own.parameters)
        return own.parameters

    for name, value in point.values.items():
        if name in scales:
            for member in scales[name]:
                inst, _, var = member.partition(".")
                parameters(inst)[var] = model.base[member] * value
        else:
            inst, _, var = name.partition(".")
            parameters(inst)[var] = value
    s.seed = point.seed
    for inst, var in model.seed_parameters:
        parameters(inst)[var] = point.seed
    return s
