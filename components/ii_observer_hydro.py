"""I&I adaptive observer for the hydro-mechanical system: the paper's Proposition 10.

x̂2 = x2I + k1 x1,  x̂3' = −a2 x̂2 − a3 x̂3 + u,
θ̂1 = θ1I − ϑ/(2k1) x̂2²,  θ̂2 = θ2I − (1/k1) ln cosh(ϑ x̂2).
Sampled like the pendulum observer: the measured x1 is extrapolated inside a step.
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component
from components.core.functions import lncosh

COMPONENT = c = Component(
    "IIObserverHydro",
    "Immersion-and-invariance adaptive observer for the hydro-mechanical system (paper Prop. 10)",
    integrator="dopri5",
    stop_time=2.0,
)
y = c.input("y", "m", "Measured displacement x1", extrapolate=True)
u = c.input("u", "Pa/s", "Valve command")
k1 = c.parameter("k1", 0.005, "1/s", "Observer gain k1")
vartheta = c.parameter("vartheta", 100.0, "s/m", "Steepness of the tanh friction model")
a1, a2, a3 = shared_parameters.hydraulics(c)
x2_hat_start = c.parameter("x2_hat_start", 0.0, "m/s", "Initial velocity estimate")
x3_hat_start = c.parameter("x3_hat_start", 0.0, "Pa", "Initial pressure estimate")
theta1_hat_start = c.parameter("theta1_hat_start", 0.0, "1/s", "Initial theta1 estimate")
theta2_hat_start = c.parameter("theta2_hat_start", 0.0, "m/s2", "Initial theta2 estimate")

c1 = vartheta / (2 * k1)
x2I = c.state("x2I", x2_hat_start - k1 * y, "m/s", "Observer state x2I")
x3_hat = c.state("x3_hat", x3_hat_start, "Pa", "Load pressure estimate", output=True)
theta1I = c.state("theta1I", theta1_hat_start + c1 * x2_hat_start**2, "1/s", "Observer state theta1I")
theta2I = c.state("theta2I", theta2_hat_start + lncosh(vartheta * x2_hat_start) / k1, "m/s2", "Observer state theta2I")

x2_hat = c.output("x2_hat", x2I + k1 * y, "m/s", "Velocity estimate")
theta1_hat = c.output("theta1_hat", theta1I - c1 * x2_hat**2, "1/s", "Viscous friction estimate")
theta2_hat = c.output("theta2_hat", theta2I - lncosh(vartheta * x2_hat) / k1, "m/s2", "Coulomb friction estimate")
x2I_dot = c.local(
    "x2I_dot",
    a1 * x3_hat - (theta1_hat + k1) * x2_hat - theta2_hat * sp.tanh(vartheta * x2_hat),
    "m/s2",
    "Time derivative of x2I",
)

c.der(x2I, x2I_dot)
c.der(x3_hat, -a2 * x2_hat - a3 * x3_hat + u)
c.der(theta1I, vartheta / k1 * x2_hat * (k1 * x2_hat + x2I_dot))
c.der(theta2I, vartheta / k1 * sp.tanh(vartheta * x2_hat) * (k1 * x2_hat + x2I_dot))
