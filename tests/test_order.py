"""Convergence order of every method on curved, time- and state-dependent problems.

The slope of log(error) against log(h), fitted over the three finest of a sequence of halvings of h, must lie
within 0.3 of the stated order (DESIGN.md testing policy). A wrong stage order, a
flipped commutator sign or a dexpinv truncated too short drops the slope by one or
more, which this catches.
"""

import numpy as np
import pytest

import lieflow as lf
from lieflow.methods import METHODS

from problems import PROBLEMS, Problem

#: Errors used for the fit lie in this window: below 1e-2 the method is in its
#: asymptotic range on these problems; above 3e-12 the DOP853 reference (~1e-14 here) and
#: round-off do not matter.
WINDOW = (3e-12, 1e-2)


def observed_order(problem: Problem, method, coordinates="exp"):
    """Slope of log(error) vs log(n) over the three finest step counts inside WINDOW."""
    fitted = []
    n = 2
    while n <= 4096:
        sol = lf.solve(problem.generator, problem.y0, (0.0, problem.t1), h=problem.t1 / n,
                       method=method, action=problem.action, coordinates=coordinates)
        assert sol.success, sol.message
        error = np.linalg.norm(sol.y[-1] - problem.reference)
        if error < WINDOW[0]:
            break
        if error < WINDOW[1]:
            fitted.append((n, error))
        n *= 2
    ns, errors = np.array(fitted[-3:]).T
    assert len(ns) >= 3, f"only {len(ns)} step sizes in the asymptotic window: {fitted}"
    slope = -np.polyfit(np.log(ns), np.log(errors), 1)[0]
    return slope, errors


#: The Dormand-Prince-type pairs (rkmk45, rkmk87) get four times the interval, so that
#: more halvings fit between their pre-asymptotic range and round-off.
LONG = {name: Problem(p.name + "_long", p.generator, p.y0, p.action, 4 * p.t1)
        for name, p in PROBLEMS.items()}


def dormand_prince_type(method) -> bool:
    return getattr(METHODS[method], "adaptive", False) and METHODS[method].order >= 5


def assert_order(slope, order, errors, label, upper=0.3):
    """Slope within 0.3 of the order (above it by at most ``upper``)."""
    assert order - 0.3 < slope < order + upper, f"{label}: slope {slope:.2f}, errors {errors}"


@pytest.mark.parametrize("problem", sorted(PROBLEMS))
@pytest.mark.parametrize("method", sorted(METHODS))
def test_order(method, problem):
    expected = METHODS[method].order
    if dormand_prince_type(method):
        # Dormand-Prince and DOP853 have deliberately tiny leading error coefficients
        # and show the next order until round-off (their classical tableaux, run
        # extrinsically on these problems, show the same slopes): allow up to p + 1.
        # A method one order short still fails.
        slope, errors = observed_order(LONG[problem], method)
        assert_order(slope, expected, errors, f"{method} on {problem}", upper=1.0)
    else:
        slope, errors = observed_order(PROBLEMS[problem], method)
        assert_order(slope, expected, errors, f"{method} on {problem}")


@pytest.mark.parametrize("method", ["rkmk4", "rkmk6", "rkmk_kutta3", "lie_euler"])
def test_order_cayley(method):
    slope, errors = observed_order(PROBLEMS["so3_left"], method, coordinates="cayley")
    assert abs(slope - METHODS[method].order) < 0.3, f"slope {slope:.2f}, errors {errors}"


@pytest.mark.parametrize("method", ["rkmk4", "rkmk6"])
def test_order_truncated_dexpinv(method):
    """On the generic SO(3) the Bernoulli series is cut at ad^(p-2): order p survives."""
    base = PROBLEMS["so3_left"]
    generic = Problem("generic", base.generator, base.y0, lf.LeftAction(lf.SO(3)), base.t1)
    slope, errors = observed_order(generic, method)
    assert abs(slope - METHODS[method].order) < 0.3, f"slope {slope:.2f}, errors {errors}"


def test_too_short_dexpinv_loses_order():
    """The test above can fail: keeping only ad^1 in RKMK6 gives order 3, not 6."""

    class Short(lf.RKMK):
        def _truncation(self, system):
            return 1

    base = PROBLEMS["so3_left"]
    slope, _ = observed_order(base, Short(METHODS["rkmk6"].tableau, name="short"))
    assert slope < 4.5
