"""The runs of a sweep: grid points × sampled points × seeds per arm, their ids and scenarios.

Sampled points come from ``sampling``. A run's id is ``<arm>-<digest>-s<seed>``,
the digest the SHA-1 of the swept values: the same point keeps its id when other points are added
or the order changes, which ``--resume`` relies on. The points are made as they are asked for.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.cosim.run.scenario import Scenario
from orchestrator.errors import UserError
from orchestrator.sweeps.definitions import Sweep, runs
from orchestrator.sweeps.probe import ArmModel
from orchestrator.sweeps.sampling import sample_matrix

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


def run_id(arm: str, values: dict[str, float], seed: int) -> str:
    """``<arm>-<the SHA-1 of the swept values, 40 hex digits>-s<seed>``."""
    return f"{arm}-{_digest([(k, json.dumps(k), json.dumps(repr(float(v)))) for k, v in values.items()])}-s{seed}"


def _digest(pairs: list[tuple[str, str, str]]) -> str:
    """The SHA-1 of the values' canonical text, the JSON of their (name, repr) pairs sorted by
    name, from (name, name in JSON, repr in JSON) triples."""
    text = "[" + ", ".join(f"[{k}, {v}]" for _, k, v in sorted(pairs)) + "]"
    return hashlib.sha1(text.encode()).hexdigest()


def count(sweep: Sweep) -> int:
    """How many runs the sweep has (from its axes, without making them)."""
    return sum(runs(arm, sweep.seeds) for arm in sweep.arms.values())


def points(sweep: Sweep) -> Iterator[Point]:
    """Every run of the sweep, made as they are asked for: per arm, grid x sample x seeds, in
    that order (a point's values and digest once for its seeds)."""
    index = 0
    for arm in sweep.arms.values():
        names = list(arm.grid)
        axes = [[(float(v), json.dumps(repr(float(v)))) for v in arm.grid[n]] for n in names]
        keys = [(n, json.dumps(n)) for n in names]
        sampled = [d.name for d in arm.sample.distributions] if arm.sample else []
        matrix = sample_matrix(arm.sample) if arm.sample else np.empty((1, 0))
        skeys = [(n, json.dumps(n)) for n in sampled]
        for combo in itertools.product(*axes):
            grid_pairs = [(n, k, text) for (n, k), (_, text) in zip(keys, combo, strict=True)]
            grid_values = dict(zip(names, (v for v, _ in combo), strict=True))
            for row in matrix:
                extra = row.tolist()
                values = {**grid_values, **dict(zip(sampled, extra, strict=True))}
                digest = _digest(
                    grid_pairs + [(n, k, json.dumps(repr(v))) for (n, k), v in zip(skeys, extra, strict=True)]
                )
                for seed in sweep.seeds:
                    yield Point(f"{arm.name}-{digest}-s{seed}", arm.name, seed, values, index, arm.from_state)
                    index += 1


def expand(sweep: Sweep) -> list[Point]:
    """Every run of the sweep as a list (``points``; tests and benchmarks)."""
    return list(points(sweep))


def check_distinct(sweep: Sweep) -> None:
    """UserError when two sampled points of an arm coincide (a narrow range of few floats): two
    runs with the same values and seed. Grid points are distinct, as their axes' values are."""
    for arm in sweep.arms.values():
        if arm.sample and arm.sample.n > 1:
            matrix = sample_matrix(arm.sample)
            unique, first = np.unique(matrix, axis=0, return_index=True)
            if len(unique) < len(matrix):
                i = int(np.setdiff1d(np.arange(len(matrix)), first)[0])
                values = dict(zip([d.name for d in arm.sample.distributions], matrix[i].tolist(), strict=True))
                raise UserError(f"{sweep.path}: arms.{arm.name}: two runs have the same values and seed ({values})")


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
