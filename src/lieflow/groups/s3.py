"""S^3, the unit quaternions: the double cover of SO(3), with elements stored as 4-vectors.

Conventions, chosen once (state them when you convert):

* **storage order: scalar last**, ``q = (x, y, z, w)`` with ``w`` the scalar part, the
  order of SciPy's ``Rotation.as_quat()`` (its default) and of ROS messages; use
  :meth:`S3.from_wxyz` / :meth:`S3.to_wxyz` for data stored scalar first;
* **Hamilton product** ``(p q)_w = p_w q_w - p_v . q_v``,
  ``(p q)_v = p_w q_v + q_w p_v + p_v x q_v``;
* **active rotations**: ``q`` rotates a vector by ``v -> q (v, 0) q*``, which is
  :meth:`S3.to_matrix`'s ``R(q) v``; ``R(p q) = R(p) R(q)``;
* **algebra vectors are rotation vectors** in rad, as for :data:`~lieflow.groups.SO3`:
  ``exp(w) = (sin(t/2) w/t, cos(t/2))`` with ``t = |w|`` covers ``SO3.exp(w)``, so a
  generator returns the same angular velocity for ``lf.S3`` as for ``lf.SO3``; body
  rates integrate ``q' = q (w/2, 0)`` (``RightAction``), spatial rates ``q' = (w/2, 0) q``
  (``LeftAction``).

The algebra su(2) is so(3) in this basis, so the bracket (cross product), ``ad`` and the
closed-form ``dexp``/``dexpinv`` are SO(3)'s (:class:`~lieflow.groups.so3.RotationAlgebra`):
RKMK on S^3 and on SO(3) computes the same algebra increments, and the two trajectories
agree through :meth:`S3.to_matrix`.
"""

from __future__ import annotations

import math

import numpy as np

from .._backend import asarray, assemble, components, kernel_namespace, namespace
from . import coefficients as coef
from .so3 import SO3, RotationAlgebra, cross_components, scipy_rotation


def hamilton_components(p, q):
    """The Hamilton product ``p q`` on components ``(x, y, z, w)``."""
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    return [pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
            pw * qw - px * qx - py * qy - pz * qz]


def exp_components(w):
    """``exp(w) = (sin(t/2) w/t, cos(t/2))``, ``t = |w|``, on components."""
    x, y, z = w
    quarter = 0.25 * (x * x + y * y + z * z)  # (t/2)^2
    s = 0.5 * coef.sinc(quarter)  # sin(t/2) / t
    c = 1.0 - quarter * coef.one_minus_cos(quarter)  # cos(t/2)
    return [s * x, s * y, s * z, c]


def rotate_components(q, v):
    """``R(q) v = v + w t + q_v x t`` with ``t = 2 q_v x v``, on components."""
    qv, w = q[:3], q[3]
    t = [2.0 * c for c in cross_components(qv, v)]
    u = cross_components(qv, t)
    return [v[i] + w * t[i] + u[i] for i in range(3)]


