"""The one declaration of a component: variables and equations as sympy expressions.

A model module builds a :class:`Component` and binds it to ``COMPONENT``; the Python stepper,
the generated C, the modelDescription and the docs/fmus.md tables are derived from it, and this
module imports none of them. Variables are Real unless declared Integer (32 bits), Boolean or
String; a parameter with ``items`` is an Enumeration; ``min``/``max`` bound what an importer may
set. Integer outputs are integer-valued expressions, Boolean outputs relations, String outputs
literals or String parameters and inputs chosen by conditions (:data:`Text`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import sympy as sp

from components.core.fmi import INT32_MAX, INT32_MIN, VariableType

Causality = Literal["parameter", "input", "output", "local", "independent"]
Integrator = Literal["none", "dopri5", "euler"]
TypeName = Literal["Real", "Integer", "Boolean", "String", "Enumeration"]
#: a String output: a literal, a String parameter or input, or cases (value, condition)
Text = str | sp.Symbol | list[tuple[str | sp.Symbol, sp.Basic | bool]]

#: Communication step every component is designed for (the paper's 1 ms sampling).
DEFAULT_STEP = 1e-3
#: Local error tolerance of the error-controlled integrator when the importer gives none.
DEFAULT_TOLERANCE = 1e-10
#: Start of ``max_tolerance``, the loosest tolerance an importer may impose: a looser one (OMSimulator's
#: 1e-4) integrates at this bound, so by default every importer gets the trajectory of our default.
MAX_TOLERANCE = DEFAULT_TOLERANCE


@dataclass
class Variable:
    """One model variable. ``vr`` is its value reference and its index in the value array.

    ``min``/``max`` bound what an importer may set (parameters and inputs; Integer outputs are
    checked against them too): as declared for Real, the 32-bit range unless narrowed for
    Integer, the item values for Enumeration, none for Boolean and String.
    """

    name: str
    causality: Causality
    unit: str
    description: str
    symbol: sp.Symbol
    vr: int
    type: VariableType = VariableType.REAL
    start: float | int | str | None = None  # literal start of parameters and inputs
    min: float | int | None = None
    max: float | int | None = None
    items: tuple[tuple[str, str], ...] = ()  # Enumeration: (name, description) of the values 0, 1, ...
    expr: sp.Expr | None = None  # defining expression of numeric outputs and locals
    text: tuple[tuple[str | sp.Symbol, sp.Basic], ...] = ()  # String output: (value, condition), first true wins
    derivative: sp.Expr | None = None  # continuous state: time derivative
    update: sp.Expr | None = None  # discrete state: value after each step
    initial: sp.Expr | None = None  # state: value at initialisation
    extrapolate: bool = False  # input: extrapolated linearly inside a step

    @property
    def integer(self) -> bool:
        """Integer or Enumeration: an FMI integer value."""
        return self.type in (VariableType.INTEGER, VariableType.ENUMERATION)

    @property
    def bounds(self) -> tuple[float, float] | None:
        """[low, high] of what an importer may set (Boolean: [0, 1]); None if unbounded."""
        if self.type is VariableType.BOOLEAN:
            return (0.0, 1.0)
        if self.min is None and self.max is None:
            return None
        return (-math.inf if self.min is None else self.min, math.inf if self.max is None else self.max)

    @property
    def is_state(self) -> bool:
        return self.initial is not None

    @property
    def is_continuous_state(self) -> bool:
        return self.derivative is not None

    @property
    def is_discrete_state(self) -> bool:
        return self.update is not None


@dataclass(eq=False)
class Component:
    """A steppable component declared once.

    ``integrator`` says how continuous states advance over a communication step:
    ``dopri5`` (error-controlled Dormand-Prince 5(4), the plants and I&I observers) or
    ``euler`` (one explicit step per communication step: a discrete-time implementation,
    as run at the sample rate on the real hardware; the sliding-mode observers).
    """

    name: str
    description: str
    integrator: Integrator = "none"
    stop_time: float = 10.0
    variables: list[Variable] = field(default_factory=list)
    notes: str = ""
    _by_symbol: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.time = sp.Symbol("time", real=True)
        self._add("time", "independent", "s", "Simulation time", self.time)

    # -- declaration API ---------------------------------------------------------------

    def parameter(
        self,
        name: str,
        start: float | str,
        unit: str,
        description: str,
        type: TypeName = "Real",
        min: float | None = None,
        max: float | None = None,
        items: Mapping[str, str] | None = None,
    ) -> sp.Symbol:
        """Declare a parameter with its default value, optionally bounded by ``min``/``max``.
        ``items`` (name: description, values 0, 1, ...) makes it an Enumeration; its start may
        be given by name."""
        if items is not None:
            type, names = "Enumeration", list(items)
            if isinstance(start, str) and start not in names:
                raise ValueError(f"{self.name}.{name}: start {start!r} is not one of {names}")
            start = names.index(start) if isinstance(start, str) else start
        return self._add(
            name,
            "parameter",
            unit,
            description,
            type=VariableType(type),
            start=start,
            min=min,
            max=max,
            items=tuple((items or {}).items()),
        )

    def input(
        self,
        name: str,
        unit: str,
        description: str,
        start: float | str | None = None,
        extrapolate: bool = False,
        type: TypeName = "Real",
        min: float | None = None,
        max: float | None = None,
    ) -> sp.Symbol:
        """Declare an input. ``extrapolate`` marks a sampled measurement that is
        extrapolated linearly from its last two samples inside a step. ``start`` defaults to
        zero (false, the empty string)."""
        return self._add(
            name,
            "input",
            unit,
            description,
            type=VariableType(type),
            start=start,
            min=min,
            max=max,
            extrapolate=extrapolate,
        )

    def state(
        self, name: str, initial: sp.Expr | float, unit: str, description: str, output: bool = False
    ) -> sp.Symbol:
        """Declare a state (continuous with :meth:`der`, or discrete with :meth:`next`)."""
        return self._add(name, "output" if output else "local", unit, description, initial=sp.sympify(initial))

    def output(
        self, name: str, expr: sp.Expr | Text, unit: str, description: str, type: TypeName = "Real"
    ) -> sp.Symbol:
        """Declare an output computed from states, inputs, parameters and time: a Real or
        Integer expression (floor, sign, Piecewise of integers), a relation for a Boolean, a
        :data:`Text` for a String."""
        kind = VariableType(type)
        if kind is VariableType.STRING:
            return self._add(
                name, "output", unit, description, type=kind, text=_text_cases(expr, f"{self.name}.{name}")
            )
        expr = sp.sympify(expr)
        if kind is VariableType.BOOLEAN:
            if not isinstance(expr, sp.logic.boolalg.Boolean):
                raise ValueError(f"{self.name}.{name}: a Boolean output needs a relation, got {expr}")
            expr = sp.Piecewise((1, expr), (0, True))
        return self._add(name, "output", unit, description, type=kind, expr=expr)

    def local(self, name: str, expr: sp.Expr, unit: str, description: str) -> sp.Symbol:
        """Declare a named intermediate quantity, visible to importers as a local."""
        return self._add(name, "local", unit, description, expr=sp.sympify(expr))

    def der(self, state: sp.Symbol, expr: sp.Expr) -> None:
        """Set the time derivative of a continuous state."""
        self._state(state).derivative = sp.sympify(expr)

    def next(self, state: sp.Symbol, expr: sp.Expr) -> None:
        """Set the value a discrete state takes at the end of every step."""
        self._state(state).update = sp.sympify(expr)

    # -- queries -----------------------------------------------------------------------

    def by_causality(self, *causalities: str) -> list[Variable]:
        return [v for v in self.variables if v.causality in causalities]

    @property
    def parameters(self) -> list[Variable]:
        return self.by_causality("parameter")

    @property
    def inputs(self) -> list[Variable]:
        return self.by_causality("input")

    @property
    def outputs(self) -> list[Variable]:
        return self.by_causality("output")

    @property
    def continuous_states(self) -> list[Variable]:
        return [v for v in self.variables if v.is_continuous_state]

    @property
    def discrete_states(self) -> list[Variable]:
        return [v for v in self.variables if v.is_discrete_state]

    @property
    def algebraic(self) -> list[Variable]:
        """Outputs and locals defined by an expression, in declaration order."""
        return [v for v in self.variables if v.expr is not None]

    def variable(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"{self.name} has no variable {name!r}")

    def of(self, symbol: sp.Symbol) -> Variable:
        return self._by_symbol[symbol]

    def validate(self) -> None:
        """Complete the declaration with the runtime's parameters (``max_tolerance`` of a
        ``dopri5`` component, declared last), then check it is consistent; ValueError if not."""
        if self.integrator == "dopri5" and not any(v.name == "max_tolerance" for v in self.variables):
            self.parameter(
                "max_tolerance",
                MAX_TOLERANCE,
                "",
                "Bound on the integration tolerance: the importer's tolerance applies when tighter",
                min=1e-15,
                max=1.0,
            )
        for v in self.variables:
            if v.is_state and (v.derivative is None) == (v.update is None):
                raise ValueError(f"{self.name}.{v.name}: a state needs exactly one of der() or next()")
        if self.continuous_states and self.integrator == "none":
            raise ValueError(f"{self.name}: continuous states need an integrator")
        numeric = {v.symbol for v in self.variables if v.type.numeric}
        texts = {v.symbol for v in self.variables if v.type is VariableType.STRING and v.start is not None}
        for v in self.variables:
            conditions = [cond for _, cond in v.text]
            for e in (v.expr, v.derivative, v.update, v.initial, *conditions):
                if e is not None and not e.free_symbols <= numeric:
                    extra = sorted(str(s) for s in e.free_symbols - numeric)
                    raise ValueError(f"{self.name}.{v.name}: undeclared or String symbols {extra}")
            for value, _ in v.text:
                if isinstance(value, sp.Symbol) and value not in texts:
                    raise ValueError(f"{self.name}.{v.name}: {value} is not a String parameter or input")

    # -- internals ---------------------------------------------------------------------

    def _add(
        self, name: str, causality: Causality, unit: str, description: str, symbol: sp.Symbol | None = None, **kw
    ) -> sp.Symbol:
        if any(v.name == name for v in self.variables):
            raise ValueError(f"{self.name}: variable {name!r} declared twice")
        symbol = symbol if symbol is not None else sp.Symbol(name, real=True)
        var = Variable(name, causality, unit, description, symbol, len(self.variables), **kw)
        try:
            _typed(var)
        except ValueError as exc:
            raise ValueError(f"{self.name}.{name}: {exc}") from None
        self.variables.append(var)
        self._by_symbol[symbol] = var
        return symbol

    def _state(self, symbol: sp.Symbol) -> Variable:
        var = self._by_symbol[symbol]
        if not var.is_state:
            raise ValueError(f"{self.name}.{var.name} is not a state")
        return var


def _typed(var: Variable) -> None:
    """Normalise a new variable's start and bounds to its type; ValueError for a mismatch."""
    t = var.type
    if t is not VariableType.REAL and (var.unit or var.extrapolate):
        raise ValueError(f"a {t} variable has no unit and is not extrapolated")
    if (var.items != ()) != (t is VariableType.ENUMERATION):
        raise ValueError("an Enumeration needs items (and only an Enumeration has them)")
    if t in (VariableType.BOOLEAN, VariableType.STRING, VariableType.ENUMERATION):
        if var.min is not None or var.max is not None:
            raise ValueError(f"a {t} has no min or max")
        if t is VariableType.ENUMERATION:
            var.min, var.max = 0, len(var.items) - 1
    elif t is VariableType.INTEGER:
        var.min = INT32_MIN if var.min is None else _integral(var.min, "min")
        var.max = INT32_MAX if var.max is None else _integral(var.max, "max")
        if var.min < INT32_MIN or var.max > INT32_MAX:
            raise ValueError(f"range [{var.min}, {var.max}] exceeds 32 bits")
    if var.min is not None and var.max is not None and var.min > var.max:
        raise ValueError(f"min {var.min} > max {var.max}")
    if var.causality == "input" and var.start is None:
        var.start = "" if t is VariableType.STRING else 0
    if var.start is None:
        return
    if t is VariableType.STRING:
        if not isinstance(var.start, str):
            raise ValueError(f"a String starts with a str, got {var.start!r}")
        return
    var.start = (
        bool(var.start)
        if t is VariableType.BOOLEAN
        else _integral(var.start, "start")
        if var.integer
        else float(var.start)
    )
    low = -math.inf if var.min is None else var.min
    high = math.inf if var.max is None else var.max
    if not low <= var.start <= high:
        raise ValueError(f"start {var.start} is outside [{var.min}, {var.max}]")


def _integral(value: float, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not float(value).is_integer():
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _text_cases(text: Text, where: str) -> tuple[tuple[str | sp.Symbol, sp.Basic], ...]:
    """A String output's cases (value, condition), closed by a default case."""
    cases = text if isinstance(text, list) else [(text, True)]
    cases = [(value, sp.sympify(cond)) for value, cond in cases]
    for value, _ in cases:
        if not isinstance(value, str | sp.Symbol):
            raise ValueError(f"{where}: a String output takes str literals and String variables, got {value!r}")
    if cases[-1][1] is not sp.true:
        cases.append(("", sp.true))
    return tuple(cases)
