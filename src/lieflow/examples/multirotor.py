"""Seed Example 2: a multirotor on SE(3), hovering and then flying a climbing turn.

The pose ``q = [[R, p], [0, 1]]`` and the body velocity ``v = (rho, omega)`` (lieflow
orders se(3) translation first) obey

    q' = q hat(v),    I v' = ad_v^T I v + F(t, q, v),

with ``I = diag(m, m, m, Jx, Jy, Jz) = diag(10, 10, 10, 0.5, 0.5, 0.1)``. With
``ad_v = [[hat(omega), hat(rho)], [0, hat(omega)]]``, ``ad_v^T (m rho, J omega) =
(-omega x m rho, -omega x J omega)`` (ERRATA 11), so this is the rigid-body law
``m rho' = -omega x m rho + F1``, ``J omega' = -omega x J omega + F2`` of Example 24.

Axes are NED (``e_z`` points down; altitude is ``-p_z``). The force is the seed's
gravity ``m g R^T e_z`` and thrust ``-T e_z`` (``T > 0`` lifts, ERRATA 11), plus a linear
drag ``-c rho`` (our addition, so that a tilted rotor reaches a steady speed), and the
moment ``F2 = M`` of the propellers. ``T`` and ``M`` come from a simple controller:

* altitude: ``T = m (g + k_h (h_ref - h) + k_hd (h_ref' - h')) / R_zz``;
* attitude: geometric PD on SO(3), ``M = J (-k_R e_R - k_w e_w) + omega x J omega`` with
  ``e_R = vee(R_d^T R)`` (the skew part) and ``e_w = omega - R^T R_d omega_d``;
* references: hover at 10 m altitude, then, blended in by ``s(t) = (1 + tanh(t - 5))/2``
  (smooth, so every method keeps its order), pitch nose-down for forward flight, bank for a
  coordinated turn, yaw at a constant rate and climb at 1 m/s.

``solve_second_order`` integrates it on ``SE(3) x| se(3)`` with ``accel = I^{-1}(ad_v^T I v +
F)``. ``accel`` is also traceable by JAX (``backend="jax"``): its scalar functions take
``math`` for a float time and ``jax.numpy`` for a traced one. Run ``python -m lieflow.examples.multirotor [--t1 T] [--method M] [--h H] [--plot FILE]``.
"""

from __future__ import annotations

import math

import numpy as np

from .._backend import namespace
from ..groups.se3 import SE3
from ..groups.so3 import SO3, cross
from ..plotting import few_ticks, finish, panels
from ..second_order import solve_embedded, solve_second_order
from .studies import (Study, begin_simulation, example_main, print_lines, second_order_study,
                      steps_text, timed)

MASS = 10.0
INERTIA_ROT = np.array([0.5, 0.5, 0.1])
#: Generalised inertia ``diag(m, m, m, Jx, Jy, Jz)`` (seed Example 2), as a vector.
INERTIA = np.concatenate([np.full(3, MASS), INERTIA_ROT])
GRAVITY = 9.81
DRAG = 2.0  # N s/m, linear in the body translational velocity
E3 = np.array([0.0, 0.0, 1.0])

# controller gains: altitude omega_n = 2 rad/s, attitude omega_n = 4 rad/s, both critically damped
K_H, K_HD = 4.0, 4.0
K_R, K_W = 16.0, 8.0

# flight plan
ALTITUDE = 10.0
T_TURN, TAU = 5.0, 1.0   # centre and width of the hover -> turn blend
PITCH = 0.1              # rad, nose down in the turn
YAW_RATE = 0.4           # rad/s
CLIMB = 1.0              # m/s
SPEED = MASS * GRAVITY * math.tan(PITCH) / DRAG   # steady forward speed at that pitch
ROLL = math.atan(SPEED * YAW_RATE / GRAVITY)    # bank of a coordinated turn

T1 = 30.0
Q0 = SE3.exp(np.array([0.0, 0.0, -ALTITUDE, 0.0, 0.0, 0.0]))  # level, 10 m up (NED)
V0 = np.zeros(6)


def _scalar_math(t):
    """``(functions, arrays)`` for time ``t``: ``(math, numpy)`` for a float, which keeps the
    scalar work of every ``accel`` call cheap, else ``jax.numpy`` twice (a traced time)."""
    if isinstance(t, (int, float)):
        return math, np
    xp = namespace(t)
    return xp, xp


def blend(t):
    """``(s, S, s')``: ``s = (1 + tanh((t - T_TURN)/TAU))/2``, ``S = int_0^t s``, ``s' = ds/dt``."""
    m = _scalar_math(t)[0]
    x = (t - T_TURN) / TAU
    th = m.tanh(x)
    # int_0^t s = (t + TAU (log cosh x - log cosh x0)) / 2, with an overflow-free log cosh
    return 0.5 * (1.0 + th), 0.5 * (t + TAU * (_log_cosh(m, x) - _log_cosh(math, -T_TURN / TAU))), \
        0.5 * (1.0 - th * th) / TAU


