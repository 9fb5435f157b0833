"""One way to fit and judge convergence slopes, for every test that fits one.

``log_slope`` is the least-squares slope of ``log(y)`` against ``log(x)``;
``observed_order`` runs a method at a sequence of step counts and fits the order from
the errors inside a window (the asymptotic range, above the reference's accuracy);
``assert_order`` judges a slope against a stated order with an :class:`Allowance`,
and :data:`ALLOWANCES` names the methods that get more than the default, and why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Allowance:
    """A fitted order must lie in ``(p - lower, p + upper)`` for a stated order ``p``.

    ``long``: fit on the problem's four times longer interval, so that more halvings fit
    between the pre-asymptotic range and the reference's accuracy.
    """

    lower: float = 0.3
    upper: float = 0.3
    long: bool = False
    why: str = "the testing policy (ARCHITECTURE.md): the slope within 0.3 of the stated order"


#: Methods allowed more than the default :class:`Allowance`, by registered name. A method
#: one order short still fails every entry (``lower`` stays 0.3).
ALLOWANCES = {
    "rkmk45": Allowance(upper=1.0, long=True, why=(
        "Dormand-Prince's deliberately tiny leading error coefficient: the slope shows "
        "the next order (6) until round-off, as the classical tableau does extrinsically")),
    "rkmk87": Allowance(upper=1.0, long=True, why=(
        "DOP853's tiny leading error coefficient: the next order shows until round-off, "
        "as the classical tableau does extrinsically")),
}


def allowance(name) -> Allowance:
    """The :class:`Allowance` of a method name (the default for unlisted ones)."""
    return ALLOWANCES.get(name, Allowance())


def log_slope(x, y) -> float:
    """Least-squares slope of ``log(y)`` against ``log(x)``: ``y ~ C x^slope``."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def observed_order(error, ns, window, fit=3):
    """The order ``-slope`` of ``log(error(n))`` against ``log(n)``, and the errors fitted.

    ``error(n)`` runs for the increasing step counts ``ns``, stopping at the first error
    below ``window[0]`` (the reference's accuracy, or round-off); the fit takes the
    ``fit`` finest ``n`` whose errors lie inside ``window``, and there must be that many.
    """
    inside = []
    for n in ns:
        e = error(n)
        if e < window[0]:
            break
        if e < window[1]:
            inside.append((n, e))
    assert len(inside) >= fit, f"only {len(inside)} errors in the window {window}: {inside}"
    fitted_ns, errors = np.array(inside[-fit:]).T
    return -log_slope(fitted_ns, errors), errors


def assert_order(slope, order, label, errors=(), allow=Allowance()):
    """``order - allow.lower < slope < order + allow.upper``, with the errors on failure."""
    assert order - allow.lower < slope < order + allow.upper, (
        f"{label}: slope {slope:.2f}, stated order {order} "
        f"(-{allow.lower}, +{allow.upper}); errors {np.asarray(errors)}")
