"""Algebraic loops under ordered coupling: the tear inputs of a feedthrough cycle, and their
solution at each communication point by fixed-point iteration with Aitken relaxation.

The loop's instances are saved (get state) before a point's iterations and restored before each
further one, so every iteration sets its guessed inputs on the state the point started from;
docs/cosimulation.md#algebraic-loops.
"""

from __future__ import annotations

import logging
import math

from orchestrator.cosim.run.system import SET
from orchestrator.cosim.slaves import SlaveError

_log = logging.getLogger(__name__)


def solver(system, plan, bus, scenario, transfer) -> Solver:
    """The solver of a bound ordered plan's loop: the tear inputs' copies taken out of its sets."""
    cut = {(n.instance, n.name) for n in system.tears}
    ends = []
    for action in plan:
        if action.kind != SET:
            continue
        slots = {system.slot[(action.slave.name, name)] for name in action.names if (action.slave.name, name) in cut}
        if not slots:
            continue
        ends += [(src, dst, None) for src, dst in action.plain if dst in slots]
        ends += [(tr.source, tr.target, tr) for tr in action.special if tr.target in slots]
        action.plain[:] = [p for p in action.plain if p[1] not in slots]
        action.special[:] = [tr for tr in action.special if tr.target not in slots]
    labels = [f"{n.instance}.{n.name}" for n in system.tears]
    solver = Solver(
        bus, ends, [system.slaves[i] for i in system.looped], scenario.loop_tolerance, scenario.loop_iterations
    )
    solver.labels, solver.transfer = labels, transfer
    return solver


class LoopFailed(SlaveError):
    """A loop's iteration reached its limit without meeting the tolerance."""


class Solver:
    """Solves the loop of an ordered plan at a communication point: ``exchange(k, t)`` runs the
    plan with the tear inputs' copies left out; ``ends`` are (source slot, target slot, transfer
    or None) of each tear input; ``slaves`` the loop's instances."""

    def __init__(self, bus, ends, slaves, tolerance: float, limit: int) -> None:
        self.bus, self.ends, self.slaves = bus, ends, slaves
        self.tolerance, self.limit = tolerance, limit
        self.labels: list[str] = []  # the tear inputs, for the messages
        self.transfer = None  # (bus, Transfer, k) -> a connection's value (``algorithm._transfer``)
        self.iterations = 0  # over the run
        self.most = 0  # at one point
        self.points = 0

    def _images(self, k: int) -> list[float]:
        bus, transfer = self.bus, self.transfer
        return [bus[src] if tr is None else transfer(bus, tr, k) for src, _, tr in self.ends]

    def solve(self, exchange, k: int, t: float) -> None:
        """Iterate the exchange of point k until each tear input x meets |g(x) - x| <= tol (1 + |g(x)|)."""
        bus, tol = self.bus, self.tolerance
        x = self._images(k)  # the first guess: the last point's outputs through the connections
        saved = [(s, s.snapshot()) for s in self.slaves]
        r_old: list[float] | None = None
        omega = 1.0
        worst = math.inf
        try:
            for n in range(1, self.limit + 1):
                if n > 1:
                    for s, snap in saved:
                        s.restore(snap)
                for (_, dst, _), value in zip(self.ends, x, strict=True):
                    bus[dst] = value
                exchange(k, t)
                g = self._images(k)
                r = [gi - xi for gi, xi in zip(g, x, strict=True)]
                worst = max((abs(ri) / (1.0 + abs(gi)) for ri, gi in zip(r, g, strict=True)), default=0.0)
                if worst <= tol:
                    self.iterations += n
                    self.most = max(self.most, n)
                    self.points += 1
                    return
                if not math.isfinite(worst):
                    break
                if r_old is not None:
                    dr = [a - b for a, b in zip(r, r_old, strict=True)]
                    den = sum(d * d for d in dr)
                    if den > 0.0:
                        omega = -omega * sum(a * d for a, d in zip(r_old, dr, strict=True)) / den
                x = [xi + omega * ri for xi, ri in zip(x, r, strict=True)]
                r_old = r
        finally:
            for s, snap in saved:
                s.release(snap)
        raise LoopFailed(
            f"connections: the algebraic loop of {', '.join(self.labels)} did not converge at t={t:.9g} s: "
            f"residual {worst:.3g} (relative to 1 + |value|) after {n} iterations, "
            f"loop_tolerance = {tol:g}, loop_iterations = {self.limit}"
        )

    def statistics(self) -> dict[str, int]:
        """What the log's metadata keeps of the run's iterations (the debug log says it in words)."""
        _log.debug("%s", self.summary())
        return {"loop_points": self.points, "loop_iterations": self.iterations, "loop_iterations_max": self.most}

    def summary(self) -> str:
        mean = self.iterations / self.points if self.points else 0.0
        return (
            f"algebraic loop {', '.join(self.labels)}: {self.points} points solved, "
            f"{self.iterations} iterations ({mean:.3g} per point, at most {self.most})"
        )
