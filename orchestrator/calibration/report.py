"""What a calibration writes: ``calibration.json``, ``report.md`` and ``<name>-twin.toml``.

``calibration.json``: ``parameters`` {name: {value, stderr, relative_stderr, start, bounds}},
``initial`` (the initial states, fitted or taken from the data), ``fixed``, ``correlation``
({names, matrix}), ``rms_residual`` and ``residual_autocorrelation`` per output, ``condition``,
``undetermined`` {name: why}, ``nfev``, ``njev``, ``simulations``, ``status``, ``message``.
The twin is a scenario of the calibrated model driven by the data through input tables
(``table = `` the data file; one table per topic of an MCAP log), recording the measured
columns beside it: ``frictwin run`` reproduces the fitted simulation.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from orchestrator.calibration.data import Measured
from orchestrator.calibration.definition import Calibration
from orchestrator.calibration.fit import Fit
from orchestrator.cosim.timebase import NS
from orchestrator.paths import ROOT


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def result(cal: Calibration, fit: Fit, measured: Measured, model: str) -> dict:
    """The content of calibration.json."""
    n = len(cal.parameters)
    params = {}
    for i, p in enumerate(cal.parameters):
        value, se = float(fit.values[i]), float(fit.stderr[i])
        params[p.name] = {
            "value": value,
            "stderr": _finite(se),
            "relative_stderr": _finite(se / abs(value)) if value else None,
            "start": p.start,
            "bounds": [_finite(p.low), _finite(p.high)],
        }
    initial = {}
    for state, value in measured.initial.items():
        name = fit.initial_parameters.get(state)
        if name is not None:
            k = fit.names.index(name)
            initial[state] = {
                "value": float(fit.values[k]),
                "stderr": _finite(float(fit.stderr[k])),
                "estimated": True,
                "parameter": name,
            }
        else:
            initial[state] = {"value": value, "stderr": None, "estimated": False}
    corr = [[_finite(float(c)) for c in row] for row in fit.correlation]
    return {
        "name": cal.name,
        "calibration": str(cal.path),
        "model": model,
        "data": str(cal.data),
        "window": [measured.times_ns[0] / NS, measured.times_ns[-1] / NS],
        "step": cal.step,
        "samples": len(measured.times_ns),
        "parameters": params,
        "initial": initial,
        "fixed": cal.fixed,
        "correlation": {"names": fit.names, "matrix": corr},
        "rms_residual": fit.rms_residual,
        "residual_autocorrelation": fit.autocorrelation,
        "condition": _finite(fit.condition),
        "condition_limit": cal.condition_limit,
        "relative_stderr_limit": cal.relative_stderr_limit,
        "undetermined": fit.undetermined,
        "nfev": fit.nfev,
        "njev": fit.njev,
        "simulations": fit.simulations,
        "status": fit.status,
        "message": fit.message,
        "success": fit.status > 0,
        "wall_seconds": round(fit.wall_seconds, 3),
        "fitted": n,
    }


def write_json(path: Path, content: dict) -> Path:
    path.write_text(json.dumps(content, indent=1) + "\n")
    return path


def not_white(fit: Fit) -> list[str]:
    """Outputs whose residuals are far from white noise (lag-1 autocorrelation above 0.5)."""
    return [name for name, rho in fit.autocorrelation.items() if math.isfinite(rho) and rho > 0.5]


def warnings(fit: Fit) -> list[str]:
    """What the report and the command say about the data's information, one line each."""
    lines = [f"the data does not determine {name}: {why}" for name, why in fit.undetermined.items()]
    for name in not_white(fit):
        lines.append(
            f"the residuals of {name} are not white (lag-1 autocorrelation "
            f"{fit.autocorrelation[name]:.3f}): model error dominates the noise, so the standard errors "
            f"(which assume white residuals) understate the uncertainty"
        )
    return lines


