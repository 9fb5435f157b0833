"""A rigid spacecraft tumbling about its intermediate axis (the Dzhanibekov flip), on S^3 or SO(3).

The attitude ``g`` (a unit quaternion ``q``, ``(4,)``, scalar last ``(x, y, z, w)``, with
``lf.S3``; a rotation matrix ``R``, ``(3, 3)``, with ``lf.SO3``) and the body angular
velocity ``w`` (rad/s, ``(3,)``) obey

``g' = g hat(w)`` (body rates: ``q' = q (w/2, 0)``, ``R' = R hat(w)``) and
``I w' = (I w) x w + tau`` (Euler's equations in the body frame),

integrated by :func:`lieflow.solve_second_order` with ``rates="body"``. Data: ``I =
diag(10, 20, 30)`` kg m^2, ``w0 = (0.1, 2.0, 0.05)`` rad/s (nearly a spin about the
intermediate axis, which is unstable: ``w_2`` flips sign every half period), ``g0`` the
identity.

**Frames.** The attitude maps body to inertial coordinates, ``v_N = R(g) v_B``. The
inertial frame N is centred at the Earth, ``x_N`` through the spacecraft at ``t = 0``,
``z_N`` along the orbit normal, ``y_N = z_N x x_N`` along the velocity at ``t = 0``.

**Torques.** ``torque="none"``: free motion, which conserves the energy ``E = w . I w / 2``
(J) and ``|L| = |I w|`` (kg m^2/s). ``torque="gravity-gradient"``: a circular orbit of
altitude 500 km (orbital rate ``n = sqrt(mu / r^3)``, about 1.107e-3 rad/s), the
spacecraft at ``r (cos nt, sin nt, 0)`` in N; the nadir unit vector (towards the Earth's
centre) is ``c_N = -(cos nt, sin nt, 0)`` in N and ``c = R(g)^T c_N`` in the body frame,
and ``tau = 3 n^2 c x (I c)`` (N m); nothing simple is conserved.

**Closed-form period** (:func:`closed_form_period`). With ``I1 < I2 < I3``, ``2E = w . I w``,
``L^2 = |I w|^2``, ``A = (I3 - I2)(L^2 - 2E I1)`` and ``B = (I2 - I1)(2E I3 - L^2)``, the
body rates are Jacobi elliptic functions of ``lambda t`` with
``lambda^2 = max(A, B) / (I1 I2 I3)`` and modulus ``k^2 = min(A, B) / max(A, B)``
(Landau & Lifshitz, *Mechanics*, 3rd ed., Section 37, eqs. (37.8)-(37.12), with axes 1
and 3 exchanged when ``L^2 < 2E I2``, the case here: the rates circulate about axis 1,
``w_1 ~ dn``, ``w_2 ~ sn``, ``w_3 ~ cn``). ``sn`` and ``cn`` have period ``4 K(k)``, so
the rates have period ``T = 4 K(k) / lambda`` = 17.5655... s, two flips of ``w_2`` per
period. :func:`measured_period` reads ``T`` off a solution from the upward zero
crossings of ``w_3`` (:data:`RATE_CROSSING`, located by ``events=`` on the dense output).

Run ``lieflow simulate spacecraft [--t1 T] [--method M] [--h H] [--plot FILE]`` (on S^3)
or ``python -m lieflow.examples.spacecraft [--group SO3] ...``.
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
from scipy.special import ellipk

from .._backend import namespace
from ..groups.s3 import S3
from ..groups.so3 import SO3, cross
from ..methods import get_method
from ..plotting import curves, finish, panels
from ..second_order import solve_embedded, solve_second_order
from .example23 import error as rotation_angle
from .free_rigid_body import euler, orthogonality
from .studies import Study, begin_simulation, example_main, report, second_order_study, timed

#: Principal moments of inertia (kg m^2), body axes 1, 2, 3.
INERTIA = np.array([10.0, 20.0, 30.0])
#: Initial body angular velocity (rad/s): close to the intermediate axis.
W0 = np.array([0.1, 2.0, 0.05])
#: The configuration groups by name.
GROUPS = {"S3": S3, "SO3": SO3}
#: Gravitational parameter of the Earth (m^3/s^2), its radius (m), the orbit's altitude (m).
EARTH_MU, EARTH_RADIUS, ALTITUDE = 3.986004418e14, 6.378137e6, 500e3
#: Orbital rate ``n = sqrt(mu / r^3)`` of the circular orbit (rad/s).
ORBIT_RATE = float(np.sqrt(EARTH_MU / (EARTH_RADIUS + ALTITUDE) ** 3))
#: Default horizon (s) and fixed step (s) of :func:`run` and :func:`simulate`.
T1, H = 100.0, 0.01
#: Runs of at least this many steps show a progress bar (on a terminal).
PROGRESS_STEPS = 50_000


def group_of(group):
    """``lf.S3`` or ``lf.SO3`` from itself or its name (``"S3"``, ``"SO3"``)."""
    if isinstance(group, str):
        if group not in GROUPS:
            raise ValueError(f"group must be one of {tuple(GROUPS)}; got {group!r}")
        return GROUPS[group]
    return group


def _attitude_group(g):
    """The group of an attitude ``g``: ``S3`` for ``(..., 4)``, ``SO3`` for ``(..., 3, 3)``."""
    return S3 if g.shape[-1] == 4 else SO3


def body_nadir(t, g):
    """The nadir unit vector in the body frame, ``c = R(g)^T c_N``, ``(3,)``.

    ``c_N = -(cos nt, sin nt, 0)`` in the inertial frame (module docstring); ``t`` in s,
    ``g`` a quaternion ``(4,)`` or a rotation matrix ``(3, 3)`` (NumPy or JAX).
    """
    xp = namespace(t, g)
    phase = ORBIT_RATE * t
    c_inertial = xp.asarray([-xp.cos(phase), -xp.sin(phase), 0.0 * phase])
    G = _attitude_group(g)
    return G.act_on_vector(G.inverse(g), c_inertial)


def gravity_gradient_torque(t, g):
    """``tau = 3 n^2 c x (I c)`` (N m, body frame, ``(3,)``) with ``c`` from :func:`body_nadir`."""
    c = body_nadir(t, g)
    return 3.0 * ORBIT_RATE**2 * cross(c, INERTIA * c)


def torque_free(t, g, w):
    """``w' = I^{-1} ((I w) x w)`` (rad/s^2, ``(3,)``): Euler's equations, no torque."""
    return euler(INERTIA, w)


def gravity_gradient(t, g, w):
    """``w' = I^{-1} ((I w) x w + tau)`` with :func:`gravity_gradient_torque` (rad/s^2)."""
    return euler(INERTIA, w, gravity_gradient_torque(t, g))


