"""A synthetic test rig: a pendulum that is deliberately *not* the observers' model.

Stribeck friction τf = θ1 x2 + [θ2 + (θs − θ2) exp(−(x2/vs)²)] tanh(ϑ x2) (static friction θs
above the Coulomb level θ2 at low speed) and a position-dependent torque ripple
u_applied = sat(u) (1 + r sin(p x1)). It stands in for the hardware when calibrating the
tanh-friction twin (docs/model-notes.md, "Synthetic rig"): the fit cannot reproduce it exactly.
Integrated like the Pendulum, by error-controlled Dormand-Prince inside each step.
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component
from components.core.functions import saturate

COMPONENT = c = Component(
    "StribeckPendulum",
    "Synthetic rig: pendulum with Stribeck friction and torque ripple (not the observers' model)",
    integrator="dopri5",
    stop_time=20.0,
)
u = c.input("u", "N.m", "Torque command")
J, m, l_b, g = shared_parameters.link(c)
theta1 = c.parameter("theta1", 5.317, "N.m.s/rad", "Viscous friction coefficient")
theta2 = c.parameter("theta2", 11.6403, "N.m", "Coulomb friction level")
theta_s = c.parameter("theta_s", 15.1324, "N.m", "Static (breakaway) friction level, about 1.3 theta2")
v_s = c.parameter("v_s", 0.05, "rad/s", "Stribeck speed", min=1e-9)
vartheta = c.parameter("vartheta", 330.0, "s/rad", "Steepness of the tanh sign function")
ripple = c.parameter("ripple", 0.02, "", "Relative amplitude r of the torque ripple")
ripple_wavenumber = c.parameter(
    "ripple_wavenumber", 40.0, "1/rad", "Spatial frequency p of the ripple sin(p x1) (2 pi/p rad per period)"
)
tau_max = c.parameter("tau_max", 0.0, "N.m", "Actuator torque limit, 0 = none", min=0.0)
x1_start = c.parameter("x1_start", 0.0, "rad", "Initial angle")
x2_start = c.parameter("x2_start", 0.0, "rad/s", "Initial angular speed")

x1 = c.state("x1", x1_start, "rad", "Angle q from the hanging position", output=True)
x2 = c.state("x2", x2_start, "rad/s", "Angular speed", output=True)
u_applied = c.output(
    "u_applied",
    saturate(u, tau_max) * (1 + ripple * sp.sin(ripple_wavenumber * x1)),
    "N.m",
    "Torque applied: limited command times the ripple factor",
)
friction = c.output(
    "tau_friction",
    theta1 * x2 + (theta2 + (theta_s - theta2) * sp.exp(-((x2 / v_s) ** 2))) * sp.tanh(vartheta * x2),
    "N.m",
    "Friction torque (Stribeck)",
)

c.der(x1, x2)
c.der(x2, (u_applied - friction - m * l_b * g * sp.sin(x1)) / J)
