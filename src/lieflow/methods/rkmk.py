"""Runge-Kutta-Munthe-Kaas methods: any explicit tableau, and the optimised RKMK4.

RKMK (Munthe-Kaas 1998; seed Algorithm 1 with ERRATA 2-3) integrates the algebra ODE
``u' = dexpinv_u(xi(t, phi(u) y0))`` with a classical RK method over one step and maps
the result to the manifold::

    U_i = h sum_{j<i} a_ij K_j,   K_i = dexpinv_{U_i}(xi(t + c_i h, phi(U_i) y0)),
    y1  = phi(h sum_i b_i K_i) y0.

With a closed-form group ``dexpinv`` is exact; for a group whose ``dexpinv`` is a
series the method truncates it at ``ad^(p-2)``, which keeps order ``p``
(REFERENCES 1.2).
"""

from __future__ import annotations

import numpy as np

from .base import HermiteDense, Method, StageSums, StepResult, nonzero
from .tableau import ButcherTableau


class RKMK(HermiteDense, Method):
    """RKMK method from an explicit :class:`ButcherTableau`; order = the tableau's.

    Accepts every action and both exponential and Cayley coordinates. Dense output: the
    cubic Hermite extension of :class:`~lieflow.methods.base.HermiteDense` on the step's
    algebra increment ``V`` (order ``min(3, order)``).
    """

    exp_only = False

    def __init__(self, tableau: ButcherTableau, name: str | None = None, totals=None):
        if not isinstance(tableau, ButcherTableau):
            raise TypeError(f"RKMK needs a ButcherTableau; got {tableau!r}")
        self.tableau = tableau
        #: the sums of a step: the stage increments (rows of a), then the weights ``b``, or
        #: the rows ``totals`` that the step combines instead (an embedded pair's errors)
        self.sums = StageSums(np.vstack([tableau.a, np.atleast_2d(tableau.b if totals is None
                                                                  else totals)]))
        self.name = name or f"rkmk_{tableau.name}"
        self.order = tableau.order
        self.stages = tableau.stages
        self._rows = [nonzero(tableau.a[i]) for i in range(self.stages)]
        self._weights = nonzero(tableau.b)
        self._nodes = [float(c) for c in tableau.c]  # Python floats: t + c h is float arithmetic
        moved = sum(1 for r in self._rows if r)
        self.fevals = self.stages
        self.exponentials = moved + 1
        self.commutators = 0
        self.dexpinvs = moved  # one (closed-form or truncated-series) dexpinv per moved stage
        self.dense_order = self.dense_order_for(self.order)

    def _truncation(self, system):
        return None if system.group.exact_dexpinv else max(self.order - 2, 0)

    def stage_derivatives(self, system, t, y, h, f0=None):
        """One step's stage derivatives ``K_i`` in the algebra.

        ``f0``, if given, is ``xi(t, y)`` already known (first-same-as-last). Returns
        ``(sums, Y_s, F_s)``: the step's :class:`~lieflow.methods.base.StepSums` (``K`` is
        ``sums.values``; ``sums.total(s)`` the first of the rows after the tableau's ``a``),
        and the last stage's point and generator value (for FSAL tableaux ``Y_s`` is the
        new point ``y1``).
        """
        c = self._nodes
        dinv = system.dinv_function(self._truncation(system))
        Y, F = y, system.first(t, y, f0)
        sums = self.sums.begin(h, F, system.batch_identical)  # row 0: K_1 = xi(t, y)
        for i, row in enumerate(self._rows[1:], start=1):
            if not row:
                Y = y
                F = system.f(t + c[i] * h, y)
                sums.add(i, F)
                continue
            U = sums.total(i)
            Y = system.move(U, y)
            F = system.f(t + c[i] * h, Y)
            sums.add(i, dinv(U, F))
        return sums, Y, F

    def step(self, system, t, y, h, f0=None):
        sums = self.stage_derivatives(system, t, y, h, f0)[0]
        V = sums.total(self.stages)
        return StepResult(system.move(V, y), data={"u1": V, "f0": sums.values[0]})


class RKMK4Optimised(HermiteDense, Method):
    """Munthe-Kaas and Owren's RKMK4 with two commutators per step.

    ``F_i = h xi(...)``; with ``s`` the action's bracket sign (``-1`` for
    ``y <- exp(v) y``, ``+1`` for ``y <- y exp(v)``; ERRATA 5)::

        F2 = h xi(t + h/2, exp(F1/2) y),  F3 = h xi(t + h/2, exp(F2/2 + s [F1, F2]/8) y),
        F4 = h xi(t + h, exp(F3) y),      y1 = exp((F1 + 2F2 + 2F3 + F4)/6 + s [F1, F4]/12) y.

    H. Munthe-Kaas, B. Owren, Phil. Trans. R. Soc. A 357 (1999) 957-981; seed
    Algorithms 3-4 with the signs of ERRATA 5.
    """

    name = "rkmk4_opt"
    order, stages, fevals, exponentials, commutators = 4, 4, 4, 4, 2
    dense_order = 3  # HermiteDense on V

    def step(self, system, t, y, h, f0=None):
        s = system.bracket_sign
        F1 = h * system.first(t, y, f0)
        F2 = h * system.f(t + h / 2, system.move(F1 / 2, y))
        F3 = h * system.f(t + h / 2, system.move(F2 / 2 + (s / 8) * system.bracket(F1, F2), y))
        F4 = h * system.f(t + h, system.move(F3, y))
        V = (F1 + 2 * F2 + 2 * F3 + F4) / 6 + (s / 12) * system.bracket(F1, F4)
        return StepResult(system.move(V, y), data={"u1": V, "f0": F1 / h})
