"""Strapdown inertial navigation on SE_2(3): gyroscope and accelerometer samples to poses.

Frames and conventions
----------------------
The state is the extended pose ``y = [[R, v, p], [0, 1, 0], [0, 0, 1]]`` of
:data:`lieflow.SE23` (5 x 5): ``R`` rotates body coordinates into world coordinates
(``x_world = R x_body``), ``v`` and ``p`` are the velocity and position in the world
frame. The world frame is fixed (Earth's rotation is neglected) and gravity in it is the
constant vector ``gravity``, by default ``(0, 0, -9.80665)`` m/s^2: z up. The IMU gives,
in the body frame, the angular velocity ``w`` (rad/s, of the body relative to the world)
and the specific force ``a = R^T (p'' - g)`` (m/s^2; at rest and level, ``a = (0, 0,
9.80665)``). A sample is the true input plus a constant bias (plus noise); the biases
given are subtracted.

The navigation equations ``R' = R hat(w)``, ``v' = R a + g``, ``p' = v`` are the right
action ``y' = y hat(X(t, y))`` with the state-dependent body-frame generator

    ``X(t, y) = (a(t) + R^T g, R^T v, w(t))``

in SE_2(3)'s algebra ordering ``(nu, rho, omega)`` (:func:`navigation_generator`); any
lieflow method integrates it with ``action=lf.RightAction(lf.SE23)``.

Interpolation between samples
-----------------------------
``"linear"``: ``w`` and ``a`` linear between the samples (continuous, piecewise smooth:
``O(dt^2)`` from the true inputs). ``"zoh"`` (zero-order hold): the sample at ``t_k`` held
on ``[t_k, t_{k+1})``, which is what preintegration assumes. The held input jumps at the
sample times, so a generator that looked the sample up from ``t`` alone would be
ambiguous exactly there, where a Runge-Kutta step has stages (``c = 0`` and ``c = 1``).
:meth:`Strapdown.dead_reckon` therefore integrates each sample interval on its own, with
that interval's inputs passed as ``args`` and the time local to the interval
(:func:`interval_generator`): exact for both interpolations, and the same steps on NumPy
(a loop over the intervals) and on JAX (one ``lax.scan`` over the intervals of
:func:`lieflow.integrate`). The global generator :meth:`Strapdown.generator` (linear
interpolation) serves :func:`lieflow.solve` with any method, adaptive ones too.

The exact zero-order-hold step
------------------------------
With constant body inputs ``(w, a)`` over ``dt`` the flow is known in closed form (the
preintegration of Forster, Carlone, Dellaert & Scaramuzza, IEEE T-RO 2017, written on
SE_2(3) as by Barrau & Bonnabel, IEEE TAC 2017, and Brossard, Barrau, Chauchat &
Bonnabel, IEEE T-RO 2022):

    ``R+ = R Exp(w dt)``,
    ``v+ = v + g dt + R J(w dt) a dt``,
    ``p+ = p + v dt + g dt^2 / 2 + R N(w dt) a dt^2``,

with ``J`` SO(3)'s left Jacobian (``dexp_right``) and ``N(phi) = int_0^1 (1 - s)
Exp(s phi) ds = I/2 + (t - sin t)/t^3 Phi + (cos t - 1 + t^2/2)/t^4 Phi^2`` (``t =
|phi|``, ``Phi = hat(phi)``). Equivalently ``y+ = exp(G dt) y exp((U + E) dt)`` in 5 x 5
matrices, ``G = g e_4^T - e_4 e_5^T`` (gravity in the velocity column, left),
``U = hat(a, 0, w)`` and ``E = e_4 e_5^T`` (the entry that makes ``p' = v``, right); the
tests check the closed form against ``expm`` of that factorisation.
:func:`zoh_increments` computes the body increments ``(Exp(w dt), J a dt, N a dt^2)`` of
all intervals at once; :func:`compose_increments` chains them.
"""

from __future__ import annotations

from fractions import Fraction
from math import factorial
from typing import Any, NamedTuple

import numpy as np