def _log_cosh(m, x):
    return abs(x) + m.log1p(m.exp(-2.0 * abs(x))) - math.log(2.0)


def euler_rotation(roll, pitch, yaw):
    """``R = Rz(yaw) Ry(pitch) Rx(roll)``, body to NED (aerospace ZYX angles); scalars in."""
    m, xp = _scalar_math(roll)
    cr, sr, cp, sp, cy, sy = (m.cos(roll), m.sin(roll), m.cos(pitch), m.sin(pitch),
                              m.cos(yaw), m.sin(yaw))
    return xp.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def euler_angles(R):
    """``(roll, pitch, yaw)`` of rotation(s) ``(..., 3, 3)``, inverse of :func:`euler_rotation`."""
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return roll, pitch, yaw


def reference(t):
    """Flight plan at ``t``: ``(R_d, omega_d, altitude, climb rate)``.

    ``omega_d`` is the body rate of ``R_d`` from the Euler-angle rates
    (``R_d^T R_d' = hat(omega_d)``).
    """
    m, xp = _scalar_math(t)
    s, S, ds = blend(t)
    roll, pitch, yaw = ROLL * s, -PITCH * s, YAW_RATE * S
    droll, dpitch, dyaw = ROLL * ds, -PITCH * ds, YAW_RATE * s
    sr, cr, sp, cp = m.sin(roll), m.cos(roll), m.sin(pitch), m.cos(pitch)
    omega_d = xp.array([droll - dyaw * sp, dpitch * cr + dyaw * sr * cp, -dpitch * sr + dyaw * cr * cp])
    return euler_rotation(roll, pitch, yaw), omega_d, ALTITUDE + CLIMB * S, CLIMB * s


def controls(t, q, v):
    """Thrust ``T`` (N, along ``-e_z`` of the body) and moment ``M`` (N m, body frame)."""
    R, p = q[:3, :3], q[:3, 3]
    rho, omega = v[:3], v[3:]
    R_d, omega_d, altitude, climb = reference(t)
    # altitude h = -p_z and its rate -e_z . R rho (NED)
    a = K_H * (altitude + p[2]) + K_HD * (climb + R[2] @ rho)
    thrust = MASS * (GRAVITY + a) / R[2, 2]
    E = R_d.T @ R
    e_R = SO3.vee(E)  # vee of the skew part: (E - E^T)/2
    e_w = omega - E.T @ omega_d
    moment = INERTIA_ROT * (-K_R * e_R - K_W * e_w) + cross(omega, INERTIA_ROT * omega)
    return thrust, moment


def force(t, q, v):
    """``F = (m g R^T e_z - T e_z - c rho, M)`` in se(3)* (translation first), NED."""
    thrust, moment = controls(t, q, v)
    R = q[:3, :3]
    return namespace(q, v).concatenate([MASS * GRAVITY * R[2] - thrust * E3 - DRAG * v[:3], moment])


def accel(t, q, v):
    """``v' = I^{-1} (ad_v^T I v + F(t, q, v))``: seed Example 2 solved for ``v'``."""
    return (SE3.ad(v).T @ (INERTIA * v) + force(t, q, v)) / INERTIA


def run(method="rkmk4_opt", h=0.01, t1=T1, formulation="direct", t0=0.0, q0=Q0, v0=V0,
        **options):
    """Flight from ``(q0, v0)`` at ``t0``: a :class:`SecondOrderSolution` on SE(3).

    ``h=None`` with an embedded method and ``rtol``, ``atol`` in ``options`` gives
    adaptive steps (``options`` go to :func:`lieflow.solve_second_order`).
    """
    return solve_second_order(accel, q0, v0, (t0, t1), h=h, group=SE3, method=method,
                              formulation=formulation, **options)


def reference_solution(t1=T1, t0=0.0, q0=Q0, v0=V0, t_eval=None):
    """SciPy DOP853 (rtol = atol = 1e-13) on the embedded system (``q`` as 16 numbers, ``v``)."""
    return solve_embedded(accel, q0, v0, (t0, t1), SE3, t_eval=t_eval)


def pose_error(q_ref, q):
    """``(attitude error ||log(R_ref^T R)||, position error ||p - p_ref||)`` of poses ``(..., 4, 4)``."""
    R_ref, R = q_ref[..., :3, :3], q[..., :3, :3]
    angle = np.linalg.norm(SO3.log(np.swapaxes(R_ref, -1, -2) @ R), axis=-1)
    return angle, np.linalg.norm(q[..., :3, 3] - q_ref[..., :3, 3], axis=-1)


