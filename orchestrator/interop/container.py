"""A whole scenario as one FMI 2.0 co-simulation FMU: an FMU container built with fmpy's
``container_fmu`` (a Rust runtime that instantiates the nested FMUs and steps them at the
scenario's step, then passes the connections' values one connection after the other, in the
order of the direct feedthrough: the container computes what our ``ordered`` coupling does).

The container's variables are named ``<instance>.<variable>``: every recorded output as an
output, every tunable parameter (and every parameter the scenario sets) as a parameter whose
start value is the scenario's, so a Simulink or OpenModelica user drops the closed loop in as
one block.
"""

from __future__ import annotations

import glob
import os
import shutil
import uuid
from pathlib import Path

import attrs

from orchestrator.cosim.run import units
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.files import alive
from orchestrator.interop.fmu_files import instance_fmu


def _number(value: float | int, integer: bool) -> str:
    return str(int(value)) if integer else repr(float(value))


def _causal_order(scenario: Scenario) -> list:
    """The connections in the order of the direct feedthrough (the runtime transfers them one by
    one in the given order after each step, so this order makes it match our ``ordered`` coupling)."""
    from orchestrator.cosim.run.system import SET, System

    system = System(scenario)
    try:
        return sorted(scenario.connections, key=lambda c: system.levels[(SET, *c.target)])
    finally:
        system.close()


def export_fmu(scenario: Scenario, out: Path) -> Path:
    """Write ``scenario`` as one FMI 2.0 co-simulation FMU (nested FMI 2.0 FMUs) at ``out``."""
    from fmpy.container_fmu import Configuration
    from fmpy.container_fmu.config import Connection

    for c in scenario.connections:
        if not c.plain:
            raise UserError(
                f"{scenario.label}: {c.where}: the FMU container passes values unchanged; "
                f"factor, offset, noise and quantum on a connection are not supported"
            )
    for name, inst in scenario.instances.items():
        if inst.step_ns is not None:
            raise UserError(
                f"{scenario.label}: instances.{name}.step: the FMU container steps every FMU at the "
                f"scenario's step; an instance of its own step is not supported (export-ssp keeps it)"
            )
    components, variables = _components(scenario)
    _check_units(scenario, components)
    container_vars, mappings = _container_variables(scenario, components, variables)
    connections = []
    for c in _causal_order(scenario):
        src = attrs.evolve(variables[c.source[0]][c.source[1]], type="Float64")  # the runtime's type names
        dst = attrs.evolve(variables[c.target[0]][c.target[1]], type="Float64")
        connections.append(Connection(components[c.source[0]], [src], components[c.target[0]], [dst]))
    config = Configuration(
        parallelDoStep=False,
        modelDescription=_model_description(scenario, container_vars, components),
        components=list(components.values()),
        connections=connections,
        variableMappings=mappings,
    )
    return _write(config, Path(out))


def _check_units(scenario: Scenario, components: dict) -> None:
    """What the run refuses (``cosim.run.units``), the container refuses: it converts nothing."""
    for c in scenario.connections:
        if scenario.check_units and c.units != "ignore":
            mds = {i: components[i].modelDescription for i in (c.source[0], c.target[0])}
            ends = [
                (units.variable_units(mds[i]).get(v, ""), units.fmu_definitions(mds[i]))
                for i, v in (c.source, c.target)
            ]
            try:
                units.check(c, *ends)
            except UserError as exc:
                raise UserError(f"{scenario.label}: {exc}") from None


def _components(scenario: Scenario) -> tuple[dict, dict]:
    """({instance: container component}, {instance: {name: model variable}}) of the nested FMUs;
    UserError for a parameter the scenario sets that an FMU does not have."""
    from fmpy.container_fmu.config import Component

    components, variables = {}, {}
    for name, inst in scenario.instances.items():
        path, md = instance_fmu(inst, 2)
        components[name] = Component(name=name, filename=path, modelDescription=md)
        variables[name] = {v.name: v for v in md.modelVariables}
        for key in inst.parameters:
            if key not in variables[name] or variables[name][key].causality != "parameter":
                raise UserError(
                    f"{scenario.label}: instances.{name}.parameters.{key}: {md.modelName} has no parameter {key!r}"
                )
    if len({c.filename.name for c in components.values()}) < len({c.filename for c in components.values()}):
        raise UserError(f"{scenario.label}: two different FMU files share a name; the container keeps one per name")
    return components, variables