from . import jax_runtime as rt
from ._backend import assemble, components, namespace
from .actions import RightAction
from .compiled import integrate
from .groups import SE23, SO3
from .groups.base import default_tol
from .groups import coefficients as coef
from .groups.so3 import columns, cross, dot_components
from .methods import System
from .problem import bind
from .validation import check_count, check_finite, resolve_backend

#: Standard gravity in the default world frame (z up), m/s^2.
GRAVITY = (0.0, 0.0, -9.80665)

#: The interpolations of the samples between their times.
INTERPOLATIONS = ("linear", "zoh")

#: ``(cos t - 1 + t^2/2) / t^4`` -> 1/24, the ``Phi^2`` coefficient of ``N(phi)``. The
#: closed form (on ``sin(t/2)``: ``cos t - 1 = -2 sin(t/2)^2``) loses digits like
#: ``eps / t^4``, as SE(3)'s ``se3_c`` does, so the series (11 terms, next term below
#: 1e-17 relative at the switch) is used below t = 2, where the closed form's
#: cancellation costs at most a factor 4.
N_SQUARED = coef.Coefficient(
    "(cos t-1+t^2/2)/t^4",
    lambda xp, t: (0.5 * t * t - 2.0 * xp.sin(0.5 * t) ** 2) / (t * t) ** 2,
    lambda k: Fraction((-1) ** (k // 2), factorial(k)) if k % 2 == 0 and k >= 4 else Fraction(0),
    4, switch=2.0, terms=11)


def navigation_generator(y, gyro, accel, gravity):
    """The body-frame generator ``X = (a + R^T g, R^T v, w)`` of the navigation equations.

    Parameters
    ----------
    y : array, shape (..., 5, 5)
        Extended pose(s) ``[[R, v, p], ...]`` (:data:`lieflow.SE23`).
    gyro, accel : array, shape (..., 3) or (3,)
        Body angular velocity ``w`` (rad/s) and specific force ``a`` (m/s^2).
    gravity : array, shape (3,)
        Gravity in the world frame.

    Returns
    -------
    array, shape (..., 9)
        ``(nu, rho, omega) = (a + R^T g, R^T v, w)``: ``y' = y hat(X)`` gives ``R' = R
        hat(w)``, ``v' = R a + g``, ``p' = v``.
    """
    xp = namespace(y, gyro, accel, gravity)
    if xp is not np:
        # R^T x written entrywise (sums of products of components), not as a matmul or a
        # reduction: XLA's CPU compiler fuses that with the point it reads and the
        # dexpinv it feeds, where a reduction was a kernel of its own (two per stage)
        R = columns(y[..., :3, :3])
        g, v = components(gravity, xp), [y[..., i, 3] for i in range(3)]
        a = components(accel, xp)
        nu_rho = assemble([a[j] + dot_components(R[j], g) for j in range(3)]
                          + [dot_components(R[j], v) for j in range(3)], xp)
        return xp.concatenate([nu_rho, xp.broadcast_to(gyro, nu_rho.shape[:-1] + (3,))], axis=-1)
    Rt = np.swapaxes(y[..., :3, :3], -1, -2)
    nu, rho = accel + Rt @ gravity, (Rt @ y[..., :3, 3:4])[..., 0]
    parts = [nu, rho, gyro]
    if not nu.shape == rho.shape == xp.shape(gyro):  # a batch of points or of inputs
        shape = xp.broadcast_shapes(nu.shape, rho.shape, xp.shape(gyro))
        parts = [xp.broadcast_to(x, shape) for x in parts]
    return xp.concatenate(parts, axis=-1)


class Interval(NamedTuple):
    """The inputs over one sample interval (a pytree: each leaf may carry a leading axis
    of intervals): ``gyro(s) = gyro + s * gyro_rate`` and ``accel(s) = accel + s *
    accel_rate`` at the time ``s`` in ``[0, dt]`` since the interval's first sample
    (rates zero for zero-order hold), bias-corrected; ``gravity`` in the world frame.
    Shapes: ``dt`` scalar, the others ``(3,)``."""

    dt: Any
    gyro: Any
    gyro_rate: Any
    accel: Any
    accel_rate: Any
    gravity: Any


def interval_generator(s, y, interval: Interval):
    """:func:`navigation_generator` at the local time ``s`` of one sample ``interval``.

    The generator of :meth:`Strapdown.dead_reckon`'s per-interval solves, called as
    ``generator(t, y, args)`` with ``args = interval``, by :func:`lieflow.integrate` or a
    method's ``step``. Returns the algebra vector ``(9,)``.
    """
    return navigation_generator(y, interval.gyro + s * interval.gyro_rate,
                                interval.accel + s * interval.accel_rate, interval.gravity)


class Trajectory(NamedTuple):
    """Dead-reckoned states: ``t`` the sample times ``(n,)`` and ``y`` the extended poses
    at them, ``(n, 5, 5)`` (time first; ``y[0]`` is the initial state). NumPy arrays, or
    JAX arrays from ``backend="jax"``."""

    t: Any
    y: Any


def zoh_increments(gyro, accel, dt):
    """The body increments of the exact zero-order-hold step, for all intervals at once.

    Parameters
    ----------
    gyro, accel : array, shape (..., 3)
        Constant angular velocity (rad/s) and specific force (m/s^2) over each interval.
    dt : array, shape (...)
        The intervals' lengths.

    Returns
    -------
    (dR, dV, dP) : arrays of shapes (..., 3, 3), (..., 3), (..., 3)
        ``Exp(w dt)``, ``J(w dt) a dt`` and ``N(w dt) a dt^2`` (module docstring), so that
        ``R+ = R dR``, ``v+ = v + g dt + R dV``, ``p+ = p + v dt + g dt^2/2 + R dP``.
        Closed forms with their small-angle series (:mod:`lieflow.groups.coefficients`
        and :data:`N_SQUARED`): accurate to round-off at every angle, 0 included.
    """
    xp = namespace(gyro, accel, dt)
    dt = xp.asarray(dt)[..., None]
    phi, a_dt = gyro * dt, accel * dt
    t2 = (phi * phi).sum(axis=-1)[..., None]
    phi_a = cross(phi, a_dt)
    dP = (0.5 * a_dt + coef.t_minus_sin(t2) * phi_a + N_SQUARED(t2) * cross(phi, phi_a)) * dt
    return SO3.exp(phi), SO3.dexp(phi, a_dt, side="right"), dP


def prefix_products(M):
    """The running products ``M_0 M_1 ... M_k`` of a sequence of square matrices.

    Parameters
    ----------
    M : array, shape (n, m, m)

    Returns
    -------
    array, shape (n, m, m)
        Entry ``k`` is ``M_0 @ ... @ M_k``, later factors on the right. NumPy: ``log2 n``
        batched products (Hillis-Steele); JAX: ``lax.associative_scan``. The same
        products as a sequential loop, reassociated (round-off of the same size).
    """
    xp = namespace(M)
    if xp is not np:
        return rt.load().lax.associative_scan(xp.matmul, M)
    P, shift = np.array(M, dtype=float), 1
    while shift < len(P):
        P[shift:] = P[:-shift] @ P[shift:]  # the right side is computed before assignment
        shift *= 2
    return P


def compose_increments(y0, increments, dt, gravity):
    """The states of the exact zero-order-hold steps from ``y0``.

    Parameters
    ----------
    y0 : array, shape (5, 5)
        Initial extended pose.
    increments : (dR, dV, dP)
        :func:`zoh_increments` of the ``n - 1`` intervals (leading axis ``n - 1``).
    dt : array, shape (n - 1,)
    gravity : array, shape (3,)

    Returns
    -------
    array, shape (n, 5, 5)
        ``y_0 .. y_{n-1}`` by the recurrence of the module docstring: the attitudes as
        running products, velocity and position as running sums of their increments.
    """
    xp = namespace(y0, dt, *increments)
    dR, dV, dP = increments
    R0, v0, p0 = SE23.parts(y0)
    R = xp.concatenate([R0[None], xp.matmul(R0, prefix_products(dR))])
    Rk = R[:-1]
    dt = dt[:, None]
    dv = gravity * dt + xp.matmul(Rk, dV[..., None])[..., 0]
    v = v0 + xp.concatenate([xp.zeros((1, 3)), xp.cumsum(dv, axis=0)])
    dp = v[:-1] * dt + 0.5 * gravity * dt * dt + xp.matmul(Rk, dP[..., None])[..., 0]
    p = p0 + xp.concatenate([xp.zeros((1, 3)), xp.cumsum(dp, axis=0)])
    return SE23.element(R, v, p)


def _vectors(x, what, n):
    """``x`` as a finite float array of shape ``(n, 3)`` (``n=None``: ``(3,)``)."""
    x = np.array(x, dtype=float)
    shape = (3,) if n is None else (n, 3)
    if x.shape != shape:
        text = "(3,)" if n is None else f"(n, 3) = ({n}, 3), one row per timestamp,"
        raise ValueError(f"{what} must have shape {text} got shape {x.shape}")
    return check_finite(x, what)


class Strapdown:
    """IMU samples and the navigation equations they drive (module docstring: frames,
    conventions, interpolation, the exact zero-order-hold step).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), strictly increasing, ``n >= 2`` (uneven spacing is allowed).
    gyro : array_like, shape (n, 3)
        Gyroscope samples: body angular velocity, rad/s.
    accel : array_like, shape (n, 3)
        Accelerometer samples: body specific force ``R^T (p'' - g)``, m/s^2.
    gyro_bias, accel_bias : array_like, shape (3,), optional
        Constant biases, subtracted from the samples (default zero).
    gravity : array_like, shape (3,)
        Gravity in the world frame (default :data:`GRAVITY`, z up).

    Attributes
    ----------
    t, gyro, accel : ndarray
        The times and the bias-corrected samples.
    gravity : ndarray, shape (3,)
    action : lieflow.RightAction
        ``lf.RightAction(lf.SE23)``, the action of the navigation equations.
    """

    def __init__(self, t, gyro, accel, gyro_bias=None, accel_bias=None, gravity=GRAVITY):
        t = np.array(t, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise ValueError(f"t must be a 1-d array of at least two sample times; got shape "
                             f"{t.shape}")
        check_finite(t, "t")
        steps = np.diff(t)
        if not np.all(steps > 0):
            k = int(np.argmax(~(steps > 0)))
            raise ValueError(f"sample times must be strictly increasing: t[{k}] = "
                             f"{float(t[k])!r} is followed by t[{k + 1}] = {float(t[k + 1])!r} "
                             "(sort the samples and drop duplicates)")
        n = len(t)
        zero = np.zeros(3)
        self.t = t
        self.gyro = _vectors(gyro, "gyro", n) - _vectors(
            zero if gyro_bias is None else gyro_bias, "gyro_bias", None)
        self.accel = _vectors(accel, "accel", n) - _vectors(
            zero if accel_bias is None else accel_bias, "accel_bias", None)
        self.gravity = _vectors(gravity, "gravity", None)
        self.action = RightAction(SE23)

    def __repr__(self):
        return (f"Strapdown({len(self.t)} samples on [{self.t[0]:g}, {self.t[-1]:g}] s, "
                f"gravity {tuple(float(g) for g in self.gravity)})")

    # --- the generator of one solve over the whole span (linear interpolation) ----------
    def inputs(self, t):
        """The linearly interpolated ``(gyro, accel)`` at time ``t`` (scalar; NumPy or JAX).

        The first and last intervals extend beyond the samples on the JAX path, where
        nothing can be raised; on NumPy a time outside ``[t_0, t_{n-1}]`` is a
        ``ValueError`` (a solve then ends with ``success=False`` at that time).
        """
        xp = namespace(t)
        last = len(self.t) - 2  # the last interval's index
        if xp is np:
            span = self.t[-1] - self.t[0]
            if not (self.t[0] - 1e-12 * span <= t <= self.t[-1] + 1e-12 * span):
                raise ValueError(f"t = {t!r} lies outside the samples' times [{self.t[0]!r}, "
                                 f"{self.t[-1]!r}]")
            times, gyro, accel = self.t, self.gyro, self.accel
            k = min(max(int(np.searchsorted(times, t, side="right")) - 1, 0), last)
        else:
            times, gyro, accel = (xp.asarray(x) for x in (self.t, self.gyro, self.accel))
            k = xp.clip(xp.searchsorted(times, t, side="right") - 1, 0, last)
        weight = (t - times[k]) / (times[k + 1] - times[k])
        return (gyro[k] + weight * (gyro[k + 1] - gyro[k]),
                accel[k] + weight * (accel[k + 1] - accel[k]))

    def generator(self, t, y):
        """``X(t, y)`` with linearly interpolated inputs, for :func:`lieflow.solve` (any
        method, adaptive too) with ``action=self.action``; NumPy or JAX, ``y`` of shape
        ``(..., 5, 5)``, returns ``(..., 9)``."""
        gyro, accel = self.inputs(t)
        return navigation_generator(y, gyro, accel, namespace(t, y).asarray(self.gravity))

    def noisy_generator(self, t, y, w):
        """:meth:`generator` with the noise ``w`` added to the inputs.

        Parameters
        ----------
        t : float
        y : array, shape (..., 5, 5)
        w : array, shape (6,) or (..., 6)
            ``(gyro noise (rad/s), accel noise (m/s^2))``, added to the interpolated,
            bias-corrected inputs; zeros give :meth:`generator`. The signature is
            ``generator(t, y, args)``: ``lf.solve(..., args=w)``.

        Returns
        -------
        array, shape (..., 9)
        """
        xp = namespace(t, y, w)
        gyro, accel = self.inputs(t)
        w = xp.asarray(w)
        if w.shape[-1:] != (6,):  # static under JAX too
            raise ValueError(f"the noise input w must have shape (6,) or (..., 6), (gyro noise, "
                             f"accel noise), so lf.linearize needs noise_dim=6; got shape {w.shape}")
        return navigation_generator(y, gyro + w[..., :3], accel + w[..., 3:],
                                    xp.asarray(self.gravity))

    # --- the per-interval formulation ------------------------------------------------
    def intervals(self, interpolation="linear") -> Interval:
        """The :class:`Interval` of every sample interval, leading axis ``n - 1`` (NumPy).

        ``"linear"``: the inputs run from one sample to the next; ``"zoh"``: each held.
        ``gravity`` is not batched (shape ``(3,)``).
        """
        dt = np.diff(self.t)
        if check_interpolation(interpolation) == "linear":
            gyro_rate, accel_rate = (np.diff(x, axis=0) / dt[:, None] for x in (self.gyro, self.accel))
        else:
            gyro_rate = accel_rate = np.zeros((len(dt), 3))
        return Interval(dt, self.gyro[:-1], gyro_rate, self.accel[:-1], accel_rate, self.gravity)

    def dead_reckon(self, y0, method="rkmk4", substeps=1, interpolation="linear",
                    backend=None, check=True, tol=None) -> Trajectory:
        """Integrate the navigation equations through the samples from ``y0`` at ``t[0]``.

        Each sample interval is integrated by ``substeps`` equal steps of ``method``
        (right action, exponential coordinates) with that interval's inputs
        (:func:`interval_generator`), so zero-order hold is exact at the jumps.

        Parameters
        ----------
        y0 : array_like, shape (5, 5)
            Initial extended pose (checked to be in SE_2(3)).
        method : str or lieflow.Method
            Any method accepting the right action (:func:`lieflow.methods`); adaptive
            ones run at the fixed substeps.
        substeps : int
            Steps per sample interval.
        interpolation : {"linear", "zoh"}
        backend : {None, "numpy", "jax"}
            ``"jax"``: one compiled ``lax.scan`` over the intervals (extra
            ``lieflow[jax]``; float64 needs JAX's x64, :mod:`lieflow.jax_runtime`);
            None: JAX when ``y0`` is a JAX array.
        check, tol : bool, float
            Verify that ``y0`` lies on SE_2(3) to ``tol`` (as :func:`lieflow.solve`).

        Returns
        -------
        Trajectory
            ``t`` (n,), ``y`` (n, 5, 5): the state at every sample time.
        """
        backend = resolve_backend(backend, y0)
        substeps = check_count(substeps, "substeps")
        y0 = check_pose(y0, check, tol)
        action, method, coords = bind(self.action, method, "exp")
        intervals = self.intervals(interpolation)
        if backend == "jax":
            run = rt.cached(compiled_reckoning, method, action, substeps)
            intervals = rt.load().tree_util.tree_map(rt.float_array, intervals)
            return Trajectory(rt.float_array(self.t), run(rt.float_array(y0), intervals))
        ys, fsal = [y0], method.fsal
        for k in range(len(self.t) - 1):
            interval = Interval(*(leaf[k] for leaf in intervals[:-1]), self.gravity)
            system = System(interval_generator, action, coords, args=interval)
            h, y = interval.dt / substeps, ys[-1]
            f0 = system.f(0.0, y) if fsal else None  # not carried over: the inputs may jump
            for j in range(substeps):
                r = method.step(system, j * h, y, h, f0)
                y, f0 = r.y, r.f_new
            ys.append(y)
        return Trajectory(self.t.copy(), np.stack(ys))

    def exact_zoh(self, y0, backend=None, check=True, tol=None) -> Trajectory:
        """The exact zero-order-hold dead reckoning (the preintegration step; module
        docstring): :func:`zoh_increments` of all intervals, chained by
        :func:`compose_increments`. Parameters and result as :meth:`dead_reckon`."""
        backend = resolve_backend(backend, y0)
        y0 = check_pose(y0, check, tol)
        dt = np.diff(self.t)
        args = (y0, self.gyro[:-1], self.accel[:-1], dt, self.gravity)
        if backend == "jax":
            args = tuple(rt.float_array(a) for a in args)
            return Trajectory(rt.float_array(self.t), rt.cached(compiled_exact_zoh)(*args))
        return Trajectory(self.t.copy(), exact_zoh_states(*args))


def exact_zoh_states(y0, gyro, accel, dt, gravity):
    """:func:`compose_increments` of :func:`zoh_increments`: the states ``(n, 5, 5)``."""
    return compose_increments(y0, zoh_increments(gyro, accel, dt), dt, gravity)


def compiled_exact_zoh():
    """:func:`exact_zoh_states` jitted (for :func:`lieflow.jax_runtime.cached`)."""
    return rt.jit(exact_zoh_states)


def compiled_reckoning(method, action, substeps):
    """A jitted ``(y0, intervals) -> (n, 5, 5)``: one ``lax.scan`` over the intervals,
    each :func:`lieflow.integrate` of :func:`interval_generator` over ``substeps`` steps."""
    jax = rt.load()

    def run(y0, intervals):
        gravity = intervals.gravity

        def body(y, interval):
            y = integrate(interval_generator, y, 0.0, interval.dt, substeps, method, action,
                          args=interval._replace(gravity=gravity))
            return y, y

        _, ys = jax.lax.scan(body, y0, intervals._replace(gravity=None))  # gravity: unbatched
        return jax.numpy.concatenate([y0[None], ys])

    return rt.jit(run)


def check_interpolation(interpolation):
    """``interpolation`` if it is one of :data:`INTERPOLATIONS`, else a ``ValueError``."""
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}; got {interpolation!r}")
    return interpolation


def check_pose(y0, check=True, tol=None):
    """``y0`` as a float ``(5, 5)`` NumPy array, else a ``ValueError``; with ``check``, in
    SE_2(3) to ``tol`` (default: as :meth:`lieflow.groups.base.LieGroup.check` for ``y0``'s
    own float type, so a float32 pose gets float32's tolerance, as in :func:`lieflow.solve`)."""
    tol = default_tol(y0) if tol is None else tol
    y0 = np.array(y0, dtype=float)
    if y0.shape != (5, 5):
        raise ValueError(f"y0 must be one extended pose of shape (5, 5) "
                         f"([[R, v, p], [0, 1, 0], [0, 0, 1]]); got shape {y0.shape}")
    if check:
        SE23.check(y0, tol)
    return y0
