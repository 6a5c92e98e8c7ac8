"""``frictwin check FMU``: what a user runs first on an FMU someone sent them.

It reports what the FMU is (versions, tool, interfaces and capabilities, platforms, variables, the
schema's verdict, what frictwin does not support), then runs it alone for its default experiment,
once per interface, each run a ``frictwin run`` in a child process, so an FMU that crashes ends
only the child and the check says ``crashed: SIGSEGV in fmi2DoStep at t=1.5 s``. Exit 0 only if
every run ran.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

from orchestrator.cosim.fmi import cache as fmu_cache
from orchestrator.cosim.fmi import compile as fmu_compile
from orchestrator.cosim.fmi.model_description import Unvalidated, _located, describe, major
from orchestrator.cosim.slaves.loading import (
    CO_SIMULATION,
    INTERFACES,
    MODEL_EXCHANGE,
    SCHEDULED_EXECUTION,
    _slave_class,
    refuse_unsupported,
)
from orchestrator.cosim.timebase import NS, seconds_to_ns
from orchestrator.errors import UserError
from orchestrator.files import scratch

#: the most steps the default run takes (a longer default experiment gets a longer step)
MAX_STEPS = 100_000
DEFAULT_STEP_NS = 1_000_000
WIDTH = 21  # the report's label column
#: flags of an interface worth knowing before running it, in FMI's names (shown when true)
FLAGS = {
    CO_SIMULATION: (
        "canHandleVariableCommunicationStepSize",
        "canGetAndSetFMUstate",
        "canSerializeFMUstate",
        "canInterpolateInputs",
        "providesDirectionalDerivative",
        "providesAdjointDerivatives",
        "hasEventMode",
        "providesIntermediateUpdate",
        "mightReturnEarlyFromDoStep",
        "canReturnEarlyAfterIntermediateUpdate",
        "canRunAsynchronuously",
        "canBeInstantiatedOnlyOncePerProcess",
        "needsExecutionTool",
    ),
    MODEL_EXCHANGE: (
        "needsCompletedIntegratorStep",
        "completedIntegratorStepNotNeeded",
        "canGetAndSetFMUstate",
        "canSerializeFMUstate",
        "providesDirectionalDerivative",
        "providesAdjointDerivatives",
        "canBeInstantiatedOnlyOncePerProcess",
        "needsExecutionTool",
    ),
    SCHEDULED_EXECUTION: (
        "canGetAndSetFMUState",
        "canSerializeFMUState",
        "canBeInstantiatedOnlyOncePerProcess",
        "needsExecutionTool",
    ),
}
CAUSALITIES = ("parameter", "calculatedParameter", "structuralParameter", "input", "output", "local", "independent")
_FATAL = re.compile(r"frictwin: fatal: (SIG\w+)[^;]*? in instance '[^']*' \([^)]*\): (\w+)(?:[^;]*?t=([-\d.e+]+))?")


@dataclass
class Plan:
    start_ns: int
    stop_ns: int
    step_ns: int
    why: str  # where the times come from

    @property
    def steps(self) -> int:
        return (self.stop_ns - self.start_ns) // self.step_ns


def check(
    path: Path,
    stop_time: float | None = None,
    step: float | None = None,
    interface: str | None = None,
    validate: bool = True,
) -> int:
    """Print the report and one line per run; 0 if every run ran, 1 if one did not (UserError for
    a file that is no FMU or an option the FMU cannot take)."""
    path = Path(path)
    md = describe(path, "check", validate=False)
    problems = md.problems if isinstance(md, Unvalidated) else []
    md = md.md if isinstance(md, Unvalidated) else md
    has = [i for i in INTERFACES if _element(md, i) is not None]
    if interface is not None and interface not in has:
        raise UserError(
            f"--interface {interface}: {path} has no {interface} interface (it has {', '.join(has) or 'no interface'})"
        )
    try:
        plan: Plan | str = _plan(md, stop_time, step)
    except NotRunnable as exc:
        plan = str(exc)
    binary, runnable = _binary(path, md)
    unsupported = _unsupported(md, path, has)
    rows = _report(path, md, has, binary, runnable, problems, unsupported, plan)
    print("\n".join(f"{label:<{WIDTH}}{value}".rstrip() for label, value in rows), flush=True)
    lines = []
    for name in [interface] if interface else has:
        if not runnable:
            lines.append((False, f"not run: {binary}"))
        elif isinstance(plan, str):
            lines.append((False, f"not run: {plan}"))
        elif problems and validate:
            lines.append(
                (
                    False,
                    "not run: its modelDescription.xml fails the FMI schema (see above); --no-validate runs it anyway",
                )
            )
        else:
            lines.append(_run(path, md, name, plan, validate))
        print(f"{name}: {lines[-1][1]}", flush=True)
    if not has:
        print(f"not run: {(unsupported or ['it has no interface'])[0]}")
    return 0 if has and all(ok for ok, _ in lines) else 1


# -- what the FMU is --------------------------------------------------------------------------


def _report(
    path: Path,
    md,
    has: list[str],
    binary: str,
    runnable: bool,
    problems: list[str],
    unsupported: list[str],
    plan: Plan | str,
) -> list[tuple[str, str]]:
    rows = [
        ("FMU", str(path)),
        ("model", md.modelName + (f": {_short(md.description)}" if md.description else "")),
        ("FMI version", md.fmiVersion),
        ("generated by", ", ".join(x for x in (md.generationTool, md.generationDateAndTime) if x) or "(not said)"),
        ("instantiation token" if major(md) >= 3 else "GUID", md.guid or "(none)"),
    ]
    for name in has:
        element = _element(md, name)
        flags = [f for f in FLAGS[name] if getattr(element, f, False) is True]
        if name == CO_SIMULATION:
            flags += [
                f"{f}={getattr(element, f)}"
                for f in ("maxOutputDerivativeOrder", "fixedInternalStepSize")
                if getattr(element, f, None) not in (None, 0, "0")
            ]
        elif name == MODEL_EXCHANGE:
            flags += [
                f"{f}={getattr(md, f)}"
                for f in ("numberOfContinuousStates", "numberOfEventIndicators")
                if getattr(md, f, None)
            ]
        rows += _wrapped(name, f"{element.modelIdentifier}: " + (", ".join(flags) or "no optional capabilities"))
    with zipfile.ZipFile(path) as zf:
        names = [n for n in zf.namelist() if not n.endswith("/")]
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    sources = [n for n in names if n.startswith("sources/")]
    rows.append(("binaries", ", ".join(platforms) or "none"))
    rows += _wrapped(
        "this platform", binary if runnable else binary.replace(f"{path} has ", "", 1).replace(f"{path}: ", "", 1)
    )
    listed = sum(len(s.sourceFiles) for c in md.buildConfigurations for s in c.sourceFileSets)
    rows.append(
        (
            "sources",
            f"{len(sources)} files" + (f", {listed} listed to compile" if listed else ", none listed to compile")
            if sources
            else "none",
        )
    )
    rows += _variables(md)
    de = md.defaultExperiment
    if de is not None and any(getattr(de, a) is not None for a in ("startTime", "stopTime", "tolerance", "stepSize")):
        rows.append(
            (
                "default experiment",
                ", ".join(
                    f"{label} {value}"
                    for label, value in (
                        ("start", de.startTime),
                        ("stop", de.stopTime),
                        ("step", de.stepSize),
                        ("tolerance", de.tolerance),
                    )
                    if value is not None
                ),
            )
        )
    else:
        rows.append(("default experiment", "none"))
    more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
    rows += _wrapped("FMI schema", f"fails: {_located(path, problems[0])}{more}" if problems else "valid")
    for line in unsupported or ["nothing"]:
        rows += _wrapped("not supported", line)
    rows += _wrapped(
        "run",
        plan
        if isinstance(plan, str)
        else f"{_s(plan.start_ns)}..{_s(plan.stop_ns)} s at {_s(plan.step_ns)} s: {plan.steps:,} steps ({plan.why})",
    )
    return rows


def aliases(md) -> set[str]:
    """The FMI 3.0 ``<Alias>`` names, which fmpy lists as variables of their own."""
    return {a.name for v in md.modelVariables for a in getattr(v, "aliases", None) or () if a.name != v.name}


def _variables(md) -> list[tuple[str, str]]:
    counts: dict[str, dict[str, int]] = {}
    names = aliases(md)
    for v in md.modelVariables:
        if v.name in names:
            continue
        row = counts.setdefault(v.type, {})
        row[v.causality or "local"] = row.get(v.causality or "local", 0) + 1
    if not counts:
        return [("variables", "none")]
    columns = [c for c in CAUSALITIES if any(c in row for row in counts.values())]
    columns += sorted({c for row in counts.values() for c in row} - set(columns))
    width = max(len(t) for t in [*counts, "type"]) + 2
    rows = [("variables", f"{'type':<{width}}" + "  ".join([*columns, "total"]))]
    for vtype, row in counts.items():
        cells = [f"{row.get(c, 0):>{len(c)}}" for c in columns] + [f"{sum(row.values()):>5}"]
        rows.append(("", f"{vtype:<{width}}" + "  ".join(cells)))
    if names:
        rows += _wrapped("", f"and {_n(len(names), 'alias')} (FMI 3.0 <Alias>): {', '.join(sorted(names))}")
    return rows


def _binary(path: Path, md) -> tuple[str, bool]:
    """What this platform's binary is (in the FMU, compiled into the cache), and whether there is one."""
    import fmpy

    plat = fmu_compile.platform_dir(major(md))
    try:
        folder, release = fmu_cache.unpack(path)  # compiles it from the sources when it must (one line says so)
    except UserError as exc:
        return str(exc), False
    release()
    with zipfile.ZipFile(path) as zf:
        shipped = {n for n in zf.namelist() if n.startswith(f"binaries/{plat}/")}
    _, ids = fmu_compile.identifiers(folder)
    libs = [f"binaries/{plat}/{i}{fmpy.sharedLibraryExtension}" for i in ids]
    if not libs:
        return f"{plat}: {', '.join(sorted(shipped)) or 'no binary'} in the FMU", True
    if all(lib in shipped for lib in libs):
        return f"{plat}: {', '.join(libs)} in the FMU", True
    return f"{plat}: compiled from its sources into the FMU cache ({folder})", True


