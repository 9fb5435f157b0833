"""Seed Example 24: the multirotor of Example 2 in momentum form on SE(3) x| se(3).

Example 24 writes the vehicle as ``P' = R v``, ``m v' = -omega x m v + F1``,
``R' = R hat(omega)``, ``J omega' = -omega x J omega + F2``, and integrates it on
``SE(3) x| se(3)`` with the state ``(x, z)``: the pose ``x = [[R, P], [0, 1]]`` and the
body *momentum* ``z = mu = I v = (m v, J omega)`` (translation first), not the velocity.

The momentum obeys the coadjoint law ``mu' = ad*_a mu + F = ad_a^T mu + F`` with
``a = I^{-1} mu`` the body velocity (ERRATA 10 and 11). Packed left-trivialised,
``M = [[x, x hat(mu)], [0, x]]``, and ``M' = M hat_TG((a, b))`` holds exactly when
``x' = x hat(a)`` and ``mu' = b - [a, mu]`` (product rule, Table I), so the generator is

    (a, b) = (I^{-1} mu,  (ad_a + ad_a^T) mu + F),

where ``(ad_a + ad_a^T) mu = (rho x J omega, 0)``. The seed's ``mu' = ad_{-a} mu + b``
with ``b = F`` would drop this term: that is the spurious ``J omega x v`` of ERRATA 10.

This is a second formulation of the same physics, with a different state on the
bundle (momentum, not velocity) and a generator that is not ``(w, accel)``; it is
integrated by :func:`lieflow.solve.solve` with ``SE(3) x| se(3)`` acting on itself. It
reproduces :mod:`.multirotor` (same force and controller) to the integration error.
Run ``python -m lieflow.examples.suav [--t1 T] [--method M] [--h H] [--plot FILE]``.
"""

from __future__ import annotations

import numpy as np

from ..groups.se3 import SE3
from ..second_order import SecondOrderSolution, TangentBundle
from ..solve import solve
from . import multirotor
from .studies import Study, example_main, second_order_study

INERTIA = multirotor.INERTIA
#: SE(3) x| se(3), left trivialised, acting on itself from the right.
BUNDLE = TangentBundle(SE3, side="left", formulation="semidirect")


def generator(t, y):
    """``(a, b) = (I^{-1} mu, (ad_a + ad_a^T) mu + F(t, x, a))`` at the packed state ``y`` ``(8, 8)``."""
    x, mu = BUNDLE.unpack(y)
    a = mu / INERTIA
    ad = SE3.ad(a)
    return BUNDLE.join(a, (ad + ad.T) @ mu + multirotor.force(t, x, a))


def run(method="rkmk4_opt", h=0.01, t1=multirotor.T1, t0=0.0, q0=multirotor.Q0, v0=multirotor.V0):
    """Fixed-step flight; ``g`` are the poses, ``w = I^{-1} mu`` the body velocities."""
    sol = solve(generator, BUNDLE.pack(q0, INERTIA * v0), (t0, t1), h=h, method=method,
                action=BUNDLE.action)
    q, mu = BUNDLE.unpack(sol.y)
    return SecondOrderSolution.from_solution(sol, q, mu / INERTIA, "momentum")


def agreement(a, b):
    """``(max attitude difference (rad), max position difference (m))`` of two flights on one grid."""
    angle, distance = multirotor.pose_error(a.g, b.g)
    return float(np.max(angle)), float(np.max(distance))


def study() -> Study:
    """The convergence study of ``lieflow convergence suav``: as :func:`multirotor.study`,
    against the velocity form's DOP853 reference."""
    return second_order_study(run, multirotor.reference_solution, multirotor.T_TURN,
                              "sUAV in momentum form (seed Example 24), "
                              f"t in [0, {multirotor.T_TURN:g}]")


def simulate(t1: float = multirotor.T1, method: str = "rkmk4_opt", h: float = 0.01, plot=None):
    """:func:`multirotor.simulate` in momentum form (same parameters, same return): also
    prints the velocity form's error and the largest gap between the two flights."""
    sol = multirotor.fly(__doc__, run, method, h, t1, plot, calls="generator calls")
    ref = multirotor.reference_solution(t1)
    velocity = multirotor.run(method, h, t1)
    for name, flight in (("momentum form (this example)", sol), ("velocity form (multirotor)", velocity)):
        print(f"  {name}: {multirotor.pose_error_text(ref.g[-1], flight.g[-1])}")
    angle, distance = agreement(sol, velocity)
    print(f"  the two formulations differ by at most {angle:.2e} rad and {distance:.2e} m along the flight")
    if plot:
        multirotor.draw_flight(sol, plot, f"sUAV on SE(3) x| se(3) (seed Example 24), {method}, "
                               f"h = {h:g}")
    return sol


def main(argv=None):
    """``python -m lieflow.examples.suav [--t1 T] [--method M] [--h H] [--plot FILE]``."""
    example_main(argv, simulate, __doc__, "write the path and attitude to FILE (PNG)")


if __name__ == "__main__":
    main()
