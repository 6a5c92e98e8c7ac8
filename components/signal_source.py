"""Open-loop input signal for test T1: u = 25 sin 5t or u = 14 sign(sin(πt/3))."""

import sympy as sp

from components.core.declare import Component
from components.core.functions import fsign

COMPONENT = c = Component("SignalSource", "Open-loop input signal (test T1)")
kind = c.parameter(
    "kind",
    "sine",
    "",
    "Form of the signal",
    items={"sine": "A sin(wt)", "square": "A sign(sin(wt))", "constant": "constant A"},
)
A = c.parameter("A", 25.0, "", "Amplitude (unit of the driven input)")
omega = c.parameter("omega", 5.0, "rad/s", "Angular frequency")

wave = sp.sin(omega * c.time)
c.output(
    "u", sp.Piecewise((A * wave, sp.Eq(kind, 0)), (A * fsign(wave), sp.Eq(kind, 1)), (A, True)), "", "Signal value"
)
