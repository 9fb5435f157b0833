"""The planar pendulum ``theta'' = -(g/L) sin(theta)`` as a second-order system on SO(2) x| so(2).

The configuration is the rotation ``R = exp(theta)`` (so ``sin theta = R[1, 0]``), the
velocity ``w = theta'`` (shape ``(1,)``), and ``R' = R hat(w)``, ``w' = -(g/L) R[1, 0]``:
:func:`lieflow.solve_second_order` on ``SO(2) x| so(2)``. SO(2) is abelian, so here the
semidirect and the direct product coincide; the example checks the second-order
machinery against two exact facts:

* the energy ``E = w^2/2 - (g/L) cos(theta)`` is constant; the methods keep it to their
  order (they are not symplectic, so it drifts slowly);
* the period from rest at ``theta0`` is ``4 sqrt(L/g) K(k)``, ``k = sin(theta0/2)``.
  SciPy's ``ellipk`` takes the parameter ``m = k^2``, not the modulus ``k``.

The measured period is the mean spacing of the downward zero crossings of ``theta``,
each located by the cubic Hermite interpolant of ``theta`` and ``theta' = w`` over its
step (accurate to ``O(h^4)``, as the integration is).
Run ``python -m lieflow.examples.pendulum2 [--t1 T] [--method M] [--h H] [--plot FILE]``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ellipk

from ..groups.so2 import SO2
from ..plotting import pair
from ..second_order import solve_embedded, solve_second_order
from .studies import METHODS, Study, begin_simulation, example_main, second_order_study

GRAVITY = 9.81
LENGTH = 1.0
THETA0 = 2.0  # rad, from rest: far from the linear regime (the period is 1.35 linear periods)
T1 = 20.0


def accel(t, R, w):
    """``theta'' = -(g/L) sin(theta)``, with ``sin(theta) = R[1, 0]``."""
    return np.array([-(GRAVITY / LENGTH) * R[1, 0]])


def exact_period(theta0=THETA0):
    """``4 sqrt(L/g) K(m)`` with ``m = sin^2(theta0/2)`` (scipy's parameter convention)."""
    return 4.0 * np.sqrt(LENGTH / GRAVITY) * ellipk(np.sin(theta0 / 2.0) ** 2)


def energy(sol):
    """``E = w^2/2 - (g/L) cos(theta)`` along a solution, shape ``(K,)``."""
    return 0.5 * sol.w[:, 0] ** 2 - (GRAVITY / LENGTH) * sol.g[:, 0, 0]


def angle(sol):
    """``theta`` in ``(-pi, pi]`` along a solution."""
    return SO2.log(sol.g)[:, 0]


def run(method="rkmk4", h=0.01, t1=T1, theta0=THETA0):
    """The pendulum released from rest at ``theta0``."""
    return solve_second_order(accel, SO2.exp(np.array([theta0])), np.zeros(1), (0.0, t1), h=h,
                              group=SO2, method=method)


def crossings(sol):
    """Times where ``theta`` falls through 0, from the cubic Hermite interpolant per step."""
    theta, w, t = angle(sol), sol.w[:, 0], sol.t
    times = []
    for k in np.flatnonzero((theta[:-1] > 0) & (theta[1:] <= 0) & (w[:-1] < 0)):
        dt = t[k + 1] - t[k]
        y0, y1, d0, d1 = theta[k], theta[k + 1], w[k] * dt, w[k + 1] * dt
        # p(s) = Hermite cubic on s in [0, 1] with p(0) = y0, p(1) = y1, p' = d0, d1
        roots = np.roots([2 * y0 + d0 - 2 * y1 + d1, -3 * y0 - 2 * d0 + 3 * y1 - d1, d0, y0])
        s = [r.real for r in roots if abs(r.imag) < 1e-12 and -1e-12 <= r.real <= 1 + 1e-12]
        times.append(t[k] + dt * min(s, key=lambda r: abs(r - y0 / (y0 - y1))))
    return np.array(times)


def period(sol):
    """Mean period between the first and last downward zero crossings; NaN with fewer than
    two (a run shorter than a period, or a method so inaccurate that the pendulum goes over
    the top)."""
    times = crossings(sol)
    return (times[-1] - times[0]) / (len(times) - 1) if len(times) >= 2 else np.nan


def reference_solution(t1: float = T1, t_eval=None):
    """SciPy DOP853 (rtol = atol = 1e-13) on the embedded system from rest at ``THETA0``."""
    return solve_embedded(accel, SO2.exp(np.array([THETA0])), np.zeros(1), (0.0, t1), SO2,
                          t_eval=t_eval)


def study() -> Study:
    """The convergence study of ``lieflow convergence pendulum2``: ``(R, w)`` at ``T1``
    against :func:`reference_solution`."""
    return second_order_study(run, reference_solution, T1,
                              f"pendulum on TSO(2), theta0 = {THETA0:g}, t in [0, {T1:g}]")


def _table(methods, hs, t1: float, T: float) -> dict:
    """Print energy drift, period error and ``|det R - 1|`` per run; ``{(method, h): sol}``."""
    print(f"{'method':<10} {'h':>6} {'max|E - E0|':>12} {'period error':>13} {'|det R - 1|':>12}")
    runs = {}
    for name in methods:
        for h in hs:
            sol = runs[name, h] = run(name, h, t1)
            E = energy(sol)
            det = np.max(np.abs(np.linalg.det(sol.g) - 1.0))
            print(f"{name:<10} {h:>6g} {np.max(np.abs(E - E[0])):>12.2e} {period(sol) - T:>13.2e} "
                  f"{det:>12.1e}")
    return runs


def draw(sol, path, T: float, h: float):
    """``theta(t)`` with its downward crossings, and the energy error, saved to ``path``."""
    def angles(ax):
        ax.plot(sol.t, angle(sol))
        for tc in crossings(sol):
            ax.axvline(tc, color="grey", lw=0.5)
        ax.set(xlabel="t (s)", ylabel="theta (rad)",
               title=f"angle (grey: downward crossings; T = {T:.4f} s)")

    def energy_error(ax):
        ax.plot(sol.t, energy(sol) - energy(sol)[0])
        ax.set(xlabel="t (s)", ylabel="E - E0", title="energy error")

    return pair(path, f"pendulum on SO(2) x| so(2), {sol.method}, h = {h:g}", angles,
                energy_error, dpi=110)


def simulate(t1: float = T1, method=None, h=None, plot=None) -> dict:
    """Print the energy drift and period error of a run or a comparison; draw one run.

    Parameters
    ----------
    t1 : float
        Final time.
    method : str, optional
        One method (default: every method of :data:`METHODS`).
    h : float, optional
        One fixed step (default: 0.04, 0.02 and 0.01).
    plot : str or path-like, optional
        Write :func:`draw` of ``method`` (default rkmk4) at the smallest step to this
        file (matplotlib is checked first).

    Returns
    -------
    dict
        ``{(method, h): SecondOrderSolution}``.
    """
    begin_simulation(__doc__, plot)
    T = exact_period()
    print(f"theta0 = {THETA0:g} rad, g/L = {GRAVITY / LENGTH:g}, t in [0, {t1:g}]; "
          f"exact period {T:.15f} s (linear: {2 * np.pi * np.sqrt(LENGTH / GRAVITY):.6f} s)\n")
    hs = [h] if h else [0.04, 0.02, 0.01]
    runs = _table([method] if method else list(METHODS), hs, t1, T)
    if plot:
        draw(runs[method or "rkmk4", hs[-1]], plot, T, hs[-1])
    return runs


def main(argv=None):
    """``python -m lieflow.examples.pendulum2 [--t1 T] [--method M] [--h H] [--plot FILE]``."""
    example_main(argv, simulate, __doc__, "write theta(t) and the energy error (PNG)")


if __name__ == "__main__":
    main()
