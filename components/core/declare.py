"""The one declaration of a component: variables and equations as sympy expressions.

A model module builds a :class:`Component` and binds it to ``COMPONENT``. Everything else
(the Python stepper, the generated C, the modelDescription, the README tables) is derived
from it; this module imports nothing from those.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import sympy as sp

Causality = Literal["parameter", "input", "output", "local", "independent"]
Integrator = Literal["none", "dopri5", "euler"]

#: Communication step every component is designed for (the paper's 1 ms sampling).
DEFAULT_STEP = 1e-3
#: Local error tolerance of the error-controlled integrator when the importer gives none.
DEFAULT_TOLERANCE = 1e-10


@dataclass
class Variable:
    """One model variable. ``vr`` is its value reference and its index in the value array."""

    name: str
    causality: Causality
    unit: str
    description: str
    symbol: sp.Symbol
    vr: int
    start: float | None = None  # literal start of parameters and inputs
    integer: bool = False
    expr: sp.Expr | None = None  # defining expression of outputs and locals
    derivative: sp.Expr | None = None  # continuous state: time derivative
    update: sp.Expr | None = None  # discrete state: value after each step
    initial: sp.Expr | None = None  # state: value at initialisation
    extrapolate: bool = False  # input: extrapolated linearly inside a step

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

    def parameter(self, name: str, start: float, unit: str, description: str,
                  integer: bool = False) -> sp.Symbol:
        """Declare a parameter with its default value."""
        return self._add(name, "parameter", unit, description, start=start, integer=integer)

    def input(self, name: str, unit: str, description: str, start: float = 0.0,
              extrapolate: bool = False) -> sp.Symbol:
        """Declare an input. ``extrapolate`` marks a sampled measurement that is
        extrapolated linearly from its last two samples inside a step."""
        return self._add(name, "input", unit, description, start=start, extrapolate=extrapolate)

    def state(self, name: str, initial: sp.Expr | float, unit: str, description: str,
              output: bool = False) -> sp.Symbol:
        """Declare a state (continuous with :meth:`der`, or discrete with :meth:`next`)."""
        return self._add(name, "output" if output else "local", unit, description,
                         initial=sp.sympify(initial))

    def output(self, name: str, expr: sp.Expr, unit: str, description: str) -> sp.Symbol:
        """Declare an output computed from states, inputs, parameters and time."""
        return self._add(name, "output", unit, description, expr=sp.sympify(expr))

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
        """Check the declaration is complete and consistent; raise ValueError if not."""
        for v in self.variables:
            if v.is_state and (v.derivative is None) == (v.update is None):
                raise ValueError(f"{self.name}.{v.name}: a state needs exactly one of der() or next()")
        if self.continuous_states and self.integrator == "none":
            raise ValueError(f"{self.name}: continuous states need an integrator")
        known = set(self._by_symbol)
        for v in self.variables:
            for e in (v.expr, v.derivative, v.update, v.initial):
                if e is not None and not e.free_symbols <= known:
                    extra = sorted(str(s) for s in e.free_symbols - known)
                    raise ValueError(f"{self.name}.{v.name}: undeclared symbols {extra}")

    # -- internals ---------------------------------------------------------------------

    def _add(self, name: str, causality: Causality, unit: str, description: str,
             symbol: sp.Symbol | None = None, **kw) -> sp.Symbol:
        if any(v.name == name for v in self.variables):
            raise ValueError(f"{self.name}: variable {name!r} declared twice")
        symbol = symbol if symbol is not None else sp.Symbol(name, real=True)
        var = Variable(name, causality, unit, description, symbol, len(self.variables), **kw)
        self.variables.append(var)
        self._by_symbol[symbol] = var
        return symbol

    def _state(self, symbol: sp.Symbol) -> Variable:
        var = self._by_symbol[symbol]
        if not var.is_state:
            raise ValueError(f"{self.name}.{var.name} is not a state")
        return var