def _element(md, interface: str):
    """The modelDescription's element of an interface (None when the FMU has not got it)."""
    return {
        CO_SIMULATION: md.coSimulation,
        MODEL_EXCHANGE: md.modelExchange,
        SCHEDULED_EXECUTION: getattr(md, "scheduledExecution", None),
    }[interface]


def _unsupported(md, path: Path, has: list[str]) -> list[str]:
    """The lines in which frictwin refuses what it cannot run in this FMU."""
    lines = []
    try:
        refuse_unsupported(md, path, "check")
    except UserError as exc:
        lines.append(str(exc))
    for name in has:
        try:
            _slave_class(major(md), name, "check")
        except UserError as exc:
            lines.append(str(exc))
    return [line.removeprefix("check: ").replace(f"{path}: ", "") for line in lines]


# -- the run ----------------------------------------------------------------------------------


class NotRunnable(Exception):
    """The FMU's default experiment gives no run frictwin can make (the options may)."""


def _plan(md, stop_time: float | None, step: float | None) -> Plan:
    """The times of the run: the default experiment's (or the options'); a step not given is made
    to divide the run, and to take at most MAX_STEPS steps. UserError for options that do not fit,
    NotRunnable for a default experiment that does not."""
    de = md.defaultExperiment
    start, stop = _float(de and de.startTime, 0.0), _float(de and de.stopTime, None)
    why = (
        "the default experiment"
        if stop is not None and stop_time is None
        else "--stop-time"
        if stop_time is not None
        else "1 s: no default stop time"
    )
    try:
        start_ns = seconds_to_ns(start, "its default experiment's startTime")
        if stop_time is None:
            stop_ns = seconds_to_ns(start + 1.0 if stop is None else stop, "its default experiment's stopTime")
            if stop_ns <= start_ns:
                raise UserError(f"its default experiment stops at {stop:g} s, not after its start {start:g} s")
    except UserError as exc:
        raise NotRunnable(f"{exc}; --stop-time T runs it") from None
    if stop_time is not None:
        stop_ns = seconds_to_ns(stop_time, "--stop-time")
        if stop_ns <= start_ns:
            raise UserError(f"--stop-time: {stop_time:g} s is not after the start time {start:g} s")
    span = stop_ns - start_ns
    if step is not None:
        step_ns = seconds_to_ns(step, "--step")
        if step_ns <= 0 or span % step_ns:
            raise UserError(f"--step: {step:g} s must be positive and divide the run, {_s(start_ns)}..{_s(stop_ns)} s")
        return Plan(start_ns, stop_ns, step_ns, f"{why}; --step")
    default = _float(de and de.stepSize, 0.0)
    wanted = round(default * NS) if 0 < default < span / NS else DEFAULT_STEP_NS
    if wanted != round(default * NS):
        why += "; 1 ms: no default step" if default <= 0 else f"; 1 ms: the default step {default:g} s is the whole run"
    elif why != "the default experiment":
        why += "; the default experiment's step"
    n = max(1, min(-(-span // wanted), MAX_STEPS))
    n = next((m for m in range(n, MAX_STEPS + 1) if span % m == 0), None) or next(
        m for m in range(n, 0, -1) if span % m == 0
    )
    if span // n != wanted:
        why += f"; {_s(wanted)} s made {_s(span // n)} s: " + (
            f"at most {MAX_STEPS:,} steps" if -(-span // wanted) > MAX_STEPS else "a whole number of steps"
        )
    return Plan(start_ns, stop_ns, span // n, why)


def _run(path: Path, md, interface: str, plan: Plan, validate: bool) -> tuple[bool, str]:
    """Run the FMU alone through ``frictwin run`` in a child process; (ran, the outcome line)."""
    element = _element(md, interface)
    name = re.sub(r"\W", "_", element.modelIdentifier or "fmu")
    name = name if re.match(r"[A-Za-z_]", name) else f"_{name}"
    with scratch("check") as tmp:
        scenario, log = tmp / "check.toml", tmp / "check.mcap"
        scenario.write_text(
            f'name = "check"\nstart_time = {plan.start_ns / NS!r}\nstop_time = {plan.stop_ns / NS!r}\n'
            f"step = {plan.step_ns / NS!r}\n\n[instances.{name}]\nfmu = {_toml(str(path.resolve()))}\n"
            f'interface = "{interface}"\n' + ("" if validate else "validate = false\n")
        )
        command = [sys.executable, "-m", "orchestrator", "run", str(scenario), "-o", str(log)]
        if not fmu_cache.COMPILE:
            command.append("--no-compile")
        done = subprocess.run(command, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        errors = [
            line
            for line in done.stderr.splitlines()
            if line.startswith("frictwin: ") and not line.startswith("frictwin: note: ")
        ]
        if done.returncode < 0:
            return False, _crash(-done.returncode, done.stderr)
        if done.returncode == 130:
            raise KeyboardInterrupt
        if done.returncode != 0 or not log.exists():
            text = errors[0] if errors else (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
            text = re.sub(r"^frictwin: (error|run \w+): ", "", text).replace(f"{scenario}: ", "")
            text = re.sub(rf"^(instances\.{name}(\.\w+)?: )+", "", text).replace(f"{path.resolve()}: ", "")
            status = re.match(r"frictwin: run (\w+):", errors[0]) if errors else None
            return False, f"{status.group(1) if status else 'not run'}: {text}"
        return True, _ran(log, name, plan, aliases(md))


def _ran(log: Path, name: str, plan: Plan, skip: set[str]) -> str:
    """The outcome line of a run that reached its end (or that the FMU ended: terminated)."""
    import numpy as np

    from orchestrator.logs.reader import read_log

    run = read_log(log)
    result = run.result
    fields = run.topics[f"/{name}"].fields if f"/{name}" in run.topics else {}
    fields = {k: v for k, v in fields.items() if k not in skip}  # an alias is its variable's value again
    floats = {k: v for k, v in fields.items() if np.issubdtype(np.asarray(v).dtype, np.floating)}
    bad = [k for k, v in floats.items() if not np.isfinite(np.asarray(v, dtype=float)).all()]
    wall = float(result.get("wall_seconds", "nan"))
    end_ns = round(float(result.get("end_time", plan.stop_ns / NS)) * NS)
    steps = (end_ns - plan.start_ns) // plan.step_ns
    head = f"ran {_s(plan.start_ns)}..{_s(end_ns)} s in {steps:,} steps ({wall:.2f} s)"
    if result.get("status") == "terminated":
        head += f", where the FMU ended the run ({result.get('message', '')})"
    if not fields:
        return f"{head}; no outputs"
    if bad:
        return f"{head}; {len(bad)} of {len(fields)} outputs not finite: {', '.join(bad[:3])}"
    others = len(fields) - len(floats)
    if not others:
        return f"{head}; {_n(len(floats), 'output')} finite"
    return f"{head}; {_n(len(fields), 'output')}" + (f", the {_n(len(floats), 'float')} finite" if floats else "")


def _crash(signum: int, stderr: str) -> str:
    """``crashed: SIGSEGV in fmi2DoStep at t=1.5 s`` from the native guard's line (or the signal alone)."""
    found = _FATAL.search(stderr)
    if found:
        sig, call, t = found.groups()
        return f"crashed: {sig} in {call}" + (f" at t={t} s" if t else "")
    try:
        sig = signal.Signals(signum).name
    except ValueError:
        sig = f"signal {signum}"
    return (
        f"crashed: {sig} (the native guard, not built, would name the call; run 'frictwin build')"
        if "frictwin: fatal" not in stderr
        else f"crashed: {sig}"
    )


# -- formatting -------------------------------------------------------------------------------


def _s(ns: int) -> str:
    """Nanoseconds as seconds, as short as exact."""
    return f"{ns / NS:.9f}".rstrip("0").rstrip(".") if ns % NS else str(ns // NS)


def _n(n: int, noun: str) -> str:
    return f"{n:,} {noun}" if n == 1 else f"{n:,} {noun}{'es' if noun.endswith('s') else 's'}"


def _float(text, default: float) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def _short(text: str, n: int = 80) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 1] + "…"


def _toml(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _wrapped(label: str, text: str, width: int = 100) -> list[tuple[str, str]]:
    """A long value over several rows, broken at spaces."""
    rows = [""]
    for word in text.split(" "):
        if rows[-1] and len(rows[-1]) + len(word) >= width:
            rows.append("")
        rows[-1] += ("" if not rows[-1] else " ") + word
    return [(label if i == 0 else "", row) for i, row in enumerate(rows)]
