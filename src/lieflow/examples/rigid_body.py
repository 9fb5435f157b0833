"""The free rigid body on S^2: SO(3) acting on the body angular momentum.

Euler's equations ``m' = m x (I^{-1} m)`` read ``m' = hat(xi(m)) m`` with
``xi(m) = -I^{-1} m``, a left action of SO(3) on R^3 (Hairer-Lubich-Wanner's example:
``I = diag(2, 1, 2/3)``, ``m0 = (cos 1.1, 0, sin 1.1)``). The Casimir ``|m|`` is
conserved by every Lie method to round-off, since each step is a rotation; the energy
``H = sum m_i^2 / (2 I_i)`` is not an invariant of the methods and its error falls at
the method's order.

Run ``python -m lieflow.examples.rigid_body`` for a comparison of methods, or
``lieflow simulate rigid-body`` (:func:`simulate`) and ``lieflow convergence rigid-body``
(:func:`study`).
"""

from __future__ import annotations

import numpy as np

from ..actions import LeftAction
from ..groups import SO3
from ..plotting import curves, ensure_plotting, pair
from ..solve import solve
from .studies import HS, METHODS, Study, distance, report, timed

INERTIA = np.array([2.0, 1.0, 2.0 / 3.0])
M0 = np.array([np.cos(1.1), 0.0, np.sin(1.1)])
ACTION = LeftAction(SO3)
#: m(10) for these data, confirmed with mpmath odefun and DOP853 (REFERENCES 7.1).
M_AT_10 = np.array([0.40706613658804081, 0.28300742681284408, 0.86844916766156164])


def generator(t, m):
    """``xi(m) = -I^{-1} m``, so that ``xi x m = m x I^{-1} m``."""
    return -m / INERTIA


def energy(m):
    """``H = 1/2 sum m_i^2 / I_i``; ``m`` may carry leading axes."""
    return 0.5 * np.sum(m**2 / INERTIA, axis=-1)


def run(method="rkmk4", h=0.1, t1=10.0):
    """Solution of the free rigid body from ``M0``."""
    return solve(generator, M0, (0.0, t1), h=h, method=method, action=ACTION)


def study() -> Study:
    """The convergence study of ``lieflow convergence rigid-body``: ``m(10)`` against the
    published :data:`M_AT_10`, error ``||m - m_ref||``."""
    return Study(lambda method, h: run(method, h).y[-1], lambda: M_AT_10, distance, METHODS, HS,
                 "free rigid body on S^2, t in [0, 10]; reference: the published m(10)")


def simulate(t1: float = 10.0, method: str = "rkmk4", h: float = 0.05, plot=None) -> None:
    """Run :func:`run`, print a summary (final ``m``, energy and Casimir errors), draw it.

    Parameters
    ----------
    t1, h : float
        Final time and fixed step; at ``t1 = 10`` the error against :data:`M_AT_10` is
        printed too.
    method : str
    plot : str or path-like, optional
        Write the components of ``m(t)`` and ``H - H0`` against ``t`` to this file
        (matplotlib is checked first).
    """
    ensure_plotting(plot)
    sol, seconds = timed(run, method, h, t1)
    dH = energy(sol.y) - energy(M0)
    lines = {"m(t1)": np.array2string(sol.y[-1], precision=6),
             "max |H - H0|": f"{np.max(np.abs(dH)):.2e}",
             "max | |m| - 1 |": f"{np.max(np.abs(np.linalg.norm(sol.y, axis=1) - 1)):.1e}"}
    if t1 == 10.0:
        lines["error against the published m(10)"] = f"{distance(M_AT_10, sol.y[-1]):.2e}"
    report("free rigid body on S^2, SO(3) acting on the body angular momentum m", sol, seconds, lines)
    if plot:
        def components(ax):
            curves(ax, sol.t, sol.y, ("m1", "m2", "m3"), xlabel="t", ylabel="m(t)",
                   title="body angular momentum")

        def energy_error(ax):
            ax.plot(sol.t, dH)
            ax.set(xlabel="t", ylabel="H - H0", title="energy error")

        pair(plot, f"free rigid body, {sol.method}, h = {h:g}", components, energy_error)


def main(t1: float = 10.0, hs=(0.2, 0.1, 0.05)):
    print(__doc__.split("\n\n")[0])
    H0 = energy(M0)
    print(f"\nt in [0, {t1:g}]; error against the published m(10)")
    print(f"{'method':<10} {'h':>6} {'|m-m_ref|':>10} {'max|dH|':>10} {'max| |m|-1 |':>13}")
    for method in ("lie_euler", "rkmk4", "rkmk4_opt", "cf4", "rkmk6", "rk4"):
        for h in hs:
            sol = run(method, h, t1)
            err = np.linalg.norm(sol.y[-1] - M_AT_10) if t1 == 10.0 else np.nan
            dH = np.max(np.abs(energy(sol.y) - H0))
            dm = np.max(np.abs(np.linalg.norm(sol.y, axis=-1) - 1.0))
            print(f"{method:<10} {h:>6.3f} {err:>10.2e} {dH:>10.2e} {dm:>13.1e}")


if __name__ == "__main__":
    main()