#: ``accel`` by torque model.
ACCELS = {"none": torque_free, "gravity-gradient": gravity_gradient}


def rate_crossing(t, g, w):
    """``w_3`` (rad/s): an event that fires upward once per period of the body rates."""
    return w[2]


rate_crossing.direction = 1.0
#: The events that :func:`measured_period` reads.
RATE_CROSSING = (rate_crossing,)


def initial_attitude(group):
    """The identity of ``group`` (a name or the group): ``(4,)`` on S^3, ``(3, 3)`` on SO(3)."""
    return group_of(group).identity()


def _accel(torque, t1, h, progress):
    """``(accel, bar)``: the torque model's ``accel``, wrapped to advance a tqdm bar of
    simulated time when ``progress`` and the run is long (``bar`` None otherwise)."""
    accel = ACCELS[torque]
    if not progress or t1 < PROGRESS_STEPS * (h or 0.1):
        return accel, None
    from tqdm import tqdm

    bar = tqdm(total=t1, desc=f"spacecraft ({torque})", unit="s", disable=None)

    def tracked(t, g, w):
        if t > bar.n:
            bar.update(t - bar.n)
        return accel(t, g, w)

    return tracked, bar


def run(group="S3", method="rkmk4", h=H, t1=T1, torque="none", formulation="direct",
        progress=False, **options):
    """The spacecraft from ``(g0, w0)`` over ``[0, t1]``.

    Parameters
    ----------
    group : {"S3", "SO3"} or LieGroup
        Attitudes as unit quaternions (scalar last) or rotation matrices.
    method : str
        A lieflow method; adaptive ones (``"rkmk45"``, ``"rkmk87"``) with ``h=None``.
    h, t1 : float
        Fixed step (s; None for adaptive steps) and final time (s).
    torque : {"none", "gravity-gradient"}
        The torque model (module docstring).
    formulation : {"direct", "semidirect"}
        Default ``"direct"`` (``G x R^3``): here cheaper per step than ``"semidirect"``
        and with a smaller error constant (figures in ``benchmarks/README.md``, attitude).
    progress : bool
        Show a tqdm bar of simulated time on runs of at least :data:`PROGRESS_STEPS`
        steps, when stderr is a terminal (not with ``backend="jax"``).
    **options
        Passed to :func:`lieflow.solve_second_order` (``rtol``, ``atol``, ``events``,
        ``dense_output``, ``backend``, ...).

    Returns
    -------
    SecondOrderSolution
        ``g`` ``(K, 4)`` or ``(K, 3, 3)``, ``w`` ``(K, 3)`` body rates, ``t`` ``(K,)``.
    """
    G = group_of(group)
    accel, bar = _accel(torque, t1, h, progress)
    try:
        return solve_second_order(accel, initial_attitude(G), W0, (0.0, t1), h=h, group=G,
                                  method=method, formulation=formulation, **options)
    finally:
        if bar is not None:
            bar.close()


