"""Certainty-equivalent adaptive tracking controller: the paper's eq. (u).

u = θ̂1 x̂2 + θ̂2 tanh(ϑ x̂2) + m l_b g sin x1 + J (ẍd − kp e1 − kv (x̂2 − ẋd)),  e1 = x1 − xd.
Static: computes, holds and outputs u at each sample, with x̂2 and θ̂ from either observer.
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component

COMPONENT = c = Component(
    "AdaptiveTrackingController",
    "Certainty-equivalent adaptive position-tracking controller (paper eq. u)",
)
y = c.input("y", "rad", "Measured angle x1")
x2_hat = c.input("x2_hat", "rad/s", "Speed estimate")
theta1_hat = c.input("theta1_hat", "N.m.s/rad", "Viscous friction estimate")
theta2_hat = c.input("theta2_hat", "N.m", "Coulomb friction estimate")
xd = c.input("xd", "rad", "Reference angle")
xd_dot = c.input("xd_dot", "rad/s", "Reference speed")
xd_ddot = c.input("xd_ddot", "rad/s2", "Reference acceleration")
kp = c.parameter("kp", 1600.0, "1/s2", "Position gain")
kv = c.parameter("kv", 1100.0, "1/s", "Speed gain")
vartheta = c.parameter("vartheta", 330.0, "s/rad", "Steepness of the tanh friction model")
J, m, l_b, g = shared_parameters.link(c)

e1 = c.local("e1", y - xd, "rad", "Tracking error x1 - xd")
c.output(
    "u",
    theta1_hat * x2_hat
    + theta2_hat * sp.tanh(vartheta * x2_hat)
    + m * l_b * g * sp.sin(y)
    + J * (xd_ddot - kp * e1 - kv * (x2_hat - xd_dot)),
    "N.m",
    "Torque command",
)
