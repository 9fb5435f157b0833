"""Methods built from products of exponentials of frozen vector fields.

Crouch-Grossman methods (Crouch & Grossman, J. Nonlinear Sci. 3 (1993) 1-33;
Owren & Marthinsen, BIT 39 (1999) 116-142) compose one exponential per tableau
entry; commutator-free methods (Celledoni, Marthinsen & Owren, Future Gener.
Comput. Syst. 19 (2003) 341-352) compose exponentials of linear combinations of the
stage fields. Both need no ``dexpinv`` and no commutator.

Order of the factors (REFERENCES 2 and 3.1): with ``move(u, Y)`` the action of
``exp(u)`` (``exp(u) Y`` for left, ``Y exp(u)`` for right actions), the factor of the
first coefficient is applied first. For a left action the stage point is therefore
``exp(h a_{i,i-1} F_{i-1}) ... exp(h a_{i1} F_1) y0``; reversing it silently costs
one or two orders (the OrdinaryDiffEq.jl bug of REFERENCES 1.5 and 2.2).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from .base import HermiteDense, Method, StepResult, increment, linear_combination, nonzero
from .tableau import ButcherTableau, check_order_conditions


class CrouchGrossman(HermiteDense, Method):
    """Crouch-Grossman method from a tableau: ``Y_i = prod_{j<i} exp(h a_ij F_j) y0``.

    The coefficients must satisfy the classical conditions (checked by the tableau)
    and the extra CG conditions of Owren & Marthinsen, which only a convergence test
    on a non-commutative problem verifies.
    """

    def __init__(self, tableau: ButcherTableau, name: str):
        self.tableau = tableau
        self.name = name
        self.order = tableau.order
        self.stages = tableau.stages
        self._rows = [nonzero(tableau.a[i]) for i in range(self.stages)]
        self._weights = nonzero(tableau.b)
        self.fevals = self.stages
        self.exponentials = sum(len(r) for r in self._rows) + len(self._weights)
        self.commutators = 0
        self.dense_order = self.dense_order_for(self.order)
        # y1 as a product of exponentials, one weight each (for the dense output's log)
        self._final_rows = [np.eye(self.stages)[j] * self.tableau.b[j] for j in self._weights]

    def _compose(self, system, coefficients, indices, F, y, h):
        for j in indices:
            y = system.move((h * coefficients[j]) * F[j], y)
        return y

    def step(self, system, t, y, h, f0=None):
        a, c = self.tableau.a, self.tableau.c
        F = [system.first(t, y, f0)]
        for i, row in enumerate(self._rows[1:], start=1):
            F.append(system.f(t + c[i] * h, self._compose(system, a[i], row, F, y, h)))
        return StepResult(self._compose(system, self.tableau.b, self._weights, F, y, h),
                          data={"F": F})

    def increment_data(self, system, h, data):
        """``u1 = log`` of the step's product of exponentials (the dense output's end)."""
        G = system.group
        return G.log(increment(system, self._final_rows, data["F"], h)), data["F"][0]


class CommutatorFree(HermiteDense, Method):
    """Commutator-free Lie group method.

    Parameters
    ----------
    stage_factors : list of list of rows
        For each stage ``i``, the rows ``alpha^(1), alpha^(2), ...`` (each of length
        ``s``) of the exponentials that carry ``y0`` to the stage point
        ``Y_i = exp(h sum_j alpha^(m)_j F_j) ... exp(h sum_j alpha^(1)_j F_j) y0``
        (first row applied first). When a stage's rows but the last equal the rows of
        an earlier stage, that stage's point is reused (one exponential saved).
    final_factors : list of rows
        The same for ``y1``.
    c : (s,) nodes
    order : int
    name : str
    """

    def __init__(self, stage_factors, final_factors, c, order, name):
        s = len(stage_factors)
        def rows(factors):
            return tuple(tuple(float(Fraction(x)) for x in r) + (0.0,) * (s - len(r)) for r in factors)

        self.stage_factors = [rows(f) for f in stage_factors]
        self.final_factors = rows(final_factors)
        self.c = np.array([float(Fraction(x)) for x in c])
        self.name, self.order, self.stages = name, order, s
        # The underlying classical method (sum of the factors) must have this order.
        a = np.array([np.sum(f, axis=0) if f else np.zeros(s) for f in self.stage_factors])
        b = np.sum(self.final_factors, axis=0)
        if not np.allclose(a.sum(axis=1), self.c):
            raise ValueError(f"{name}: stage factors do not sum to the nodes c")
        check_order_conditions(name, a, b, order)
        #: per stage, the earlier stage whose point it continues from (None: from y0)
        self.reuse = [self._prefix_stage(i) for i in range(s)]
        self.fevals = s
        self.exponentials = sum(len(f) - (1 if self.reuse[i] is not None else 0)
                                for i, f in enumerate(self.stage_factors)) + len(self.final_factors)
        self.commutators = 0
        self.dense_order = self.dense_order_for(order)

    def _prefix_stage(self, i):
        prefix = self.stage_factors[i][:-1]
        for k in range(i):
            if prefix and self.stage_factors[k] == prefix:
                return k
        return None

    def apply(self, system, factors, F, y, h):
        """``y`` moved by the exponentials of ``factors`` (rows over the stage fields ``F``),
        the first row's applied first."""
        for row in factors:
            idx = nonzero(row)
            y = system.move(h * linear_combination(row, F, idx), y)
        return y

    def stages_of(self, system, t, y, h, f0=None):
        """The stage fields ``F_i`` of one step (``f0``, if given, is the first)."""
        F, Y = [system.first(t, y, f0)], [y]
        for i in range(1, self.stages):
            k = self.reuse[i]
            factors = self.stage_factors[i]
            Yi = self.apply(system, factors, F, y, h) if k is None else \
                self.apply(system, factors[-1:], F, Y[k], h)
            Y.append(Yi)
            F.append(system.f(t + self.c[i] * h, Yi))
        return F

    def step(self, system, t, y, h, f0=None):
        F = self.stages_of(system, t, y, h, f0)
        return StepResult(self.apply(system, self.final_factors, F, y, h), data={"F": F})

    def increment_data(self, system, h, data):
        """``u1 = log`` of the step's product of exponentials (the dense output's end)."""
        G = system.group
        return G.log(increment(system, self.final_factors, data["F"], h)), data["F"][0]
