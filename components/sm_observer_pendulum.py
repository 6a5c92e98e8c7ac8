"""Sliding-mode adaptive speed observer for the pendulum: the paper's eq. (smobs1).

Super-twisting on the innovation e = x1 − x̂1 (the printed x̃1 = x̂1 − x1 inside +α sign is
positive feedback and diverges, docs/model-notes.md#sm-observer-pendulum), θ̄ in J-scaled units, and the
adaptation in information form: with P = Γ⁻¹ and b = P Δ̂θ the paper's
Δ̂θ' = Γφ(−φᵀΔ̂θ + α1 sign e), Γ' = −ΓφφᵀΓ become exactly P' = φφᵀ, b' = α1 sign(e) φ,
which stay finite for Γ(0) = 1000 I. θ̂ = J(P⁻¹ b + θ̄).
A discrete-time implementation: one explicit Euler step per communication step, as the
experiment ran it at its 1 ms sample rate; chattering is part of the behaviour.
"""

import sympy as sp

from components import shared_parameters
from components.core.declare import Component
from components.core.functions import fsign

COMPONENT = c = Component(
    "SMObserverPendulum",
    "Super-twisting sliding-mode adaptive speed observer for the pendulum (paper eq. smobs1)",
    integrator="euler",
)
y = c.input("y", "rad", "Measured angle x1")
u = c.input("u", "N.m", "Applied torque")
alpha1 = c.parameter("alpha1", 10.0, "rad/s2", "Sliding-mode gain alpha1")
alpha2 = c.parameter("alpha2", 100.0, "", "Sliding-mode gain alpha2 (rad^0.5/s)")
theta1_bar = c.parameter("theta1_bar", 7.0, "1/s", "Prior of theta1/J")
theta2_bar = c.parameter("theta2_bar", 15.0, "rad/s2", "Prior of theta2/J")
gamma0 = c.parameter("gamma0", 1.0, "", "Initial adaptation gain, Gamma(0) = gamma0 I")
vartheta = c.parameter("vartheta", 50.0, "s/rad", "Steepness of the tanh friction model")
J, m, l_b, g = shared_parameters.link(c)
x1_hat_start = c.parameter("x1_hat_start", 0.0, "rad", "Initial angle estimate")
x2_hat_start = c.parameter("x2_hat_start", 0.0, "rad/s", "Initial speed estimate")

x1_hat = c.state("x1_hat", x1_hat_start, "rad", "Angle estimate", output=True)
x2_hat = c.state("x2_hat", x2_hat_start, "rad/s", "Speed estimate", output=True)
P11 = c.state("P11", 1 / gamma0, "", "Information matrix P = inverse(Gamma), entry 11")
P12 = c.state("P12", 0, "", "Information matrix entry 12")
P22 = c.state("P22", 1 / gamma0, "", "Information matrix entry 22")
b1 = c.state("b1", 0, "", "Information vector b = P Delta_theta, entry 1")
b2 = c.state("b2", 0, "", "Information vector entry 2")

e = c.local("e", y - x1_hat, "rad", "Innovation x1 - x1_hat")
phi1 = -x2_hat
phi2 = -sp.tanh(vartheta * x2_hat)
det = P11 * P22 - P12**2
delta1 = c.local("Delta_theta1", (P22 * b1 - P12 * b2) / det, "1/s", "Parameter correction 1 (J-scaled)")
delta2 = c.local("Delta_theta2", (P11 * b2 - P12 * b1) / det, "rad/s2", "Parameter correction 2 (J-scaled)")
c.output("theta1_hat", J * (delta1 + theta1_bar), "N.m.s/rad", "Viscous friction estimate")
c.output("theta2_hat", J * (delta2 + theta2_bar), "N.m", "Coulomb friction estimate")

c.der(x1_hat, x2_hat + alpha2 * sp.sqrt(sp.Abs(e)) * fsign(e))
c.der(
    x2_hat,
    u / J
    - m * l_b * g / J * sp.sin(y)
    - theta1_bar * x2_hat
    - theta2_bar * sp.tanh(vartheta * x2_hat)
    + alpha1 * fsign(e),
)
c.der(P11, phi1 * phi1)
c.der(P12, phi1 * phi2)
c.der(P22, phi2 * phi2)
c.der(b1, alpha1 * fsign(e) * phi1)
c.der(b2, alpha1 * fsign(e) * phi2)
