"""The model code of our FMUs per 1 ms communication step: Dormand-Prince sub-steps, derivative
calls, step-size updates that need a ``pow``, and the time of ``doStep`` in C.

For each scenario, STOP seconds at 1 ms:

* counts: the scenario co-simulated with every instance's Python implementation (the same
  algorithm, operation for operation, as the FMU: ``components/core/stepper.py``), counting per
  instance the sub-steps (accepted and rejected), derivative calls and ``pow`` calls of the
  error control; each instance's inputs at every step are kept;
* time: each FMU (FMI 2.0) replays those inputs in C (``benchmarks/model_cost.c``, compiled
  here with ``cc``): ``fmi2SetReal`` of the inputs and ``fmi2DoStep`` per step, the fastest of
  REPEAT runs (``--fmus DIR``: the FMUs of another folder too, e.g. a copy of older ones).

    .venv/bin/python -m benchmarks.model_cost [--stop 10] [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from fmpy import extract, read_model_description

from components.core import stepper as stepper_module
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run
from orchestrator.paths import FMU_DIR, SCENARIO_DIR

SCENARIOS = ("t1-sine-ii", "t1-sine-sm-good-prior", "t2-tracking-ii", "hydro-1-ii", "hydro-1-sm")
H = 1e-3
HERE = Path(__file__).resolve().parent


class Counts:
    """What one instance's integrator did, and its inputs at every step."""

    def __init__(self) -> None:
        self.steps = self.derivatives = self.accepted = self.pows = self.pows_before = 0
        self.inputs: list[list[float]] = []


def counted(stop: float) -> dict[tuple[str, str], tuple[str, dict, list[str], Counts]]:
    """(scenario, instance) -> (model, parameters, input names, counts), from Python runs."""
    out: dict = {}
    original_init, original_next = stepper_module.Stepper.__init__, stepper_module._next_proposal
    current: list[Counts] = []
    captured: dict[str, tuple[list[str], Counts]] = {}

    def init(self, component, name="instance"):
        original_init(self, component, name)
        counts = Counts()
        derivatives, do_step = self._derivatives, self.do_step
        inputs = [v for v in component.variables if v.causality == "input"]
        vrs = [v.vr for v in inputs]

        def f(*args):
            counts.derivatives += 1
            return derivatives(*args)

        def step(t, h):
            counts.steps += 1
            counts.inputs.append([self.v[vr] for vr in vrs])
            current[:] = [counts]
            do_step(t, h)

        self._derivatives, self.do_step = f, step
        captured[name] = ([v.name for v in inputs], counts)

    def next_proposal(err, hh, hp, last):
        c = current[0]
        c.accepted += 1
        # pow is needed unless the clip or the comparison with 1 decides the factor (stepper.py);
        # before issue 11 it was computed for every err > 0
        c.pows += not (err <= stepper_module.ERR_FAC_MAX or (last and hh < hp and err <= stepper_module.ERR_FAC_ONE))
        c.pows_before += err > 0.0
        return original_next(err, hh, hp, last)

    stepper_module.Stepper.__init__, stepper_module._next_proposal = init, next_proposal
    try:
        for name in SCENARIOS:
            s = sc.load(SCENARIO_DIR / f"{name}.toml")
            sc.apply_overrides(s, stop_time=stop)
            for inst in s.instances.values():
                inst.implementation = "python"
            captured.clear()
            result = run(s, [])
            assert result.completed, result.message
            for iname, (inputs, counts) in captured.items():
                inst = s.instances[iname]
                out[(name, iname)] = (inst.model, dict(inst.parameters), inputs, counts)
    finally:
        stepper_module.Stepper.__init__, stepper_module._next_proposal = original_init, original_next
    return out


def compiled() -> Path:
    """model_cost.c compiled with the system's cc."""
    exe = Path(tempfile.mkdtemp(prefix="frictwin-model-cost-")) / "model_cost"
    subprocess.run(["cc", "-O2", "-o", str(exe), str(HERE / "model_cost.c"), "-ldl"], check=True)
    return exe


