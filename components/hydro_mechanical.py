"""Linearised hydro-mechanical cylinder with friction: the paper's eq. (hydro).

x1' = x2,  x2' = −θ1 x2 − θ2 tanh(ϑ x2) + a1 x3,  x3' = −a2 x2 − a3 x3 + u.
Units follow the footnote's physical reading (a1 = A/m, a2 = 4EA/V_t, a3 = 4EC_qp/V_t).
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component

COMPONENT = c = Component(
    "HydroMechanical",
    "Linearised hydro-mechanical cylinder with viscous and tanh-Coulomb friction (paper eq. hydro)",
    integrator="dopri5",
    stop_time=2.0,
)
u = c.input("u", "Pa/s", "Valve command (pressure rate)")
a1, a2, a3 = shared_parameters.hydraulics(c)
theta1 = c.parameter("theta1", 0.01, "1/s", "Viscous friction coefficient")
theta2 = c.parameter("theta2", 0.01, "m/s2", "Coulomb friction coefficient")
vartheta = c.parameter("vartheta", 100.0, "s/m", "Steepness of the tanh model of Coulomb friction")
x1_start = c.parameter("x1_start", 0.0, "m", "Initial displacement")
x2_start = c.parameter("x2_start", 0.0, "m/s", "Initial velocity")
x3_start = c.parameter("x3_start", 0.0, "Pa", "Initial load pressure")

x1 = c.state("x1", x1_start, "m", "Cylinder displacement", output=True)
x2 = c.state("x2", x2_start, "m/s", "Cylinder velocity", output=True)
x3 = c.state("x3", x3_start, "Pa", "Differential load pressure", output=True)
x2_dot = c.output(
    "x2_dot",
    -theta1 * x2 - theta2 * sp.tanh(vartheta * x2) + a1 * x3,
    "m/s2",
    "Acceleration, the quantity the SM observer's zeta3 estimates",
)

c.der(x1, x2)
c.der(x2, x2_dot)
c.der(x3, -a2 * x2 - a3 * x3 + u)
