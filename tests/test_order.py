"""Convergence order of every method on curved, time- and state-dependent problems.

The slope of log(error) against log(h), fitted over the three finest of a sequence of
halvings of h, must lie within 0.3 of the stated order (docs/design.md, testing policy), or
within the method's entry of :data:`convergence.ALLOWANCES`. A wrong stage order, a
flipped commutator sign or a dexpinv truncated too short drops the slope by one or
more, which this catches.
"""

import numpy as np
import pytest

import lieflow as lf
from lieflow.methods import METHODS

from convergence import ALLOWANCES, Allowance, allowance, assert_order, observed_order
from problems import PROBLEMS, Problem

#: Errors used for the fit lie in this window: below 1e-2 the method is in its
#: asymptotic range on these problems; above 3e-12 the DOP853 reference (~1e-14 here) and
#: round-off do not matter.
WINDOW = (3e-12, 1e-2)
#: Step counts: halvings of h from t1 / 2 down to t1 / 4096.
NS = 2 ** np.arange(1, 13)


def order_on(problem: Problem, method, coordinates="exp"):
    """(order, errors) fitted from the final-state error at each step count of NS."""
    def error(n):
        sol = lf.solve(problem.generator, problem.y0, (0.0, problem.t1), h=problem.t1 / n,
                       method=method, action=problem.action, coordinates=coordinates)
        assert sol.success, sol.message
        return np.linalg.norm(sol.y[-1] - problem.reference)

    return observed_order(error, NS, WINDOW)


#: Each problem on four times its interval, for the methods whose allowance says ``long``.
LONG = {name: Problem(p.name + "_long", p.generator, p.y0, p.action, 4 * p.t1)
        for name, p in PROBLEMS.items()}


def test_allowances_name_registered_methods():
    """The table cannot rot: every entry is a registered method and gives a reason."""
    assert set(ALLOWANCES) <= set(METHODS), set(ALLOWANCES) - set(METHODS)
    for name, allow in ALLOWANCES.items():
        assert allow != Allowance() and allow.why != Allowance().why, name
        assert allow.lower <= 0.3, f"{name}: a method one order short must still fail"


#: the fast loop (-m "not slow") keeps one problem for every method
FAST_PROBLEM = "so3_left"


@pytest.mark.parametrize("problem", [
    pytest.param(p, marks=[] if p == FAST_PROBLEM else [pytest.mark.slow]) for p in sorted(PROBLEMS)])
@pytest.mark.parametrize("method", sorted(METHODS))
def test_order(method, problem):
    allow = allowance(method)
    slope, errors = order_on((LONG if allow.long else PROBLEMS)[problem], method)
    assert_order(slope, METHODS[method].order, f"{method} on {problem}", errors, allow)


@pytest.mark.parametrize("method", ["rkmk4", "rkmk6", pytest.param("rkmk_kutta3", marks=pytest.mark.slow),
                                    "lie_euler"])
def test_order_cayley(method):
    slope, errors = order_on(PROBLEMS["so3_left"], method, coordinates="cayley")
    assert_order(slope, METHODS[method].order, f"{method}, Cayley", errors)


@pytest.mark.parametrize("method", ["rkmk4", "rkmk6"])
@pytest.mark.slow
def test_order_truncated_dexpinv(method):
    """On the generic SO(3) the Bernoulli series is cut at ad^(p-2): order p survives."""
    base = PROBLEMS["so3_left"]
    generic = Problem("generic", base.generator, base.y0, lf.LeftAction(lf.SO(3)), base.t1)
    slope, errors = order_on(generic, method)
    assert_order(slope, METHODS[method].order, f"{method} on the generic SO(3)", errors)


@pytest.mark.slow
def test_too_short_dexpinv_loses_order():
    """The test above can fail: keeping only ad^1 in RKMK6 gives order 3, not 6."""

    class Short(lf.RKMK):
        def _truncation(self, system):
            return 1

    base = PROBLEMS["so3_left"]
    slope, _ = order_on(base, Short(METHODS["rkmk6"].tableau, name="short"))
    assert slope < 4.5
