"""SO(2) in closed form: planar rotations by an angle."""

from __future__ import annotations

from .._backend import asarray, namespace
from .base import LieGroup
from .matrix import nearest_rotation, orthogonality_defects


class _SO2(LieGroup):
    """The planar rotation group SO(2), ``dim = 1``, ``n = 2``.

    An algebra vector is the angle ``(theta,)`` (shape ``(..., 1)``), with
    ``hat(theta) = theta J``, ``J = [[0, -1], [1, 0]]``, so ``exp(theta)`` is the
    counter-clockwise rotation ``[[cos, -sin], [sin, cos]]`` and ``log`` is
    ``atan2``, valued in ``[-pi, pi]``. The group is abelian: the bracket and ``ad`` are
    zero, ``Ad`` and ``dexp``/``dexpinv`` (both sides) are the identity.
    """

    symbol = "SO2"

    name = "SO(2)"
    dim = 1
    n = 2
    quadratic = True

    def hat(self, v):
        xp = namespace(v)
        theta = asarray(v, xp)[..., 0]
        zero = xp.zeros_like(theta)
        return xp.stack([zero, -theta, theta, zero], axis=-1).reshape(theta.shape + (2, 2))

    def vee(self, X):
        X = asarray(X)
        return 0.5 * (X[..., 1, 0] - X[..., 0, 1])[..., None]

    def exp(self, v):
        xp = namespace(v)
        theta = asarray(v, xp)[..., 0]
        c, s = xp.cos(theta), xp.sin(theta)
        return xp.stack([c, -s, s, c], axis=-1).reshape(theta.shape + (2, 2))

    def log(self, R):
        xp = namespace(R)
        R = asarray(R, xp)
        # the angle of the nearest rotation; equals atan2(R10, R00) on the group
        return xp.arctan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1])[..., None]

    def inverse(self, R):
        return namespace(R).swapaxes(R, -1, -2)

    def project(self, R):
        """The nearest rotation (the orthogonal polar factor, :func:`~lieflow.groups.matrix.nearest_rotation`)."""
        return nearest_rotation(R)

    def defects(self, R):
        return orthogonality_defects(R)

    def Ad(self, R, v):
        xp = namespace(R, v)
        v = asarray(v, xp)
        return xp.broadcast_to(v, xp.broadcast_shapes(xp.shape(R)[:-2], v.shape[:-1]) + (1,)) + 0.0

    def Ad_matrix(self, R):
        xp = namespace(R)
        return xp.ones(xp.shape(R)[:-2] + (1, 1))

    def ad(self, v):
        xp = namespace(v)
        return xp.zeros(xp.shape(v)[:-1] + (1, 1))

    def bracket(self, a, b):
        xp = namespace(a, b)
        return xp.zeros(xp.broadcast_shapes(xp.shape(a), xp.shape(b)))

    def _dexp_right(self, u, v):
        xp = namespace(u, v)
        return asarray(v, xp) + xp.zeros_like(asarray(u, xp))

    _dexpinv_right = _dexp_right


#: The planar rotation group SO(2) (module-level singleton).
SO2 = _SO2()
