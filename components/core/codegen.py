"""Generate the equations of a component as C (for the FMU) and as Python (for the stepper).

Both come from one common-subexpression-eliminated form of the declaration and are printed
by printers that keep the same floating-point operations, so the two agree bit for bit.
The value array layout (value reference = index) and the internal slots are defined here.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from functools import cache, cached_property, partial

import sympy as sp

from components.core.declare import DEFAULT_TOLERANCE, Component, Variable
from components.core.fmi import VariableKind, VariableType
from components.core.functions import saturate
from components.core.printers import to_c, to_python

KINDS = {
    "input": VariableKind.INPUT,
    "output": VariableKind.OUTPUT,
    "local": VariableKind.LOCAL,
    "independent": VariableKind.TIME,
}


def _ref(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


@dataclass(frozen=True)
class Layout:
    """Where every value lives in the value array ``v``: the variables (index = value
    reference: the declared ones, then the derivatives and event indicators of Model Exchange),
    then the internal slots."""

    n_variables: int
    n_extrapolated: int

    @property
    def hprop(self) -> int:
        """Step size the integrator proposes for the next step."""
        return self.n_variables

    @property
    def tolerance(self) -> int:
        """Local error tolerance."""
        return self.n_variables + 1

    @property
    def have_prev(self) -> int:
        """1 once the extrapolated inputs have a previous sample."""
        return self.n_variables + 2

    @property
    def t_prev(self) -> int:
        """Time of that sample."""
        return self.n_variables + 3

    @property
    def init_given(self) -> int:
        """1 once an input the initial values depend on was set before initialisation ended."""
        return self.n_variables + 4

    @property
    def init_pending(self) -> int:
        """1 while the initial values wait for such an input (none was set in time)."""
        return self.n_variables + 5

    @property
    def extrap(self) -> int:
        """Pairs (previous sample, slope) per extrapolated input start here."""
        return self.n_variables + 6

    @property
    def n_values(self) -> int:
        return self.extrap + 2 * self.n_extrapolated


@dataclass
class Block:
    """Straight-line code: temporaries then assignments (target text, expression)."""

    temporaries: list[tuple[sp.Symbol, sp.Expr]]
    assignments: list[tuple[str, sp.Expr]]


class Generated:
    """Everything generated from one component declaration."""

    def __init__(self, component: Component) -> None:
        component.validate()
        self.c = component
        self.extrapolated = [v for v in component.inputs if v.extrapolate]
        self.states = component.continuous_states
        self._algebraic = self._resolve_algebraic()
        #: continuous models (``dopri5``) have a Model Exchange interface too
        self.model_exchange = component.integrator == "dopri5"
        self.derivative_variables, self.indicators = self._derived() if self.model_exchange else ([], [])
        #: every variable an importer sees: the declared ones, then the derived ones
        self.variables = component.variables + self.derivative_variables + [v for v, _ in self.indicators]
        self.layout = Layout(len(self.variables), len(self.extrapolated))
        self.max_tolerance = next((v for v in component.parameters if v.name == "max_tolerance"), None)

    # -- structure ---------------------------------------------------------------------

    def kind(self, var: Variable) -> VariableKind:
        if var.causality == "parameter":
            return VariableKind.FIXED if var in self.fixed_parameters else VariableKind.TUNABLE
        return KINDS[var.causality]

    @cached_property
    def fixed_parameters(self) -> list[Variable]:
        """Parameters that enter initial values: settable only before initialisation."""
        used: set[sp.Symbol] = set()
        for v in self.c.variables:
            if v.initial is not None:
                used |= self.expand(v.initial).free_symbols
        return [v for v in self.c.parameters if v.symbol in used]

    def expand(self, expr: sp.Expr) -> sp.Expr:
        """Expression in terms of parameters, inputs, states and time only."""
        return expr.xreplace(self._algebraic)

    def dependencies(self, var: Variable, at_init: bool = False) -> list[Variable]:
        """Inputs (and, at initialisation, parameters) a variable depends on directly."""
        expr = var.expr if var.expr is not None else var.symbol
        if var.text:  # a String output depends on its conditions and its String variables
            expr = sp.Tuple(*(cond for _, cond in var.text), *(x for x, _ in var.text if isinstance(x, sp.Symbol)))
        expr = self.expand(expr)
        if at_init:
            expr = expr.xreplace({s.symbol: self.expand(s.initial) for s in self.c.variables if s.is_state})
        symbols = expr.free_symbols
        wanted = ("input", "parameter") if at_init else ("input",)
        return [v for v in self.c.variables if v.causality in wanted and v.symbol in symbols]

    def _resolve_algebraic(self) -> dict[sp.Symbol, sp.Expr]:
        resolved: dict[sp.Symbol, sp.Expr] = {}
        pending = {v.symbol: v.expr for v in self.c.algebraic}
        while pending:
            progress = False
            for sym, expr in list(pending.items()):
                if not (expr.free_symbols & set(pending)):
                    resolved[sym] = expr.xreplace(resolved)
                    del pending[sym]
                    progress = True
            if not progress:
                names = sorted(self.c.of(s).name for s in pending)
                raise ValueError(f"{self.c.name}: algebraic loop among {names}")
        return resolved

    def _derived(self) -> tuple[list[Variable], list[tuple[Variable, sp.Expr]]]:
        """The Model Exchange variables: der(x) of every continuous state, and two event
        indicators per saturate(a, limit) in the derivatives (limit - a and a + limit, zero
        where the limit starts or stops acting; 1 when there is no limit)."""
        n = len(self.c.variables)
        ders = []
        for i, v in enumerate(self.states):
            unit = _per_second(v.unit)
            ders.append(
                Variable(f"der({v.name})", "local", unit, f"Time derivative of {v.name}", _ref(f"der_{v.name}"), n + i)
            )
        found: list[sp.Expr] = []
        for v in self.states:
            for node in sp.preorder_traversal(self.expand(v.derivative)):
                if isinstance(node, saturate) and node not in found:
                    found.append(node)
        indicators = []
        for k, node in enumerate(found):
            value, limit = node.args
            label = self.c.of(value).name if value in self.c._by_symbol else f"{k + 1}"
            unit = self.c.of(limit).unit if limit in self.c._by_symbol else ""
            for side, expr, text in (
                ("upper", limit - value, f"{limit} - {value}"),
                ("lower", value + limit, f"{value} + {limit}"),
            ):
                vr = n + len(ders) + len(indicators)
                var = Variable(
                    f"indicator_{label}_{side}",
                    "local",
                    unit,
                    f"Event indicator {text}: zero where {value} reaches the {side} limit (1 without a limit)",
                    _ref(f"indicator_{label}_{side}"),
                    vr,
                )
                indicators.append((var, sp.Piecewise((expr, limit > 0), (sp.Float(1.0), True))))
        return ders, indicators

    @cached_property
    def initial_inputs(self) -> list[Variable]:
        """Inputs the initial values depend on (the I&I observers' y)."""
        used: set[sp.Symbol] = set()
        for v in self.c.variables:
            if v.initial is not None:
                used |= self.expand(v.initial).free_symbols
        return [v for v in self.c.inputs if v.symbol in used]

    def depends_on(self, expr: sp.Expr, causalities: tuple[str, ...], states: bool = False) -> list[Variable]:
        """Variables of these causalities (and the continuous states) in an expression, in order."""
        symbols = self.expand(expr).free_symbols
        return [
            v
            for v in self.c.variables
            if v.symbol in symbols and (v.causality in causalities or (states and v.is_continuous_state))
        ]

    # -- symbol maps for each generated function -----------------------------------------

    def _base_map(self, time: sp.Expr) -> dict[sp.Symbol, sp.Expr]:
        mapping: dict[sp.Symbol, sp.Expr] = {self.c.time: time}
        for v in self.c.variables[1:]:
            mapping[v.symbol] = _ref(f"v[{v.vr}]")
        return mapping

    def _derivative_map(self) -> dict[sp.Symbol, sp.Expr]:
        mapping = self._base_map(_ref("t0") + _ref("s"))
        for i, v in enumerate(self.extrapolated):
            slope = _ref(f"v[{self.layout.extrap + 2 * i + 1}]")
            mapping[v.symbol] = _ref(f"v[{v.vr}]") + slope * _ref("s")
        for i, v in enumerate(self.states):
            mapping[v.symbol] = _ref(f"x[{i}]")
        return mapping

    # -- blocks ------------------------------------------------------------------------

    @staticmethod
    def _block(targets: list[str], exprs: list[sp.Expr], mapping: dict) -> Block:
        exprs = [sp.sympify(e).xreplace(mapping) for e in exprs]
        temps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("w", real=True))
        return Block(temps, list(zip(targets, reduced, strict=False)))

    @cached_property
    def derivatives(self) -> Block:
        exprs = [self.expand(v.derivative) for v in self.states]
        return self._block([f"dx[{i}]" for i in range(len(exprs))], exprs, self._derivative_map())

    @cached_property
    def indicator_block(self) -> Block:
        exprs = [self.expand(e) for _, e in self.indicators]
        return self._block([f"z[{i}]" for i in range(len(exprs))], exprs, self._derivative_map())

    @cached_property
    def outputs(self) -> Block:
        alg = self.c.algebraic
        return self._block(
            [f"v[{v.vr}]" for v in alg], [self._algebraic[v.symbol] for v in alg], self._base_map(_ref("t"))
        )

    @cached_property
    def initialize(self) -> Block:
        states = [v for v in self.c.variables if v.is_state]
        return self._block(
            [f"v[{v.vr}]" for v in states], [self.expand(v.initial) for v in states], self._base_map(_ref("t"))
        )

    @cached_property
    def update(self) -> Block:
        states = self.c.discrete_states
        block = self._block(
            [f"v[{v.vr}]" for v in states], [self.expand(v.update) for v in states], self._base_map(_ref("t"))
        )
        # simultaneous update: evaluate every new value before assigning any
        fresh = [(_ref(f"n{i}"), e) for i, (_, e) in enumerate(block.assignments)]
        return Block(
            block.temporaries + fresh, [(t, s) for (t, _), (s, _) in zip(block.assignments, fresh, strict=False)]
        )

    @cached_property
    def strings(self) -> list[Variable]:
        """String outputs, each a choice among literals and String parameters or inputs."""
        return [v for v in self.c.variables if v.text]

    def _text(self, var: Variable, c: bool) -> str:
        """A String output's value as a C or Python expression (``s[]`` / ``v[]`` hold strings)."""
        mapping = self._base_map(_ref("v[0]"))

        def value(item: str | sp.Symbol) -> str:
            if isinstance(item, str):
                return _c_string(item) if c else repr(item)
            return f"s[VR_{_c_id(self.c.of(item).name)}]" if c else f"v[{self.c.of(item).vr}]"

        *cases, (default, _) = var.text
        text = value(default)
        for item, cond in reversed(cases):
            cond = cond.xreplace(mapping)
            text = (
                f"({to_c(cond, self.c_names)} ? {value(item)} : {text})"
                if c
                else f"({value(item)} if {to_python(cond)} else {text})"
            )
        return text

    # -- text --------------------------------------------------------------------------

    @cached_property
    def token(self) -> str:
        """Instantiation token: a GUID that changes whenever the declaration changes."""
        text = "\n".join(
            [self.c.name, self.c.integrator, repr(DEFAULT_TOLERANCE)]
            + [
                sp.srepr(
                    (
                        v.name,
                        v.causality,
                        v.unit,
                        v.description,
                        v.type.value,
                        v.start,
                        v.min,
                        v.max,
                        v.items,
                        v.expr,
                        v.text,
                        v.derivative,
                        v.update,
                        v.initial,
                        v.extrapolate,
                    )
                )
                for v in self.c.variables
            ]
        )
        h = hashlib.sha256(text.encode()).hexdigest()
        return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"

    @cached_property
    def c_names(self) -> dict[str, str]:
        """The C spelling of each array element the equations use: ``v[3]`` -> ``v[VR_J]``."""
        names = {f"v[{i}]": f"v[{name}]" for name, i, _ in self._c_variables() + self._c_slots()}
        for i, v in enumerate(self.states):
            names[f"x[{i}]"], names[f"dx[{i}]"] = f"x[X_{_c_id(v.name)}]", f"dx[X_{_c_id(v.name)}]"
        return names

    def _c_variables(self) -> list[tuple[str, int, str]]:
        """(C name, index in v, comment) of every variable."""
        return [(f"VR_{_c_id(v.name)}", v.vr, "") for v in self.variables]

    def _c_slots(self) -> list[tuple[str, int, str]]:
        """(C name, index in v, comment) of every internal slot."""
        lay = self.layout
        rows = []
        for name in ("hprop", "tolerance", "have_prev", "t_prev", "init_given", "init_pending", "extrap"):
            doc = getattr(Layout, name).__doc__.rstrip(".")
            rows.append((f"SLOT_{name.upper()}", getattr(lay, name), doc[0].lower() + doc[1:]))
        for i, v in enumerate(self.extrapolated):
            rows += [
                (f"PREV_{_c_id(v.name)}", lay.extrap + 2 * i, f"{v.name}: previous sample"),
                (f"SLOPE_{_c_id(v.name)}", lay.extrap + 2 * i + 1, f"{v.name}: slope"),
            ]
        return rows

    def c_source(self) -> str:
        """model.c: the equations and the FwModel descriptor the runtime (fw_runtime.h) steps."""
        c = self.c
        enums = [
            _c_enum(
                "value references: the index of each variable in v[]",
                self._c_variables(),
                ("N_VARIABLES", len(self.variables)),
            ),
            _c_enum("internal slots, after the variables", self._c_slots(), ("N_VALUES", self.layout.n_values)),
        ]
        tables = ["static const FwVariable variables[N_VARIABLES] = {", *map(self._c_row, self.variables), "};"]
        if self.states:
            enums.append(
                _c_enum(
                    "continuous states: the index of each in x[] and dx[]",
                    [(f"X_{_c_id(v.name)}", i, "") for i, v in enumerate(self.states)],
                    ("N_STATES", len(self.states)),
                )
            )
            tables.append(f"static const unsigned states[N_STATES] = {{{_c_vrs(self.states)}}};")
        if self.extrapolated:
            tables.append(f"static const unsigned extrapolated[] = {{{_c_vrs(self.extrapolated)}}};")
        if self.initial_inputs:
            tables.append(f"static const unsigned initial_inputs[] = {{{_c_vrs(self.initial_inputs)}}};")
        starts = [
            f"    v[VR_{_c_id(v.name)}] = {float(v.start)!r};"
            for v in c.variables
            if v.start is not None and v.type.numeric
        ]
        texts = [f"    s[VR_{_c_id(v.name)}] = {self._text(v, c=True)};" for v in self.strings]
        function = partial(_c_function, names=self.c_names)
        return (
            "\n".join(
                [
                    f"/* {c.name}: generated by frictwin from its declaration. Do not edit. */",
                    '#include <math.h>\n#include "fw_runtime.h"\n',
                    *enums,
                    *tables,
                    "",
                    "static void start_values(double *v) {",
                    *(starts or ["    (void)v;"]),
                    "}",
                    "",
                    function("static void outputs(double *v, double t)", self.outputs, ["v", "t"]),
                    function(
                        "static void initialize(double *v, double t)",
                        self.initialize,
                        ["v", "t"],
                        tail="    outputs(v, t);",
                    ),
                    function(
                        "static void derivatives(const double *v, double t0, double s, const double *x, double *dx)",
                        self.derivatives,
                        ["v", "t0", "s", "x", "dx"],
                    ),
                    function("static void update(double *v, double t)", self.update, ["v", "t"]),
                    function(
                        "static void indicators(const double *v, double t0, double s, const double *x, double *z)",
                        self.indicator_block,
                        ["v", "t0", "s", "x", "z"],
                    ),
                    "static void texts(const double *v, const char **s) {",
                    *(texts or ["    (void)v;", "    (void)s;"]),
                    "}",
                    "",
                    "FW_HIDDEN const FwModel fw_model = {",
                    *(f"    .{key} = {value}," for key, value in self._c_descriptor().items()),
                    "};",
                ]
            )
            + "\n"
        )

    def _c_descriptor(self) -> dict[str, str]:
        c, states, extrapolated = self.c, self.states, self.extrapolated
        return {
            "name": f'"{c.name}"',
            "token": f'"{self.token}"',
            "n_variables": "N_VARIABLES",
            "n_declared": str(len(c.variables)),
            "n_values": "N_VALUES",
            "variables": "variables",
            "n_states": "N_STATES" if states else "0",
            "states": "states" if states else "NULL",
            "n_extrapolated": str(len(extrapolated)),
            "extrapolated": "extrapolated" if extrapolated else "NULL",
            "n_initial_inputs": str(len(self.initial_inputs)),
            "initial_inputs": "initial_inputs" if self.initial_inputs else "NULL",
            "integrator": f"FW_INTEGRATOR_{c.integrator.upper()}",
            "default_tolerance": repr(DEFAULT_TOLERANCE),
            "vr_max_tolerance": f"VR_{_c_id(self.max_tolerance.name)}" if self.max_tolerance else "-1",
            "model_exchange": "1" if self.model_exchange else "0",
            "n_indicators": str(len(self.indicators)),
            "slot_time": "VR_time",
            "slot_hprop": "SLOT_HPROP",
            "slot_tolerance": "SLOT_TOLERANCE",
            "slot_have_prev": "SLOT_HAVE_PREV",
            "slot_t_prev": "SLOT_T_PREV",
            "slot_init_given": "SLOT_INIT_GIVEN",
            "slot_init_pending": "SLOT_INIT_PENDING",
            "slot_extrap": "SLOT_EXTRAP",
            **{f: f for f in ("start_values", "initialize", "derivatives", "indicators", "outputs", "update", "texts")},
        }

    def _c_row(self, v: Variable) -> str:
        """The FwVariable of a variable: name, kind, type, range of what may be set, String start."""
        fields = [f'.name = "{v.name}"', f".kind = FW_KIND_{self.kind(v).name}", f".type = FW_TYPE_{v.type.name}"]
        if v.bounds:
            fields += [".bounded = 1", f".min = {_c_number(v.bounds[0])}", f".max = {_c_number(v.bounds[1])}"]
        if v.type is VariableType.STRING and v.start is not None:
            fields.append(f".text_start = {_c_string(v.start)}")
        return f"    [VR_{_c_id(v.name)}] = {{{', '.join(fields)}}},"

    def python_source(self) -> str:
        c = self.c
        starts = "\n".join(
            f"    v[{v.vr}] = {float(v.start) if v.type.numeric else v.start!r}"
            for v in c.variables
            if v.start is not None
        )
        texts = "\n".join(f"    v[{v.vr}] = {self._text(v, c=False)}" for v in self.strings)
        return (
            "\n".join(
                [
                    f'"""{c.name}: generated by frictwin. Do not edit."""',
                    "import math",
                    "from components.core.pyruntime import fw_gauss, fw_lncosh, fw_quantize, fw_saturate, fw_sign",
                    "",
                    f"def start_values(v):\n{starts or '    pass'}\n",
                    _py_function("def outputs(v, t):", self.outputs),
                    _py_function("def initialize(v, t):", self.initialize, tail="    outputs(v, t)"),
                    _py_function("def derivatives(v, t0, s, x, dx):", self.derivatives),
                    _py_function("def update(v, t):", self.update),
                    f"def texts(v):\n{texts or '    pass'}",
                ]
            )
            + "\n"
        )


