"""Every arm of a sweep checked against its models before anything runs.

Each arm's scenario is loaded with its fixed overrides and co-simulated for a few steps in
memory (a probe): that builds the real system, so a ``set`` the scenario does not have fails
here, and gives the variables of every instance, against which each swept name, scale member
and seed parameter is checked, and the metrics the studies' code computes for this kind of run
(closed loop or open, which observer), which are the sweep's metric columns. Errors name the
file, the arm and the name.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

from orchestrator.cosim.fmi import bounds
from orchestrator.cosim.fmi.variables import coerce, start_value
from orchestrator.cosim.run import scenario as sc
from orchestrator.cosim.run.master import run as run_master
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.status import RunStatus
from orchestrator.errors import UserError
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.studies import metrics as study_metrics
from orchestrator.studies.report import METRICS
from orchestrator.sweeps.definitions import Arm, Sweep

PROBE_STEPS = 10
SETTABLE = ("parameter", "input")
NOT_METRICS = {"status", "message", "window_start", "window_end"}


@dataclass(frozen=True)
class Variable:
    causality: str  # "connected input" for an input a connection sets
    kind: str  # "float", "int", ... (cosim.variables.FmiType.kind), "array"
    start: object  # the declared start value


@dataclass
class ArmModel:
    """What the probe learnt about one arm."""

    scenario: Scenario  # with the arm's set, stop_time and step applied
    variables: dict[str, dict[str, Variable]]  # instance -> variable name -> what it is
    metrics: list[str]  # the metrics the studies' code gives for this arm
    seed_parameters: list[tuple[str, str]]
    base: dict[str, float] = field(default_factory=dict)  # scale member -> its value before scaling


def check(sweep: Sweep) -> None:
    """Probe every arm (``sweep.probes``) and settle the metric columns (``sweep.metrics``);
    UserError names the file, the arm and the field."""
    try:
        for name, arm in sweep.arms.items():
            sweep.probes[name] = _probe(arm, sweep)
        sweep.metrics = _metrics(sweep)
    except UserError as exc:
        raise UserError(f"{sweep.path}: {exc}") from None


def _probe(arm: Arm, sweep: Sweep) -> ArmModel:
    where = f"arms.{arm.name}"
    try:
        s = sc.load(arm.scenario)
        sc.apply_overrides(s, stop_time=arm.stop_time, step=arm.step)
    except UserError as exc:
        raise UserError(f"{where}.scenario: {exc}") from None
    probe = copy.deepcopy(s)  # without the arm's set, checked below by name
    probe.stop_ns = probe.start_ns + min(PROBE_STEPS, s.n_steps) * s.step_ns
    memory = MemoryLog(f"<probe of {where}>")
    try:
        result = run_master(probe, [memory])
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    if result.status != RunStatus.COMPLETED:
        raise UserError(f"{where}: the arm's scenario does not run ({result.status}: {result.message})")
    system = memory.info.system
    connected = {c.target for c in s.connections}
    variables = {
        inst: {
            v.name: Variable(
                "connected input" if (inst, v.name) in connected else v.causality,
                v.fmi_type.kind if not v.dims else "array",
                start_value(v),
            )
            for v in slave.variables.values()
        }
        for inst, slave in system.slaves.items()
    }
    try:
        keys = study_metrics.compute(study_metrics.signals(memory.log(), arm.name), arm.window, arm.excitation_window)
    except UserError as exc:
        raise UserError(
            f"{where}: the study metrics need instances named plant, sensor, observer and source "
            f"(open loop) or reference and controller (closed loop): {exc}"
        ) from None
    for key, value in arm.sets.items():
        _settable(key, variables, f'{where}.set."{key}"', [value], s)
        _in_range(key, [value], system.slaves, f'{where}.set."{key}"')
        inst, _, var = key.partition(".")
        s.instances[inst].parameters[var] = value
    model = ArmModel(s, variables, [k for k in keys if k not in NOT_METRICS], _seed_parameters(sweep, variables, where))
    for name in arm.grid:
        for member in sweep.scales.get(name, [name]):
            _settable(member, variables, f'{where}: grid name "{name}"', arm.grid[name], s)
    for dist in arm.sample.distributions if arm.sample else []:
        for member in sweep.scales.get(dist.name, [dist.name]):
            _settable(member, variables, f'{where}: sampled name "{dist.name}"', None, s)
    for name in arm.names:
        for member in sweep.scales.get(name, []):
            model.base[member] = _base_value(member, s, variables)
            if not model.base[member]:  # 0 or NaN: a factor would change nothing
                raise UserError(
                    f'{where}: scale "{name}": {member} is {model.base[member]!r} in the arm, '
                    f"so a factor cannot change it (sweep the parameter itself)"
                )
    _check_ranges(arm, sweep, model, system.slaves, where)
    return model


def _check_ranges(arm: Arm, sweep: Sweep, model: ArmModel, slaves: dict, where: str) -> None:
    """Every value a run of the arm sets, within the range its model declares (as ``frictwin run
    --set`` checks it): each grid value, the smallest and largest sampled value, times the
    arm's value of each member of a scale."""
    from orchestrator.sweeps.sampling import sample_matrix

    columns = {}
    if arm.sample:
        matrix = sample_matrix(arm.sample)
        columns = {
            d.name: (float(matrix[:, j].min()), float(matrix[:, j].max()))
            for j, d in enumerate(arm.sample.distributions)
        }
    for name in arm.names:
        values, what = (arm.grid[name], "grid name") if name in arm.grid else (columns[name], "sampled name")
        for member in sweep.scales.get(name, [name]):
            factor = model.base.get(member, 1.0) if name in sweep.scales else 1.0
            _in_range(
                member,
                [factor * v for v in values],
                slaves,
                f'{where}: {what} "{name}"' + (f" ({member})" if member != name else ""),
            )


