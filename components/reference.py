"""Position reference xd(t) with analytic ẋd and ẍd (docs/model-notes.md#references-and-open-loop-sources).

form 0: A(1 − e^{−b t³}) sin ωt — smooth start from rest, the oscillation the paper's video
shows (default); form 1: A[1 − e^{−b t³} sin ωt], the printed formula taken literally;
form 2: A sin ωt, the "richer" reference.
"""

import sympy as sp

from components.core.declare import Component

COMPONENT = c = Component("Reference", "Position reference with analytic first and second derivative")
form = c.parameter(
    "form",
    "smooth",
    "",
    "Form of the reference",
    items={
        "smooth": "A(1-exp(-b t^3)) sin(wt): smooth start from rest",
        "printed": "A[1-exp(-b t^3) sin(wt)]: the printed formula",
        "rich": "A sin(wt): the richer reference",
    },
)
A = c.parameter("A", 0.3, "rad", "Amplitude")
b = c.parameter("b", 2.0, "1/s3", "Rate of the smooth start", min=0.0)
omega = c.parameter("omega", 7.0, "rad/s", "Angular frequency")

t = c.time
forms = [
    A * (1 - sp.exp(-b * t**3)) * sp.sin(omega * t),
    A * (1 - sp.exp(-b * t**3) * sp.sin(omega * t)),
    A * sp.sin(omega * t),
]


def _select(exprs: list[sp.Expr]) -> sp.Expr:
    return sp.Piecewise((exprs[0], sp.Eq(form, 0)), (exprs[1], sp.Eq(form, 1)), (exprs[2], True))


c.output("xd", _select(forms), "rad", "Reference angle")
c.output("xd_dot", _select([sp.diff(f, t) for f in forms]), "rad/s", "Reference speed")
c.output("xd_ddot", _select([sp.diff(f, t, 2) for f in forms]), "rad/s2", "Reference acceleration")
