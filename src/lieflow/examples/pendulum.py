"""Seed Example 1: a unit pendulum on S^1, moved by SO(2).

The point ``s = (x, y)`` on the unit circle obeys ``s' = hat(omega(t, s)) s`` (a left
action of SO(2), ``hat(omega) = [[0, -omega], [omega, 0]]``).

* Unit speed, ``omega = 1``: the exact solution is the rotation (2) of the note,
  ``s(t) = (cos t x0 - sin t y0, sin t x0 + cos t y0)``; every Lie method is exact.
* A state- and time-dependent speed ``omega = 1 + 0.5 x + 0.3 sin t``: compared with a
  SciPy DOP853 reference (rtol = atol = 1e-13) on R^2. The Lie methods keep
  ``|s| = 1`` to round-off; classical RK4 on R^2 does not.

Run ``python -m lieflow.examples.pendulum`` for a comparison of methods, or
``lieflow simulate pendulum`` (:func:`simulate`) and ``lieflow convergence pendulum``
(:func:`study`).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..actions import LeftAction
from ..groups import SO2
from ..plotting import curves, ensure_plotting, pair
from ..solve import solve
from .studies import HS, METHODS, Study, distance, report, timed

S0 = np.array([1.0, 0.0])
ACTION = LeftAction(SO2)


def unit_speed(t, s):
    """``omega = 1``: seed eq. (2)."""
    return np.array([1.0])


def exact_unit_speed(t, s0=S0):
    """The rotation (2) of the note applied to ``s0``."""
    c, s = np.cos(t), np.sin(t)
    return np.array([c * s0[0] - s * s0[1], s * s0[0] + c * s0[1]])


def varying_speed(t, s):
    """``omega = 1 + 0.5 x + 0.3 sin t``: curved and non-autonomous."""
    return np.array([1.0 + 0.5 * s[0] + 0.3 * np.sin(t)])


def reference(t1: float) -> np.ndarray:
    """DOP853 on R^2 for :func:`varying_speed`."""
    def rhs(t, s):
        w = varying_speed(t, s)[0]
        return np.array([-w * s[1], w * s[0]])

    return solve_ivp(rhs, (0.0, t1), S0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]


def run(method: str = "rkmk4", h: float = 0.05, t1: float = 10.0):
    """:func:`varying_speed` from ``S0`` over ``[0, t1]``: a solution with ``y`` ``(K, 2)``."""
    return solve(varying_speed, S0, (0.0, t1), h=h, method=method, action=ACTION)


def study() -> Study:
    """The convergence study of ``lieflow convergence pendulum``: ``s(10)`` against
    :func:`reference`, error ``||s - s_ref||``."""
    return Study(lambda method, h: run(method, h, 10.0).y[-1], lambda: reference(10.0), distance,
                 METHODS, HS, "seed Example 1 on S^1, omega = 1 + 0.5 x + 0.3 sin t, "
                 "t in [0, 10]; reference DOP853 (rtol = atol = 1e-13)")


def simulate(t1: float = 10.0, method: str = "rkmk4", h: float = 0.05, plot=None) -> None:
    """Run :func:`run`, print a summary (final state, error, distance from S^1), draw it.

    Parameters
    ----------
    t1, h : float
        Final time and fixed step.
    method : str
    plot : str or path-like, optional
        Write the components of ``s(t)`` and ``|s| - 1`` against ``t`` to this file
        (matplotlib is checked first).
    """
    ensure_plotting(plot)
    sol, seconds = timed(run, method, h, t1)
    radius = np.linalg.norm(sol.y, axis=1)
    report("pendulum on S^1 (seed Example 1), SO(2) acting on s = (x, y)", sol, seconds, {
        "s(t1)": np.array2string(sol.y[-1], precision=6),
        "error against DOP853": f"{distance(reference(t1), sol.y[-1]):.2e}",
        "max | |s| - 1 |": f"{np.max(np.abs(radius - 1)):.1e}"})
    if plot:
        def components(ax):
            curves(ax, sol.t, sol.y, ("x", "y"), xlabel="t", ylabel="s(t)",
                   title="position on the circle")

        def defect(ax):
            ax.plot(sol.t, radius - 1)
            ax.set(xlabel="t", ylabel="|s| - 1", title="distance from S^1")

        pair(plot, f"pendulum, {sol.method}, h = {h:g}", components, defect)


def main(t1: float = 10.0, hs=(0.2, 0.1, 0.05, 0.025)):
    print(__doc__.split("\n\n")[0])
    exact = exact_unit_speed(t1)
    sol = solve(unit_speed, S0, (0.0, t1), h=0.1, method="rkmk4", action=ACTION)
    print(f"\nomega = 1, rkmk4, h = 0.1: |s(T) - exact| = {np.linalg.norm(sol.y[-1] - exact):.1e}")
    ref = reference(t1)
    print(f"\nomega = 1 + 0.5 x + 0.3 sin t, t in [0, {t1:g}]")
    print(f"{'method':<10} {'h':>6} {'error':>10} {'| |s|-1 |':>10}")
    for method in ("lie_euler", "rkmk4", "rkmk4_opt", "cf4", "rk4"):
        for h in hs:
            s = solve(varying_speed, S0, (0.0, t1), h=h, method=method, action=ACTION).y[-1]
            print(f"{method:<10} {h:>6.3f} {np.linalg.norm(s - ref):>10.2e} {abs(np.linalg.norm(s) - 1):>10.1e}")


if __name__ == "__main__":
    main()
