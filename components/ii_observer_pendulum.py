"""I&I adaptive speed observer for the pendulum: the paper's Proposition 1 (eqs. iiobs1/2).

x̂2 = x2I + (k1/J) x1,  θ̂1 = θ1I − γ1 ϑ/(2k1) x̂2²,  θ̂2 = θ2I − (γ2/k1) ln cosh(ϑ x̂2).
Sampled at the communication step; inside a step the measured angle is extrapolated
linearly from its last two samples, so that θI integrates d(c x̂2²)/dt consistently with the
measured increments and the 1 ms observer reproduces the continuous-time one
(docs/model-notes.md#sampled-data-ii-with-extrapolation).
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component
from components.core.functions import lncosh

COMPONENT = c = Component(
    "IIObserverPendulum",
    "Immersion-and-invariance adaptive speed observer for the pendulum (paper Prop. 1)",
    integrator="dopri5",
)
y = c.input("y", "rad", "Measured angle x1", extrapolate=True)
u = c.input("u", "N.m", "Applied torque")
k1 = c.parameter("k1", 1.0, "N.m.s/rad", "Observer gain k1")
gamma1 = c.parameter("gamma1", 1.0, "", "Adaptation gain for theta1")
gamma2 = c.parameter("gamma2", 1.0, "", "Adaptation gain for theta2")
vartheta = c.parameter("vartheta", 50.0, "s/rad", "Steepness of the tanh friction model")
J, m, l_b, g = shared_parameters.link(c)
x2_hat_start = c.parameter("x2_hat_start", 0.0, "rad/s", "Initial speed estimate")
theta1_hat_start = c.parameter("theta1_hat_start", 0.0, "N.m.s/rad", "Initial theta1 estimate")
theta2_hat_start = c.parameter("theta2_hat_start", 0.0, "N.m", "Initial theta2 estimate")

kappa = k1 / J
c1 = gamma1 * vartheta / (2 * k1)
c2 = gamma2 / k1
x2I = c.state("x2I", x2_hat_start - kappa * y, "rad/s", "Observer state x2I")
theta1I = c.state("theta1I", theta1_hat_start + c1 * x2_hat_start**2, "N.m.s/rad", "Observer state theta1I")
theta2I = c.state("theta2I", theta2_hat_start + c2 * lncosh(vartheta * x2_hat_start), "N.m", "Observer state theta2I")

x2_hat = c.output("x2_hat", x2I + kappa * y, "rad/s", "Speed estimate")
theta1_hat = c.output("theta1_hat", theta1I - c1 * x2_hat**2, "N.m.s/rad", "Viscous friction estimate")
theta2_hat = c.output("theta2_hat", theta2I - c2 * lncosh(vartheta * x2_hat), "N.m", "Coulomb friction estimate")
x2I_dot = c.local(
    "x2I_dot",
    u / J - m * l_b * g / J * sp.sin(y) - (theta1_hat + k1) * x2_hat / J - theta2_hat * sp.tanh(vartheta * x2_hat) / J,
    "rad/s2",
    "Time derivative of x2I",
)

c.der(x2I, x2I_dot)
c.der(theta1I, gamma1 * vartheta / k1 * x2_hat * (kappa * x2_hat + x2I_dot))
c.der(theta2I, gamma2 * vartheta / k1 * sp.tanh(vartheta * x2_hat) * (kappa * x2_hat + x2I_dot))
