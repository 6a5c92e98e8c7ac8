"""Physical parameters several models declare alike: the pendulum's link (the paper's Table 1)
and the hydro-mechanical coefficients. Declared here once; each model calls these."""

from __future__ import annotations

import sympy as sp

from components.core.declare import Component


def link(c: Component) -> tuple[sp.Symbol, sp.Symbol, sp.Symbol, sp.Symbol]:
    """J, m, l_b, g of the pendulum's link, with Table 1's values."""
    return (
        c.parameter("J", 0.7013, "kg.m2", "Link inertia"),
        c.parameter("m", 22.4466, "kg", "Link mass"),
        c.parameter("l_b", 0.0641, "m", "Distance from the joint to the centre of mass"),
        c.parameter("g", 9.81, "m/s2", "Gravity acceleration"),
    )


def hydraulics(c: Component) -> tuple[sp.Symbol, sp.Symbol, sp.Symbol]:
    """a1, a2, a3 of eq. (hydro), with the paper's values (all 1)."""
    return (
        c.parameter("a1", 1.0, "m2/kg", "Piston area over moving mass, A/m"),
        c.parameter("a2", 1.0, "Pa/m", "Pressure stiffness, 4EA/V_t"),
        c.parameter("a3", 1.0, "1/s", "Leakage coefficient, 4EC_qp/V_t"),
    )