def reference_solution(t1=T1, torque="none", group="S3", t_eval=None):
    """SciPy DOP853 (rtol = atol = 1e-13) on the embedded system (``g`` as 4 or 9 numbers)."""
    G = group_of(group)
    return solve_embedded(ACCELS[torque], initial_attitude(G), W0, (0.0, t1), G, t_eval=t_eval)


def energy(sol):
    """Kinetic energy ``E = w . I w / 2`` (J), ``(K,)``, along a solution."""
    w = np.asarray(sol.w)
    return 0.5 * np.sum(INERTIA * w * w, axis=-1)


def momentum_norm(sol):
    """``|L| = |I w|`` (kg m^2/s), ``(K,)``: conserved by the torque-free motion."""
    return np.linalg.norm(INERTIA * np.asarray(sol.w), axis=-1)


def as_matrix(g):
    """Attitudes ``(..., 4)`` (quaternions, through ``S3.to_matrix``) or ``(..., 3, 3)``
    as rotation matrices (body to inertial), ``(..., 3, 3)`` NumPy arrays."""
    g = np.asarray(g)
    return S3.to_matrix(g) if g.shape[-1] == 4 else g


def attitude_error(g_ref, g) -> float:
    """The angle (rad) between two attitudes (quaternions or matrices), ``||log(R_ref^T R)||``."""
    return rotation_angle(as_matrix(g_ref), as_matrix(g))


def euler_angles(sol):
    """ZYX Euler angles (rad), ``(K, 3)`` = (yaw, pitch, roll), via SciPy.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (intrinsic z-y'-x'', SciPy's ``as_euler("ZYX")``)
    of the body-to-inertial attitude, from ``lf.S3.to_scipy`` or ``lf.SO3.to_scipy``.
    """
    g = np.asarray(sol.g)
    return _attitude_group(g).to_scipy(g).as_euler("ZYX")


def unit_defect(sol) -> float:
    """Distance from the group: ``max | |q| - 1 |`` on S^3, ``max ||R^T R - I||`` on SO(3)."""
    g = np.asarray(sol.g)
    if g.shape[-1] == 4:
        return float(np.max(np.abs(np.linalg.norm(g, axis=-1) - 1.0)))
    return orthogonality(sol)