def _in_range(member: str, values: list[float], slaves: dict, where: str) -> None:
    """UserError naming the value and the range when one of ``values`` is outside what the
    model declares for the variable (or what its integer type holds, or its enumeration)."""
    inst, _, var = member.partition(".")
    slave = slaves[inst]
    variable = slave.variables[var]
    for value in values:
        bounds.check(slave, var, value, where)
        if variable.fmi_type.kind == "int":
            coerce(variable, value, where)


def _settable(name: str, variables: dict, where: str, values: list[float] | None, s: Scenario) -> str:
    """UserError unless ``name`` is a parameter or an unconnected input of an instance of the arm;
    an integer one takes only integer grid values (and cannot be sampled)."""
    inst, _, var = name.partition(".")
    if inst not in variables:
        raise UserError(f"{where}: the scenario has no instance {inst!r} (instances: {', '.join(variables)})")
    found = variables[inst].get(var)
    if found is None or found.causality not in SETTABLE:
        names = [n for n, v in variables[inst].items() if v.causality in SETTABLE]
        model = s.instances[inst].model or s.instances[inst].fmu
        raise UserError(
            f"{where}: {inst} ({model}) has no parameter or unconnected input {var!r} (it has: {', '.join(names)})"
        )
    if found.kind not in ("float", "int"):
        raise UserError(f"{where}: {name} is not a number (a {found.kind} variable); a sweep sets numbers")
    if found.kind == "int":
        if values is None:
            raise UserError(f"{where}: {name} is an integer parameter and cannot be sampled")
        bad = [v for v in values if not float(v).is_integer()]
        if bad:
            raise UserError(f"{where}: {name} is an integer parameter, got {bad[0]!r}")
    return found.kind


def _seed_parameters(sweep: Sweep, variables: dict, where: str) -> list[tuple[str, str]]:
    """The parameters a run's seed sets: the listed ones, or every parameter named ``seed``."""
    if sweep.seed_parameters is None:
        return [
            (inst, "seed")
            for inst, names in variables.items()
            if "seed" in names and names["seed"].causality == "parameter"
        ]
    out = []
    for name in sweep.seed_parameters:
        inst, _, var = name.partition(".")
        if inst not in variables or var not in variables[inst] or variables[inst][var].causality != "parameter":
            raise UserError(f"{where}: seed_parameters: the scenario has no parameter {name!r}")
        out.append((inst, var))
    return out


def _base_value(member: str, s: Scenario, variables: dict) -> float:
    """A scaled parameter's value in the arm: the scenario's, else the model's start value."""
    inst, _, var = member.partition(".")
    value = s.instances[inst].parameters.get(var, variables[inst][var].start)
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan


def _metrics(sweep: Sweep) -> list[str]:
    """The metric columns: the file's list (each must apply to some arm), else every metric that
    applies to some arm, in the studies' order."""
    found = list(dict.fromkeys(k for m in sweep.probes.values() for k in m.metrics))
    ordered = [k for k in METRICS if k in found] + [k for k in found if k not in METRICS]
    if sweep.metrics is None:
        return ordered
    for i, name in enumerate(sweep.metrics):
        if name not in found:
            raise UserError(f"metrics[{i}]: {name!r} is not a metric of any arm (metrics: {', '.join(ordered)})")
    return list(sweep.metrics)