class _S3(RotationAlgebra):
    """The unit quaternions S^3, ``dim = 3``; elements ``(..., 4)`` ordered ``(x, y, z, w)``.

    See the module docstring for the conventions. ``exp`` is the half-angle formula,
    ``log`` returns the rotation vector of angle ``2 atan2(|q_v|, w)`` in ``[0, 2 pi]``:
    it inverts ``exp`` on the whole group, ``q`` and ``-q`` giving angles ``t`` and
    ``2 pi - t`` about opposite axes. At the cut locus ``q = (0, 0, 0, -1)`` (angle 2 pi,
    every axis) it returns ``(2 pi, 0, 0)``. Membership: ``| |q| - 1 |`` at most ``tol``.
    """

    symbol = "S3"

    name = "S3"
    matrix_points = False
    point_shape = (4,)
    vector_shape = (3,)

    # --- required ---------------------------------------------------------------
    def hat(self, w):
        """The pure quaternion ``(w/2, 0)`` ``(..., 4)``: ``exp(w)`` is its quaternion exponential."""
        xp = kernel_namespace(w)
        x, y, z = components(w, xp)
        return assemble([0.5 * x, 0.5 * y, 0.5 * z, 0.0 * x], xp)

    def vee(self, p):
        """``2 p_v``: the rotation vector of a pure quaternion ``p``."""
        return 2.0 * asarray(p)[..., :3]

    def exp(self, w):
        xp = kernel_namespace(w)
        return assemble(exp_components(components(w, xp)), xp)

    def log(self, q):
        xp = namespace(q)
        q = asarray(q, xp)
        v, w = q[..., :3], q[..., 3]
        s2 = (v * v).sum(axis=-1)
        on_axis = s2 == 0.0  # identity or the cut locus: no sqrt'(0) in the gradient
        s = xp.where(on_axis, 0.0, xp.sqrt(xp.where(on_axis, 1.0, s2)))
        half = xp.arctan2(s, w)  # in [0, pi]
        # the rotation vector is 2 half v / s. Near the identity (w > 0) that is
        # v 2 / (|q| sinc(half)), regular at s = 0; near the cut locus (w < 0) s is read
        # from v directly, accurate where sin(half) computed from half would not be
        # (2e-7 relative at angle 2 pi - 1e-9)
        cut = on_axis & (w < 0.0)
        near = w >= 0.0
        regular = 2.0 / (xp.sqrt(s2 + w * w) * coef.sinc(xp.where(near, half, 0.0) ** 2))
        scale = xp.where(near, regular, 2.0 * half / xp.where(cut | near, 1.0, s))
        out = v * scale[..., None]
        return xp.where(cut[..., None], xp.asarray([2.0 * math.pi, 0.0, 0.0]), out)

    # --- how points are stored --------------------------------------------------
    def matrix(self, q):
        """The left-multiplication matrix ``L(q)`` ``(..., 4, 4)``, ``L(q) p = q p``: a
        faithful real representation (``L(p q) = L(p) L(q)``)."""
        xp = kernel_namespace(q)
        x, y, z, w = components(q, xp)
        return assemble([w, -z, y, x,
                         z, w, -x, y,
                         -y, x, w, z,
                         -x, -y, -z, w], xp, (4, 4))

    def hat_matrix(self, w):
        return self.matrix(self.hat(w))

    def act_on_vector(self, q, v):
        xp = kernel_namespace(q, v)
        return assemble(rotate_components(components(q, xp), components(v, xp)), xp)

    def vector_velocity(self, w, v):
        xp = kernel_namespace(w, v)
        return assemble(cross_components(components(w, xp), components(v, xp)), xp)

    def left_velocity(self, w, q):
        return self.compose(self.hat(w), q)

    def right_velocity(self, q, w):
        return self.compose(q, self.hat(w))

    # --- group operations -------------------------------------------------------
    def identity(self, batch_shape=()):
        return np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), tuple(batch_shape) + (4,)).copy()

    def compose(self, p, q):
        xp = kernel_namespace(p, q)
        return assemble(hamilton_components(components(p, xp), components(q, xp)), xp)

    def left_exp(self, w, q):
        """``exp(w) q`` in one kernel (the exponential's components are not assembled)."""
        xp = kernel_namespace(w, q)
        return assemble(hamilton_components(exp_components(components(w, xp)),
                                            components(q, xp)), xp)

    def right_exp(self, q, w):
        """``q exp(w)`` in one kernel."""
        xp = kernel_namespace(q, w)
        return assemble(hamilton_components(components(q, xp),
                                            exp_components(components(w, xp))), xp)

    def inverse(self, q):
        """The conjugate ``(-q_v, w)`` (the inverse of a unit quaternion)."""
        q = asarray(q)
        return q * namespace(q).asarray([-1.0, -1.0, -1.0, 1.0])

    def defects(self, q):
        q = np.asarray(q, dtype=float)
        return {"| |q| - 1 |": np.abs(np.linalg.norm(q, axis=-1) - 1.0)}

    def project(self, q):
        """The nearest unit quaternion, ``q / |q|``."""
        q = asarray(q)
        return q / namespace(q).linalg.norm(q, axis=-1, keepdims=True)

    # --- on components ----------------------------------------------------------
    # The group operations on lists of components (lieflow._backend.components), for the
    # tangent bundle S^3 x| su(2) (lieflow.groups.semidirect), which computes Table I's
    # products on the components of its points, in one kernel.

    def compose_components(self, p, q):
        """:meth:`compose` on components: the Hamilton product."""
        return hamilton_components(p, q)

    def inverse_components(self, q):
        """:meth:`inverse` on components: the conjugate ``(-q_v, w)``."""
        return [-q[0], -q[1], -q[2], q[3]]

    def Ad_components(self, q, w):
        """:meth:`Ad` on components: the rotation ``R(q) w``."""
        return rotate_components(q, w)

    def exp_components(self, w):
        """:meth:`exp` on components."""
        return exp_components(w)

    # --- adjoint ----------------------------------------------------------------
    def Ad(self, q, w):
        return self.act_on_vector(q, w)

    def Ad_matrix(self, q):
        return self.to_matrix(q)

    # --- the covering map and conversions ---------------------------------------
    def to_matrix(self, q):
        """The rotation matrix ``R(q)`` ``(..., 3, 3)`` (the covering map S^3 -> SO(3))."""
        xp = kernel_namespace(q)
        x, y, z, w = components(q, xp)
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
        return assemble([1.0 - 2.0 * (yy + zz), 2.0 * (xy - zw), 2.0 * (xz + yw),
                         2.0 * (xy + zw), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - xw),
                         2.0 * (xz - yw), 2.0 * (yz + xw), 1.0 - 2.0 * (xx + yy)], xp, (3, 3))

    def from_matrix(self, R):
        """The unit quaternion(s) of rotation matrices ``R`` ``(..., 3, 3)`` with ``w >= 0``
        (angle in ``[0, pi]``): a lift of the covering map, continuous away from angle
        pi. For a trajectory, :meth:`continuous` removes the sign jumps."""
        return self.exp(SO3.log(R))

    def from_wxyz(self, q):
        """Quaternions stored scalar first, ``(w, x, y, z)``, in lieflow's order ``(x, y, z, w)``."""
        q = asarray(q)
        return namespace(q).concatenate([q[..., 1:], q[..., :1]], axis=-1)

    def to_wxyz(self, q):
        """lieflow's ``(x, y, z, w)`` stored scalar first, ``(w, x, y, z)``."""
        q = asarray(q)
        return namespace(q).concatenate([q[..., 3:], q[..., :3]], axis=-1)

    def continuous(self, q):
        """A sequence ``(K, ..., 4)`` of quaternions with the signs chosen so that each is
        in the hemisphere of the one before (``q_k . q_{k-1} >= 0``): the same rotations,
        a continuous curve (for plots and for comparing with other tools)."""
        q = np.asarray(q, dtype=float)
        if q.ndim < 2 or q.shape[-1] != 4:
            raise ValueError(f"continuous takes a sequence (K, ..., 4) of quaternions; got shape "
                             f"{q.shape}")
        flips = np.sum(q[1:] * q[:-1], axis=-1) < 0.0
        sign = np.concatenate([np.ones((1,) + flips.shape[1:]),
                               np.cumprod(np.where(flips, -1.0, 1.0), axis=0)])
        return q * sign[..., None]

    def from_scipy(self, rotation):
        """Unit quaternions ``(4,)``, or ``(N, 4)`` for a ``Rotation`` holding ``N``, of a
        ``scipy.spatial.transform.Rotation``; SciPy's default order is lieflow's
        (scalar last), so this is ``rotation.as_quat()``."""
        return scipy_rotation(rotation).as_quat()

    def to_scipy(self, q, check=True, tol=None):
        """A ``scipy.spatial.transform.Rotation`` of unit quaternions ``q`` (``(4,)`` or
        ``(N, 4)``, scalar last), with ``check`` verified to be unit to ``tol`` first
        (default 1e-10, or 64 ulps of ``q``'s float type when coarser: SciPy would
        silently normalise)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.scipy_input(
            q, "one quaternion (4,) or a batch (N, 4)", check, tol))


#: The unit quaternions (module-level singleton); ``UnitQuaternion`` is the same group.
S3 = _S3()
UnitQuaternion = S3