def closed_form_period(inertia=INERTIA, w0=W0) -> float:
    """The period ``4 K(k) / lambda`` (s) of the torque-free body rates (module docstring).

    Parameters
    ----------
    inertia : (3,) array
        Distinct principal moments (kg m^2), any order.
    w0 : (3,) array
        Body angular velocity (rad/s), not a pure spin about the intermediate axis.

    Returns
    -------
    float
    """
    order = np.argsort(inertia)
    moments, w = np.asarray(inertia, float)[order], np.asarray(w0, float)[order]
    I1, I2, I3 = moments
    two_e, l2 = np.sum(moments * w * w), np.sum((moments * w) ** 2)
    a, b = (I3 - I2) * (l2 - two_e * I1), (I2 - I1) * (two_e * I3 - l2)
    rate = np.sqrt(max(a, b) / (I1 * I2 * I3))
    return float(4.0 * ellipk(min(a, b) / max(a, b)) / rate)


#: The closed-form period of the body rates from ``W0`` (s).
PERIOD = closed_form_period()


def _hermite_crossings(t, f, df):
    """Upward zeros of ``f`` between samples: cubic Hermite on ``(t, f, df)`` ``(K,)``,
    four Newton steps from the chord's zero (fourth-order accurate in the spacing)."""
    k = np.flatnonzero((f[:-1] < 0.0) & (f[1:] >= 0.0))
    h, f0, f1 = t[k + 1] - t[k], f[k], f[k + 1]
    d0, d1 = df[k] * h, df[k + 1] * h
    s = -f0 / (f1 - f0)  # in [0, 1]; p(s) below is the Hermite cubic, dp its derivative
    for _ in range(4):
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, 3 * s**2 - 2 * s**3, s**3 - s**2
        p = h00 * f0 + h10 * d0 + h01 * f1 + h11 * d1
        dp = (6 * s**2 - 6 * s) * (f0 - f1) + (3 * s**2 - 4 * s + 1) * d0 + (3 * s**2 - 2 * s) * d1
        s = np.clip(s - p / dp, 0.0, 1.0)
    return t[k] + s * h


def rate_crossings(sol):
    """Times (s) of the upward zero crossings of ``w_3``, ``(N,)``.

    From ``sol.t_events[0]`` for a run with ``events=RATE_CROSSING`` (located on the dense
    output); otherwise between the samples by :func:`_hermite_crossings`, with ``w_3'``
    from the torque-free Euler equations (for fixed-step methods without a continuous
    extension).
    """
    if sol.t_events is not None:
        return np.asarray(sol.t_events[0])
    t, w = np.asarray(sol.t), np.asarray(sol.w)
    return _hermite_crossings(t, w[:, 2], euler(INERTIA, w)[:, 2])


def measured_period(sol) -> float:
    """The mean interval (s) between successive upward crossings of ``w_3``
    (:func:`rate_crossings`); NaN with fewer than two."""
    crossings = rate_crossings(sol)
    if len(crossings) < 2:
        return float("nan")
    return float((crossings[-1] - crossings[0]) / (len(crossings) - 1))

def study() -> Study:
    """The convergence study of ``lieflow convergence spacecraft``: ``(q, w)`` on S^3,
    torque-free, after one period, against :func:`reference_solution`."""
    return second_order_study(lambda method, h, t1: run("S3", method, h, t1), reference_solution,
                              PERIOD, f"torque-free spacecraft on TS^3, one period t in "
                                      f"[0, {PERIOD:.4g}]")


def relative_drift(values):
    """``|x - x_0| / |x_0|`` along a solution, ``(K,)``."""
    return np.abs(values - values[0]) / abs(values[0])


def draw(sol, path, h: float):
    """Body rates, ZYX Euler angles (deg) and the relative energy and ``|L|`` errors
    against ``t`` (s), three panels saved to ``path``."""
    fig, (rates, angles, errors) = panels(3, (15, 4.2))
    curves(rates, sol.t, np.asarray(sol.w), ("w_1", "w_2", "w_3"), xlabel="t (s)",
           ylabel="rad/s", title="body angular velocity")
    curves(angles, sol.t, np.degrees(euler_angles(sol)), ("yaw (Z)", "pitch (Y)", "roll (X)"),
           xlabel="t (s)", ylabel="deg", title="ZYX Euler angles (SciPy)")
    for label, values in (("|E - E0| / E0", energy(sol)), ("| |L| - |L0| | / |L0|", momentum_norm(sol))):
        errors.semilogy(sol.t, relative_drift(values), label=label, lw=0.8)
    errors.set(xlabel="t (s)", title="relative errors")
    errors.legend()
    return finish(fig, f"spacecraft, {sol.method}, h = {h:g}", path, dpi=110, announce=True)


