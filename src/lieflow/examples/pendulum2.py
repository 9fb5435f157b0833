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

import argparse

import numpy as np
from scipy.special import ellipk

from ..groups.so2 import SO2
from ..second_order import solve_second_order
from .example23 import METHODS  # the methods every example compares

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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--t1", type=float, default=T1)
    parser.add_argument("--method", default=None, help="one method (default: a comparison)")
    parser.add_argument("--h", type=float, default=None, help="fixed step (default: several)")
    parser.add_argument("--plot", metavar="FILE", help="write theta(t) and the energy error (PNG)")
    args = parser.parse_args(argv)
    print(__doc__.split("\n\n")[0])
    T = exact_period()
    print(f"theta0 = {THETA0:g} rad, g/L = {GRAVITY / LENGTH:g}, t in [0, {args.t1:g}]; "
          f"exact period {T:.15f} s (linear: {2 * np.pi * np.sqrt(LENGTH / GRAVITY):.6f} s)\n")
    methods = [args.method] if args.method else list(METHODS)
    hs = [args.h] if args.h else [0.04, 0.02, 0.01]
    print(f"{'method':<10} {'h':>6} {'max|E - E0|':>12} {'period error':>13} {'|det R - 1|':>12}")
    runs = {}
    for name in methods:
        for h in hs:
            sol = runs[name, h] = run(name, h, args.t1)
            E = energy(sol)
            det = np.max(np.abs(np.linalg.det(sol.g) - 1.0))
            print(f"{name:<10} {h:>6g} {np.max(np.abs(E - E[0])):>12.2e} {period(sol) - T:>13.2e} "
                  f"{det:>12.1e}")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib.figure import Figure

        sol = runs[args.method or "rkmk4", hs[-1]]
        fig = Figure(figsize=(11, 4.5), layout="constrained")
        ax1, ax2 = fig.subplots(1, 2)
        ax1.plot(sol.t, angle(sol))
        for tc in crossings(sol):
            ax1.axvline(tc, color="grey", lw=0.5)
        ax1.set(xlabel="t (s)", ylabel="theta (rad)",
                title=f"angle (grey: downward crossings; T = {T:.4f} s)")
        ax2.plot(sol.t, energy(sol) - energy(sol)[0])
        ax2.set(xlabel="t (s)", ylabel="E - E0", title="energy error")
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.4)
        fig.suptitle(f"pendulum on SO(2) x| so(2), {sol.method}, h = {hs[-1]:g}")
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