def _container_variables(scenario: Scenario, components: dict, variables: dict) -> tuple[list, dict]:
    """The container's variables (time, the recorded outputs, the parameters it exposes) and
    what each maps to inside."""
    from fmpy.model_description import ModelVariable

    container_vars = [
        ModelVariable(
            name="time", type="Real", causality="independent", variability="continuous", description="Simulation time"
        )
    ]
    mappings = {}

    def expose(name: str, inner, **kw) -> None:
        kind = "Integer" if inner.type == "Enumeration" else inner.type  # the container runtime's type names
        outer = ModelVariable(
            name=f"{name}.{inner.name}",
            type=kind,
            variability=inner.variability,
            description=inner.description,
            unit=inner.unit,
            **kw,
        )
        container_vars.append(outer)
        mappings[outer] = [(components[name], inner)]

    recorded = scenario.record or {
        n: [v for v, mv in vs.items() if mv.causality == "output"] for n, vs in variables.items()
    }
    for name, names in recorded.items():
        for var in names:
            inner = variables.get(name, {}).get(var)
            if inner is None or inner.causality != "output":
                raise UserError(f"{scenario.label}: record.{name}: {var!r} is not an output of {name}")
            expose(name, inner, causality="output", initial="calculated")
    for name, inst in scenario.instances.items():
        for var, inner in variables[name].items():
            if inner.causality != "parameter" or (inner.variability != "tunable" and var not in inst.parameters):
                continue
            start = _number(inst.parameters.get(var, inner.start), inner.type in ("Integer", "Enumeration"))
            expose(name, inner, causality="parameter", initial="exact", start=start)
    return container_vars, mappings


def _model_description(scenario: Scenario, container_vars: list, components: dict):
    """The container's modelDescription: the scenario's experiment and step, its variables, the
    unit definitions they use."""
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, Unknown

    step = scenario.step_ns / NS
    units = {v.unit for v in container_vars}
    md = ModelDescription(
        fmiVersion="2.0",
        modelName=scenario.name,
        instantiationToken=f"{{{uuid.uuid4()}}}",
        description=f"frictwin scenario {scenario.name} as one co-simulation FMU"
        + (f": {scenario.description}" if scenario.description else ""),
        generationTool="frictwin export-fmu (fmpy container_fmu)",
        defaultExperiment=DefaultExperiment(
            startTime=repr(scenario.start_ns / NS), stopTime=repr(scenario.stop_ns / NS), stepSize=repr(step)
        ),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=step),
        modelVariables=container_vars,
        unitDefinitions=list(
            {
                u.name: u for c in components.values() for u in c.modelDescription.unitDefinitions if u.name in units
            }.values()
        ),
    )
    md.outputs = [Unknown(index=i + 1, variable=v) for i, v in enumerate(container_vars) if v.causality == "output"]
    md.initialUnknowns = list(md.outputs)
    return md


def _write(config, out: Path) -> Path:
    """The container FMU built beside ``out`` (``.<name>.<pid>.build/``, zipped into
    ``.<name>.<pid>.part``, renamed to ``out``), never in the temporary folder: what a failed
    export leaves is removed at once, what a killed one left by the next export to ``out``."""
    from fmpy.container_fmu.cli import create_container_fmu

    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    for stale in out.parent.glob(f".{glob.escape(out.name)}.*"):
        pid = stale.name[len(out.name) + 2 :].split(".")[0]
        if stale.suffix not in (".build", ".part") or not pid.isdigit() or alive(int(pid)):
            continue
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            stale.unlink(missing_ok=True)
    work = out.with_name(f".{out.name}.{os.getpid()}.build")
    part = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        work.mkdir()
        create_container_fmu(config, work, part)  # deletes and refills `work`
        os.replace(part, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        part.unlink(missing_ok=True)
    return out
