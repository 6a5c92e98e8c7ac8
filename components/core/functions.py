"""Functions model equations may use beyond sympy's elementary ones.

Each is an unevaluated sympy Function whose numeric definition exists twice, with the same
floating-point operations: ``fw_<name>`` in ``runtime/fw_runtime.c`` and in
``pyruntime.py``. Keep the three in step.
"""

from __future__ import annotations

import sympy as sp


class fsign(sp.Function):
    """sign(x) with sign(0) = 0."""

    nargs = 1


class lncosh(sp.Function):
    """ln cosh(x), evaluated as |x| + log1p(exp(-2|x|)) - ln 2 (no overflow)."""

    nargs = 1

    def fdiff(self, argindex: int = 1) -> sp.Expr:
        return sp.tanh(self.args[0])


class saturate(sp.Function):
    """u clipped to [-limit, limit]; a limit <= 0 means no limit."""

    nargs = 2


class quantize(sp.Function):
    """x rounded to the nearest multiple of quantum; a quantum <= 0 means none."""

    nargs = 2


class gauss(sp.Function):
    """Standard normal sample number k of the stream with the given seed (counter based)."""

    nargs = 2


#: name printed in generated C and Python for each function
RUNTIME_NAMES = {
    "fsign": "fw_sign",
    "lncosh": "fw_lncosh",
    "saturate": "fw_saturate",
    "quantize": "fw_quantize",
    "gauss": "fw_gauss",
}