def _per_second(unit: str) -> str:
    """The unit of a quantity's time derivative: rad -> rad/s, m/s -> m/s2, 1/s -> 1/s2."""
    if not unit:
        return "1/s"
    head, slash, tail = unit.partition("/")
    if not slash:
        return f"{unit}/s"
    for power, higher in (("s", "s2"), ("s2", "s3"), ("s3", "s4")):
        if tail == power or tail.endswith("." + power):
            return f"{head}/{tail[: -len(power)]}{higher}"
    return f"{head}/{tail}.s"


def _c_id(name: str) -> str:
    return re.sub(r"\W", "_", name)


def _c_number(x: float) -> str:
    return {math.inf: "INFINITY", -math.inf: "-INFINITY"}.get(x, repr(float(x)))


def _c_string(text: str) -> str:
    """A C string literal: printable ASCII as is, every other byte of the UTF-8 as an octal escape."""
    chars = [
        f"\\{c}" if c in '"\\' else c if " " <= c <= "~" and c != "?" else "".join(f"\\{b:03o}" for b in c.encode())
        for c in text
    ]
    return f'"{"".join(chars)}"'


def _c_vrs(variables: list[Variable]) -> str:
    return ", ".join(f"VR_{_c_id(v.name)}" for v in variables)


def _c_enum(comment: str, rows: list[tuple[str, int, str]], count: tuple[str, int]) -> str:
    """An enum of named indices (comments aligned), closed by the count."""
    width = max(len(f"{name} = {i},") for name, i, _ in rows)
    lines = [f"    {f'{name} = {i},':<{width}} /* {doc} */" if doc else f"    {name} = {i}," for name, i, doc in rows]
    return "\n".join([f"/* {comment} */", "enum {", *lines, f"    {count[0]} = {count[1]}", "};", ""])


def _c_function(signature: str, block: Block, args: list[str], names: dict[str, str], tail: str = "") -> str:
    body = [f"    const double {s} = {to_c(e, names)};" for s, e in block.temporaries]
    body += [f"    {names.get(target, target)} = {to_c(e, names)};" for target, e in block.assignments]
    used = "\n".join(body + [tail])
    voids = [f"    (void){a};" for a in args if not _uses(used, a)]
    return "\n".join([signature + " {"] + voids + body + ([tail] if tail else []) + ["}", ""])


def _py_function(signature: str, block: Block, tail: str = "") -> str:
    body = [f"    {s} = {to_python(e)}" for s, e in block.temporaries]
    body += [f"    {target} = {to_python(e)}" for target, e in block.assignments]
    body += [tail] if tail else []
    return "\n".join([signature] + (body or ["    pass"]) + [""])


def _uses(code: str, name: str) -> bool:
    return re.search(rf"\b{name}\b", code) is not None


@cache
def generate(component: Component) -> Generated:
    """The (cached) generated form of a component."""
    return Generated(component)
