"""C and Python printers that render an expression with the same floating-point operations.

Both printers share sympy's Add/Mul layout; this module fixes what would otherwise differ:
number literals (always round-trip float literals), integer powers (repeated products, since
compilers turn pow(x, 2.0) into x*x), roots, and the runtime helper functions.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

from components.core.functions import RUNTIME_NAMES


class _SameArithmetic:
    _pow_name = "pow"
    _sqrt_name = "sqrt"

    def _print_Integer(self, e) -> str:
        return repr(float(e))

    _print_Rational = _print_Integer
    _print_Float = _print_Integer

    def _print_Pow(self, e, rational: bool = False) -> str:
        base, exp = e.base, e.exp
        if exp.is_Integer and 0 < abs(int(exp)) <= 4:
            factor = self.parenthesize(base, PRECEDENCE["Mul"], strict=True)
            product = "*".join([factor] * abs(int(exp)))
            return f"({product})" if exp > 0 else f"(1.0/({product}))"
        if exp == sp.Rational(1, 2):
            return f"{self._sqrt_name}({self._print(base)})"
        if exp == sp.Rational(-1, 2):
            return f"(1.0/{self._sqrt_name}({self._print(base)}))"
        return f"{self._pow_name}({self._print(base)}, {self._print(exp)})"

    def _print_Function(self, e) -> str:
        name = RUNTIME_NAMES.get(type(e).__name__)
        if name is not None:
            return f"{name}({', '.join(self._print(a) for a in e.args)})"
        return super()._print_Function(e)


class CPrinter(_SameArithmetic, C99CodePrinter):
    """Generated C (C99, libm); ``names`` renames symbols (``v[3]`` -> ``v[VR_J]``)."""

    def __init__(self, names: dict[str, str]) -> None:
        super().__init__()
        self._names = names

    def _print_Symbol(self, e) -> str:
        text = super()._print_Symbol(e)
        return self._names.get(text, text)

    def _print_Abs(self, e) -> str:
        return f"fabs({self._print(e.args[0])})"


class PyPrinter(_SameArithmetic, PythonCodePrinter):
    """Generated Python (math module)."""

    _pow_name = "math.pow"
    _sqrt_name = "math.sqrt"

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True})


def to_c(expr: sp.Expr, names: dict[str, str]) -> str:
    return CPrinter(names).doprint(expr)


def to_python(expr: sp.Expr) -> str:
    return PyPrinter().doprint(expr)