def free_summary(sol) -> dict:
    """The lines of :func:`simulate` for a torque-free run (``events=RATE_CROSSING``)."""
    measured = measured_period(sol)
    defect = "max | |q| - 1 |" if np.asarray(sol.g).shape[-1] == 4 else "max ||R^T R - I||"
    return {"energy E0 (J)": f"{energy(sol)[0]:.10g}, max |E - E0| / E0 = "
                             f"{np.max(relative_drift(energy(sol))):.2e}",
            "|L0| (kg m^2/s)": f"{momentum_norm(sol)[0]:.10g}, max | |L| - |L0| | / |L0| = "
                               f"{np.max(relative_drift(momentum_norm(sol))):.2e}",
            "period (s)": f"measured {measured:.12g} ({len(rate_crossings(sol))} crossings of w_3), "
                          f"closed form {PERIOD:.12g}, relative difference "
                          f"{abs(measured / PERIOD - 1):.2e}",
            defect: f"{unit_defect(sol):.2e}"}


def simulate(t1: float = T1, method="rkmk4", h: float = H, plot=None, group="S3") -> dict:
    """Print the torque-free and the gravity-gradient runs' summaries; draw the first.

    Parameters
    ----------
    t1, h : float
        Final time and fixed step (s).
    method : str
        A lieflow method.
    plot : str or path-like, optional
        Write :func:`draw` of the torque-free run to this file (matplotlib is checked first).
    group : {"S3", "SO3"}
        Attitudes as unit quaternions or rotation matrices.

    Returns
    -------
    dict
        ``{"none": sol, "gravity-gradient": sol}`` (:class:`SecondOrderSolution`).
    """
    begin_simulation(__doc__, plot)
    G = group_of(group)
    print(f"on {G.name}, t in [0, {t1:g}] s = {t1 / PERIOD:.3g} periods, h = {h:g} s\n")
    # events need a continuous extension; without one the crossings come from the samples
    events = {"events": RATE_CROSSING} if get_method(method).dense_order else {}
    runs = {}
    for torque in ACCELS:
        runs[torque], seconds = timed(run, G, method, h, t1, torque, progress=True, **events)
        lines = free_summary(runs[torque]) if torque == "none" else {
            "E(t1) / E0 - 1": f"{energy(runs[torque])[-1] / energy(runs[torque])[0] - 1:.3e}",
            "|L(t1)| / |L0| - 1": f"{relative_drift(momentum_norm(runs[torque]))[-1]:.3e}",
            "attitude from the torque-free one at t1 (rad)":
                f"{attitude_error(runs['none'].g[-1], runs[torque].g[-1]):.3e}"}
        report(f"torque: {torque}", runs[torque], seconds, lines)
    if plot:
        draw(runs["none"], plot, h)
    return runs


def command(t1: float = T1, method="rkmk4", h: float = H, plot=None) -> dict:
    """``lieflow simulate spacecraft``: :func:`simulate` on S^3 (the command line has the
    options ``--t1 --method --h --plot`` of every example, no ``--group``)."""
    return simulate(t1, method, h, plot)


def main(argv=None):
    """``python -m lieflow.examples.spacecraft [--group {S3,SO3}] [--t1 T] [--method M] [--h H]
    [--plot FILE]``."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--group", choices=tuple(GROUPS), default="S3")
    known, rest = parser.parse_known_args(argv)
    example_main(rest, functools.partial(simulate, group=known.group), __doc__,
                 "write the body rates, Euler angles and relative errors (PNG)")


if __name__ == "__main__":
    main()
