"""Reference tables of every component, generated from the declarations.

``python -m components.core.docs [FILE]`` rewrites the part of FILE (default docs/fmus.md)
between the markers; a test checks that docs/fmus.md is current.
"""

from __future__ import annotations

import sys
from pathlib import Path

from components import all_components
from components.core.codegen import generate
from components.core.declare import Component, Variable
from components.core.fmi import INT32_MAX, INT32_MIN, VariableType

BEGIN = "<!-- BEGIN GENERATED FMU TABLES (python -m components.core.docs) -->"
END = "<!-- END GENERATED FMU TABLES -->"
TARGET = Path(__file__).resolve().parents[2] / "docs" / "fmus.md"  # the page that holds the tables
ORDER = {"input": 0, "output": 1, "parameter": 2, "local": 3}
STEPPING = {
    "dopri5": "continuous states integrated inside each step by error-controlled Dormand-Prince 5(4)",
    "euler": "discrete-time: one explicit Euler step per communication step",
    "none": "static: outputs are functions of the current inputs and time",
}


def _start(v: Variable) -> str:
    if v.start is None:
        return ""
    if v.type is VariableType.STRING:
        return f'"{v.start}"'
    if v.type is VariableType.BOOLEAN:
        return str(v.start).lower()
    if v.type is VariableType.ENUMERATION:
        return f"{v.start} (`{v.items[v.start][0]}`)"
    return str(v.start) if v.integer else f"{v.start:g}"


def _values(v: Variable) -> str:
    """The type and range of what may be set, unless a Real without bounds."""
    if v.type is VariableType.ENUMERATION:
        return "<br>".join(f"{i} `{name}`: {text}" for i, (name, text) in enumerate(v.items))
    if v.type is VariableType.INTEGER and (v.min, v.max) == (INT32_MIN, INT32_MAX):
        return "Integer (32 bits)"
    bounds = [f"≥ {v.min:g}" if v.min is not None else "", f"≤ {v.max:g}" if v.max is not None else ""]
    text = ", ".join(b for b in bounds if b)
    return text if v.type is VariableType.REAL else f"{v.type} {text}".strip()


def table(component: Component) -> str:
    gen = generate(component)
    extrapolated = [v.name for v in gen.extrapolated]
    interfaces = "Co-Simulation and Model Exchange" if gen.model_exchange else "Co-Simulation"
    lines = [
        f"### `{component.name}`",
        "",
        f"{component.description}. "
        f"{STEPPING[component.integrator][0].upper()}{STEPPING[component.integrator][1:]}"
        + (f"; `{'`, `'.join(extrapolated)}` extrapolated linearly within a step" if extrapolated else "")
        + f". {interfaces}.",
        "",
        "| variable | causality | unit | start | values | description |",
        "|---|---|---|---|---|---|",
    ]
    derived = gen.derivative_variables + [v for v, _ in gen.indicators]
    rows = sorted((v for v in component.variables + derived if v.causality in ORDER), key=lambda v: ORDER[v.causality])
    for v in rows:
        causality = v.causality
        if causality == "parameter":
            causality += " (fixed)" if v in gen.fixed_parameters else " (tunable)"
        elif causality == "output":
            deps = gen.dependencies(v)
            causality += f" ← {', '.join(d.name for d in deps)}" if deps else ""
        lines.append(f"| `{v.name}` | {causality} | {v.unit or '–'} | {_start(v)} | {_values(v)} | {v.description} |")
    return "\n".join(lines)


def tables() -> str:
    intro = (
        'Generated from the declarations in `components/`. "output ← u" marks direct '
        "feedthrough (the model structure in modelDescription.xml); fixed parameters can only be "
        'set before initialisation ends. "values" gives the type unless Real and the range '
        "(min/max in modelDescription.xml) or the items of an Enumeration: the FMUs and the Python "
        "stepper refuse to set anything else."
    )
    return "\n\n".join([intro] + [table(c) for c in all_components().values()])


def update_tables(path: Path) -> bool:
    """Rewrite the generated section; True if the file changed."""
    text = path.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{path}: no generated-tables markers ({BEGIN} ... {END})")
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    new = f"{head}{BEGIN}\n{tables()}\n{END}{tail}"
    if new != text:
        path.write_text(new)
    return new != text


if __name__ == "__main__":
    try:
        print("updated" if update_tables(Path(sys.argv[1]) if sys.argv[1:] else TARGET) else "up to date")
    except (OSError, ValueError) as error:
        print(error, file=sys.stderr)
        sys.exit(2)