def timed(exe: Path, fmu: Path, parameters: dict, inputs: list[str], rows: list[list[float]], repeat: int) -> float:
    """Seconds per step of fmi2SetReal (the inputs) + fmi2DoStep in C, fastest of ``repeat``."""
    md = read_model_description(fmu)
    folder = Path(extract(fmu))
    ident = md.coSimulation.modelIdentifier
    variables = {v.name: v for v in md.modelVariables}
    lines = [
        f"{folder / 'binaries' / 'linux64' / (ident + '.so')} {ident} {md.guid} {(folder / 'resources').as_uri()}",
        f"params {len(parameters)}",
    ]
    for name, value in parameters.items():
        v = variables[name]
        kind = {"Real": "R", "Integer": "I", "Enumeration": "I", "Boolean": "B"}[v.type]
        lines.append(f"{kind} {v.valueReference} {float(value)!r}")
    lines.append(f"inputs {len(inputs)} " + " ".join(str(variables[n].valueReference) for n in inputs))
    lines.append(f"steps {len(rows)} {round(H * 1e9)} {repeat}")
    lines += [" ".join(repr(x) for x in row) for row in rows]
    done = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
    return float(done.stdout) / len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=10.0, help="simulated seconds per scenario (default 10)")
    parser.add_argument("--repeat", type=int, default=25, help="timed replays per FMU (default 25)")
    parser.add_argument(
        "--fmus",
        type=Path,
        action="append",
        default=[],
        help="time the FMUs of this folder (fmi2/<model>.fmu) too, e.g. a copy of older ones",
    )
    args = parser.parse_args()
    counts = counted(args.stop)
    exe = compiled()
    print(f"per 1 ms step, {args.stop:g} s of each scenario; time: set inputs + doStep in C, fastest of {args.repeat}")
    folders = [FMU_DIR, *args.fmus]
    print(
        f"{'scenario':22s} {'instance':10s} {'model':28s} {'sub-steps':>9s} {'rejected':>8s} {'f calls':>7s} "
        f"{'pow was':>7s} {'pow':>6s} " + " ".join(f"{'doStep ' + str(i):>9s}" for i in range(len(folders)))
    )
    total: dict[tuple[str, int], float] = defaultdict(float)
    for (scenario, iname), (model, params, inputs, c) in counts.items():
        if not c.derivatives:
            continue
        sub = (c.derivatives - c.steps) / 6 if c.derivatives > c.steps else 0.0
        rejected = sub - c.accepted
        costs = [math.inf] * len(folders)
        for _ in range(max(1, args.repeat // 5)):  # the folders in turn, 5 runs at a time: same conditions
            for i, folder in enumerate(folders):
                fmu = folder / "fmi2" / f"{model}.fmu"
                costs[i] = min(costs[i], timed(exe, fmu, params, inputs, c.inputs, min(5, args.repeat)))
        for i, cost in enumerate(costs):
            total[(scenario, i)] += cost
        print(
            f"{scenario:22s} {iname:10s} {model:28s} {sub / c.steps:9.3f} {rejected / c.steps:8.4f} "
            f"{c.derivatives / c.steps:7.2f} {(c.pows_before + rejected) / c.steps:7.3f} "
            f"{(c.pows + rejected) / c.steps:6.3f} " + " ".join(f"{x * 1e9:6.0f} ns" for x in costs)
        )
    for i, folder in enumerate(folders):
        print(f"doStep {i}: {folder}")
    for scenario in dict.fromkeys(s for s, _ in total):
        print(
            f"{scenario:22s} model code of its integrating FMUs per step: "
            + ", ".join(f"{total[(scenario, i)] * 1e9:.0f} ns ({i})" for i in range(len(folders)))
        )


if __name__ == "__main__":
    sys.exit(main())
