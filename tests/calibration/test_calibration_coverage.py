"""Calibration on same-model data, 20 noise seeds: the estimates and their standard errors are honest.

Data: data/calibrations/pendulum-sines-data.toml (our Pendulum with the known theta1 = 5.317,
theta2 = 11.6403, vartheta = 330, the rig's sum of sines, the encoder's quantisation and noise of
variance 1e-10 rad²), 20 s at 1 ms, once per sensor seed. The fit is the shipped
pendulum-sines.toml (theta1, theta2, vartheta and the initial angle). Every fit recovers theta1,
theta2 within 1 % and vartheta within 5 %, and over the 20 seeds the ±2·stderr intervals hold the
truth at least 90 % of the time (95 % expected for a correct linearisation). One FMU instance
serves all 20 fits (reset per evaluation).
"""

from __future__ import annotations

import dataclasses

import pytest

from orchestrator.calibration import data, definition, fit, simulator
from orchestrator.cosim.run import scenario
from orchestrator.cosim.run.master import run
from orchestrator.logs.recorder import McapRecorder

TRUTH = {"theta1": 5.317, "theta2": 11.6403, "vartheta": 330.0}
SEEDS = range(101, 121)

pytestmark = pytest.mark.slow


def test_twenty_seeds_recover_the_truth_and_the_intervals_cover_it(tmp_path):
    cal = definition.load("pendulum-sines")
    sim = None
    inside, total, worst = 0, 0, {}
    try:
        for seed in SEEDS:
            log = tmp_path / f"seed-{seed}.mcap"
            s = scenario.load(cal.generate)
            scenario.apply_overrides(s, sets=[f"sensor.seed={seed}"])
            assert run(s, [McapRecorder(log)]).completed
            this = dataclasses.replace(cal, data=log)
            sim = sim or simulator.Simulator(this)
            result = fit.fit(this, data.read(this), sim)
            for name, truth in TRUTH.items():
                value, se = result.value(name), float(result.stderr[result.names.index(name)])
                error = abs(value - truth) / truth
                assert error < (0.05 if name == "vartheta" else 0.01), (seed, name, value)
                worst[name] = max(worst.get(name, 0.0), error)
                inside += abs(value - truth) <= 2 * se
                total += 1
        evaluations = sim.evaluations
    finally:
        if sim is not None:
            sim.close()
    coverage = inside / total
    print(
        f"coverage of ±2 stderr over {len(SEEDS)} seeds: {coverage:.3f} ({inside}/{total}); worst relative "
        f"errors {worst}; {evaluations} simulations on one instance"
    )
    assert coverage >= 0.9
