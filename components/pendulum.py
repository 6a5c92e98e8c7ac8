"""Pendulum with viscous and tanh-Coulomb friction: the paper's eq. (sys) with Table 1.

J q'' + θ1 q' + θ2 tanh(ϑ q') + m l_b g sin q = u,  x1 = q, x2 = q'.
Stiff near zero speed (slope θ2 ϑ / J ≈ 8,300 1/s at ϑ = 500): integrated inside each
communication step by the error-controlled Dormand-Prince method.
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component
from components.core.functions import saturate

COMPONENT = c = Component(
    "Pendulum",
    "Direct-drive pendulum with viscous and tanh-Coulomb friction (paper eq. sys, Table 1)",
    integrator="dopri5",
)
u = c.input("u", "N.m", "Torque command")
J, m, l_b, g = shared_parameters.link(c)
theta1 = c.parameter("theta1", 5.317, "N.m.s/rad", "Viscous friction coefficient")
theta2 = c.parameter("theta2", 11.6403, "N.m", "Coulomb friction coefficient")
vartheta = c.parameter("vartheta", 50.0, "s/rad", "Steepness of the tanh model of Coulomb friction")
tau_max = c.parameter("tau_max", 0.0, "N.m", "Actuator torque limit, 0 = none (the facility's motor: 200)", min=0.0)
x1_start = c.parameter("x1_start", 0.0, "rad", "Initial angle")
x2_start = c.parameter("x2_start", 0.0, "rad/s", "Initial angular speed")

x1 = c.state("x1", x1_start, "rad", "Angle q from the hanging position", output=True)
x2 = c.state("x2", x2_start, "rad/s", "Angular speed", output=True)
u_applied = c.output("u_applied", saturate(u, tau_max), "N.m", "Torque applied after the actuator limit")

c.der(x1, x2)
c.der(x2, (u_applied - theta1 * x2 - theta2 * sp.tanh(vartheta * x2) - m * l_b * g * sp.sin(x1)) / J)
