"""Classical Runge-Kutta on the embedding: the extrinsic baseline.

The state is treated as a plain array and ``y' = velocity(xi(t, y), y)`` (``hat(xi) y``
for a left action, ``y hat(xi)`` for a right one, ``[hat(xi), y]`` for conjugation) is
integrated as an ODE in R^N. The result drifts off the manifold at the method's order
(``|det R - 1|`` for a rotation); comparisons show that drift.
"""

from __future__ import annotations

from .base import Method, StepResult, linear_combination, nonzero
from .tableau import ButcherTableau


class ExtrinsicRK(Method):
    """Explicit RK with ``tableau`` applied to the embedded system."""

    exp_only = False
    intrinsic = False

    def __init__(self, tableau: ButcherTableau, name: str):
        self.tableau, self.name = tableau, name
        self.order, self.stages = tableau.order, tableau.stages
        self._rows = [nonzero(tableau.a[i]) for i in range(self.stages)]
        self._weights = nonzero(tableau.b)
        self.fevals, self.exponentials, self.commutators = self.stages, 0, 0

    def step(self, system, t, y, h, f0=None):
        a, c = self.tableau.a, self.tableau.c
        velocity = system.velocity
        k = [velocity(system.first(t, y, f0), y)]
        for i, row in enumerate(self._rows[1:], start=1):
            Yi = y + h * linear_combination(a[i], k, row) if row else y
            k.append(velocity(system.f(t + c[i] * h, Yi), Yi))
        return StepResult(y + h * linear_combination(self.tableau.b, k, self._weights))
