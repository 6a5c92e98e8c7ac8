"""Arbitrary-order sliding-mode observer for the hydro-mechanical system: eq. (SMHydro1).

ε1 = ζ̂1 − x1;  ζ̂1' = −L^¼ c1 |ε1|^¾ sign ε1 + ζ̂2;  ζ̂2' = −L^½ c2 |ε1|^½ sign ε1 + ζ̂3;
ζ̂3' = −L^¾ c3 |ε1|^¼ sign ε1 + ζ̂4 + a4 u;  ζ̂4' = −L c4 sign ε1 − a5 u.
ζ̂2 estimates x2, ζ̂3 estimates x2'. a5 defaults to the paper's constants (3); the value
consistent with eq. (hydro) is about 1.01 (docs/model-notes.md#sm-observer-hydro). One explicit Euler step per
communication step, as a sampled implementation.
"""

import sympy as sp

from components.core.declare import Component
from components.core.functions import fsign

COMPONENT = c = Component(
    "SMObserverHydro",
    "Arbitrary-order sliding-mode observer for the hydro-mechanical system (paper eq. SMHydro1)",
    integrator="euler",
    stop_time=2.0,
)
y = c.input("y", "m", "Measured displacement x1")
u = c.input("u", "Pa/s", "Valve command")
L = c.parameter("L", 650.0, "", "Sliding-mode gain L", min=0.0)
c1 = c.parameter("c1", 3.0, "", "Gain c1")
c2 = c.parameter("c2", 4.16, "", "Gain c2")
c3 = c.parameter("c3", 3.06, "", "Gain c3")
c4 = c.parameter("c4", 1.1e-4, "", "Gain c4 (the paper's tuned value; 1.1 in the original design)")
a4 = c.parameter("a4", 1.0, "", "Input gain a4 = 4EAC_q/(m V_t)")
a5 = c.parameter("a5", 3.0, "", "Input gain a5 (paper's constants: 3; model-consistent: 1.01)")

z1 = c.state("zeta1_hat", 0, "m", "Displacement estimate", output=True)
z2 = c.state("zeta2_hat", 0, "m/s", "Velocity estimate", output=True)
z3 = c.state("zeta3_hat", 0, "m/s2", "Acceleration estimate", output=True)
z4 = c.state("zeta4_hat", 0, "m/s3", "Estimate of the acceleration's derivative", output=True)
eps = c.local("epsilon1", z1 - y, "m", "Output error zeta1_hat - x1")
s = fsign(eps)
a = sp.Abs(eps)
c.der(z1, -(L ** sp.Rational(1, 4)) * c1 * a ** sp.Rational(3, 4) * s + z2)
c.der(z2, -(L ** sp.Rational(1, 2)) * c2 * sp.sqrt(a) * s + z3)
c.der(z3, -(L ** sp.Rational(3, 4)) * c3 * a ** sp.Rational(1, 4) * s + z4 + a4 * u)
c.der(z4, -L * c4 * s - a5 * u)