def markdown(content: dict, units: dict[str, str], figure: str, twin: str, warned: list[str]) -> str:
    """report.md."""
    c = content
    lines = [
        f"# Calibration {c['name']}",
        "",
        f"Model `{c['model']}` fitted to `{c['data']}` over [{c['window'][0]:g}, {c['window'][1]:g}] s "
        f"({c['samples']} samples at {c['step']:g} s), from `{c['calibration']}`.",
        "",
        "| parameter | value | stderr | stderr / value | start | bounds |",
        "|---|---|---|---|---|---|",
    ]
    for name, p in c["parameters"].items():
        rel = f"{100 * p['relative_stderr']:.3g} %" if p["relative_stderr"] is not None else "—"
        lines.append(
            f"| {name} [{units.get(name, '')}] | {p['value']:.6g} | {_num(p['stderr'])} | {rel} | "
            f"{p['start']:g} | [{_num(p['bounds'][0])}, {_num(p['bounds'][1])}] |"
        )
    for state, s in c["initial"].items():
        how = f"fitted, ± {_num(s['stderr'])}" if s["estimated"] else "from the data's first sample"
        lines.append(f"| initial {state} [{units.get(state, '')}] | {s['value']:.6g} | {how} | | | |")
    lines += ["", "| output | RMS residual | lag-1 autocorrelation of the residuals |", "|---|---|---|"]
    for name, value in c["rms_residual"].items():
        lines.append(f"| {name} | {value:.3g} {units.get(name, '')} | {c['residual_autocorrelation'][name]:.3f} |")
    lines += [
        "",
        f"Condition of the column-scaled Jacobian: {_num(c['condition'])} (limit {c['condition_limit']:g}); "
        f"{c['simulations']} simulations ({c['nfev']} function and {c['njev']} Jacobian evaluations by "
        f"`least_squares`) in {c['wall_seconds']:.1f} s; status {c['status']}: {c['message']}",
        "",
    ]
    if c["fixed"]:
        lines += ["Fixed: " + ", ".join(f"{k} = {v:g}" for k, v in c["fixed"].items()), ""]
    lines += ["## What the data determines", ""]
    lines += [f"* **{w}**" for w in warned] or [
        f"Every parameter: standard errors within {100 * c['relative_stderr_limit']:g} % of the values, none at a "
        "bound, condition below the limit; residuals white."
    ]
    names = c["correlation"]["names"]
    lines += ["", "## Correlation", "", "| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for name, row in zip(names, c["correlation"]["matrix"], strict=True):
        lines.append(f"| {name} | " + " | ".join(_num(v, ".3f") for v in row) + " |")
    lines += [
        "",
        "## Fit",
        "",
        f"![measured and simulated outputs, residuals]({figure})",
        "",
        f"The calibrated twin: `frictwin run {twin}` (the model with these values, driven by the data).",
        "",
    ]
    return "\n".join(lines)


def _num(value, fmt: str = ".3g") -> str:
    return "—" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, fmt)


def _toml(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return (
            repr(value)
            if math.isfinite(value)
            else ("inf" if value > 0 else "-inf")
            if not math.isnan(value)
            else "nan"
        )
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return repr(value)


def _path(target: Path, directory: Path) -> str:
    """``target`` relative to ``directory`` when both are inside the repository, else absolute."""
    target, directory = Path(target).resolve(), Path(directory).resolve()
    if target.is_relative_to(ROOT) and directory.is_relative_to(ROOT):
        return os.path.relpath(target, directory)
    return str(target)


def twin_scenario(
    cal: Calibration, fit: Fit, measured: Measured, start_parameters: dict[str, str], directory: Path, is_log: bool
) -> str:
    """The TOML of the calibrated model driven by the data (paths relative to ``directory``)."""
    values = {**cal.fixed}
    values.update({start_parameters[s]: v for s, v in measured.initial.items()})
    values.update({name: float(v) for name, v in zip(fit.names, fit.values, strict=True)})
    data = _path(cal.data, directory)
    tables, connections = {}, []
    for column in list(cal.inputs.values()) + [o.column for o in cal.outputs]:
        topic = column.partition(".")[0] if is_log else ""
        tables.setdefault(f"data_{topic}" if is_log else "data", topic)
    for model_input, column in cal.inputs.items():
        topic, field = column.partition(".")[::2] if is_log else ("", column)
        connections.append(f"{'data_' + topic if is_log else 'data'}.{field} -> plant.{model_input}")
    start, stop = int(measured.times_ns[0]) / NS, int(measured.times_ns[-1]) / NS
    plant = {"model": cal.model} if cal.model else {"fmu": _path(cal.fmu, directory)}
    lines = [
        f"# The calibrated twin of {cal.name}: written by `frictwin calibrate {cal.path.name}`.",
        f"# {plant.get('model') or plant['fmu']} with the fitted parameters, driven by the measured inputs of",
        f"# {cal.data.name}; the data's tables are recorded beside it (measured against simulated).",
        f"name = {_toml(cal.name + '-twin')}",
        f"description = {_toml(f'Calibrated twin of {cal.name}, driven by {cal.data.name}')}",
        f"start_time = {start!r}",
        f"stop_time = {stop!r}",
        f"step = {cal.step!r}",
        f"fmi_version = {cal.fmi_version}",
        "connections = [" + ", ".join(_toml(c) for c in connections) + "]",
        "",
        "[instances.plant]",
    ]
    lines += [f"{k} = {_toml(v)}" for k, v in plant.items()]
    if cal.tolerance is not None:
        lines.append(f"tolerance = {cal.tolerance!r}")
    lines += [f"parameters = {_toml(values)}"]
    for name, topic in tables.items():
        lines += ["", f"[instances.{name}]", f"table = {_toml(data)}"]
        if is_log:
            lines.append(f"topic = {_toml('/' + topic)}")
    return "\n".join(lines) + "\n"