def summary(sol):
    """Printable facts of a flight: final pose, speed and Euler angles, SE(3) defect."""
    R, p = sol.g[-1, :3, :3], sol.g[-1, :3, 3]
    roll, pitch, yaw = euler_angles(R)
    orth = np.max(np.linalg.norm(np.swapaxes(sol.g[:, :3, :3], -1, -2) @ sol.g[:, :3, :3] - np.eye(3),
                                 axis=(-2, -1)))
    return {"position (N, E, D) at t1": np.array2string(p, precision=4),
            "altitude at t1": f"{-p[2]:.4f} m",
            "speed at t1": f"{np.linalg.norm(sol.w[-1, :3]):.4f} m/s",
            "roll, pitch, yaw at t1": f"{roll:.4f}, {pitch:.4f}, {yaw:.4f} rad",
            "max ||R^T R - I|| along the flight": f"{orth:.1e}"}


def draw_flight(sol, path, title: str):
    """3-D path and roll, pitch, yaw against time, saved to ``path``; prints ``wrote PATH``.

    The path is drawn in east, north, altitude axes: NED itself is right-handed, but
    (north, east, altitude) is not, and would mirror the turn.

    Parameters
    ----------
    sol : lieflow.second_order.SecondOrderSolution
        A flight: ``t`` ``(K,)``, poses ``g`` ``(K, 4, 4)``.
    path : str or path-like
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax, ax2) = panels(2, (12, 5), projections=("3d", None))
    enu = sol.g[:, :3, 3][:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    ax.plot(*enu.T)
    ax.scatter(*enu[0], color="green", label="start")
    ax.scatter(*enu[-1], color="red", label="end")
    ax.set(xlabel="east (m)", ylabel="north (m)", zlabel="altitude (m)", title="path")
    ax.view_init(elev=20, azim=-150)
    few_ticks(ax)  # the default crowds the 3-D axes' labels into each other
    ax.legend()
    roll, pitch, yaw = euler_angles(sol.g[:, :3, :3])
    for angle, label in ((roll, "roll"), (pitch, "pitch"), (np.unwrap(yaw), "yaw (unwrapped)")):
        ax2.plot(sol.t, angle, label=label)
    ax2.set(xlabel="t (s)", ylabel="angle (rad)", title="attitude")
    ax2.legend()
    return finish(fig, title, path, dpi=110, announce=True)


def pose_error_text(q_ref, q) -> str:
    """``error against DOP853 at t1: attitude ... rad, position ... m`` of two poses ``(4, 4)``."""
    angle, distance = pose_error(q_ref, q)
    return f"error against DOP853 at t1: attitude {angle:.2e} rad, position {distance:.2e} m"


def fly(doc: str, run_flight, method: str, h: float, t1: float, plot=None,
        calls: str = "accel calls"):
    """Shared head of the aircraft examples' :func:`simulate`: fly, print cost and summary.

    matplotlib is checked first if ``plot`` (a file for the figure) is given.

    Parameters
    ----------
    doc : str
        The example's docstring; its first paragraph is printed as the title.
    run_flight : callable
        ``run_flight(method, h, t1)`` -> a flight (a second-order solution on SE(3)).
    method : str
    h, t1 : float
    plot : str or path-like, optional
    calls : str
        What ``nfev`` counts, for the cost line.

    Returns
    -------
    lieflow.second_order.SecondOrderSolution

    Raises
    ------
    SystemExit
        With the solver's message if the flight failed.
    """
    begin_simulation(doc, plot)
    sol, seconds = timed(run_flight, method, h, t1)
    if not sol.success:
        raise SystemExit(sol.message)
    print(f"{method}, h = {h:g}, t in [0, {t1:g}]: {steps_text(len(sol.t) - 1)}, "
          f"{sol.nfev} {calls}, {seconds:.2f} s")
    print_lines(summary(sol))
    return sol


def study() -> Study:
    """The convergence study of ``lieflow convergence multirotor``: the hover and the first
    half of the blend into the turn, t in [0, T_TURN], against :func:`reference_solution`."""
    return second_order_study(run, reference_solution, T_TURN,
                              f"multirotor on SE(3) x| se(3) (seed Example 2), t in [0, {T_TURN:g}]")


def simulate(t1: float = T1, method: str = "rkmk4_opt", h: float = 0.01, plot=None):
    """Fly, print the summary and the error against DOP853, draw the flight into ``plot``.

    Parameters
    ----------
    t1, h : float
        Final time and fixed step (s).
    method : str
    plot : str or path-like, optional
        Write :func:`draw_flight` to this file (matplotlib is checked first).

    Returns
    -------
    lieflow.second_order.SecondOrderSolution
    """
    sol = fly(__doc__, run, method, h, t1, plot)
    print("  " + pose_error_text(reference_solution(t1).g[-1], sol.g[-1]))
    if plot:
        draw_flight(sol, plot, f"multirotor (seed Example 2), {method}, h = {h:g}")
    return sol


def main(argv=None):
    """``python -m lieflow.examples.multirotor [--t1 T] [--method M] [--h H] [--plot FILE]``."""
    example_main(argv, simulate, __doc__, "write the path and attitude to FILE (PNG)")


if __name__ == "__main__":
    main()
