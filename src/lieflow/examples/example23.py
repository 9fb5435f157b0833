"""Seed Example 23 on SO(3), with the corrected field, and its convergence table.

The note prints ``X(y) = (A y - y^T A) y`` with ``A = 3 sin(y - y^T)`` (sine taken
entrywise), but ``A y - y^T A`` is symmetric, not in so(3) (ERRATA 1). The intended
field is its skew counterpart ``B - B^T`` with ``B = A y`` (equivalently
``A y + y^T A``), so ``y' = hat(xi(y)) y`` with ``xi = vee(A y + y^T A)``: a left
action, advanced by ``y <- exp(u) y``. The note gives no initial value; we use
``y0 = exp((0.3, -0.2, 0.5))``, and integrate over t in [0, 10] as the note does.

Run ``python -m lieflow.examples.example23`` for the table: error
``||log(R_ref^T R)||`` against a DOP853 reference (rtol = atol = 1e-13), observed
order, and the distance from SO(3) (``|det R - 1|``, ``||R^T R - I||``).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.integrate import solve_ivp

from .._backend import namespace
from ..actions import LeftAction
from ..groups import SO3
from ..methods import get_method
from ..solve import solve
from .studies import HS, METHODS, Study, slopes, timed

T1 = 10.0
Y0 = SO3.exp(np.array([0.3, -0.2, 0.5]))
ACTION = LeftAction(SO3)


def generator(t, y):
    """``xi(y) = vee(A y + y^T A)``, ``A = 3 sin(y - y^T)`` (ERRATA 1); ``(3, 3) -> (3,)``.

    NumPy or JAX (the namespace follows ``y``), so it also runs on ``backend="jax"``.
    """
    xp = namespace(y)
    A = 3.0 * xp.sin(y - y.T)
    X = A @ y + y.T @ A
    return xp.asarray([X[2, 1], X[0, 2], X[1, 0]])


def vector_field(t, z):
    """The same ODE on the embedding R^9 (for SciPy): ``y' = hat(xi(y)) y``."""
    y = z.reshape(3, 3)
    return (SO3.hat(generator(t, y)) @ y).ravel()


@functools.lru_cache(maxsize=None)
def reference(t1: float = T1, rtol: float = 1e-13) -> np.ndarray:
    """``R(t1)`` by SciPy DOP853 at rtol = atol = ``rtol`` on the embedding."""
    sol = solve_ivp(vector_field, (0.0, t1), Y0.ravel(), method="DOP853", rtol=rtol, atol=rtol)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1].reshape(3, 3)


def error(R_ref, R) -> float:
    """``||log(R_ref^T R)||``, the angle between the two rotations (seed Section VII-A)."""
    # rk4's R is slightly off SO(3); log of its nearest rotation's part is what the seed reports
    return float(np.linalg.norm(SO3.log(R_ref.T @ R)))


def run(method: str, h: float, t1: float = T1):
    """One fixed-step run; returns ``(R(t1), seconds)``."""
    sol, elapsed = timed(solve, generator, Y0, (0.0, t1), h=h, method=method, action=ACTION)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[-1], elapsed


def orthogonality(R) -> tuple[float, float]:
    """``(|det R - 1|, ||R^T R - I||)``."""
    return abs(np.linalg.det(R) - 1.0), float(np.linalg.norm(R.T @ R - np.eye(3)))


def convergence_table(methods=METHODS, hs=(0.1, 0.05, 0.025, 0.0125, 0.00625), t1: float = T1):
    """Rows ``(method, h, error, observed order, |det R - 1|, ||R^T R - I||, seconds)``."""
    R_ref = reference(t1)
    rows = []
    for name in methods:
        runs = [run(name, h, t1) for h in hs]
        errors = [error(R_ref, R) for R, _ in runs]
        rows += [(name, h, e, order, *orthogonality(R), seconds)
                 for h, e, order, (R, seconds) in zip(hs, errors, slopes(hs, errors), runs)]
    return rows


def study() -> Study:
    """The convergence study of ``lieflow convergence example23``: ``R(10)`` by method and
    step against :func:`reference`, error :func:`error`."""
    return Study(lambda method, h: run(method, h)[0], reference, error, METHODS, HS,
                 "seed Example 23 on SO(3), t in [0, 10]; error ||log(R_ref^T R)||, "
                 "reference DOP853 (rtol = atol = 1e-13)")


def main():
    print(__doc__.split("\n\n")[0])
    print(f"y0 = exp((0.3, -0.2, 0.5)), t in [0, {T1:g}], reference: DOP853 rtol = atol = 1e-13\n")
    header = f"{'method':<10} {'order':>5} {'h':>8} {'error':>10} {'obs.':>6} {'|det R-1|':>10} {'|RtR-I|':>10} {'s':>7}"
    print(header)
    print("-" * len(header))
    for name, h, e, order, det, orth, seconds in convergence_table():
        p = get_method(name).order
        obs = "" if np.isnan(order) else f"{order:6.2f}"
        print(f"{name:<10} {p:>5} {h:>8.5f} {e:>10.2e} {obs:>6} {det:>10.1e} {orth:>10.1e} {seconds:>7.3f}")


if __name__ == "__main__":
    main()
