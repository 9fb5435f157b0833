"""The vector space ``R^n`` as an abelian matrix Lie group, in homogeneous form.

The element for the point ``x`` is ``[[I, x], [0, 1]]`` (``(n+1, n+1)``), its algebra
vector is ``x`` itself, and the group law is addition: ``exp(x) exp(y) = exp(x + y)``.
It is the translation part of ``SE(n)`` and lets vector-space states join a
:class:`~lieflow.groups.product.DirectProduct` with a curved group.
"""

from __future__ import annotations

import numpy as np

from .._backend import asarray, namespace
from .base import LieGroup


class Rn(LieGroup):
    """``R^n`` under addition.

    Shapes: elements ``(..., n+1, n+1)``, algebra vectors ``(..., n)``, ``dim = n``.
    ``exp`` and ``log`` are the maps between a point ``x`` and its element; the
    bracket is zero, so ``Ad``, ``dexp`` and ``dexpinv`` are identities.

    Parameters
    ----------
    n : int
        Dimension of the space.
    """

    #: hat(x)^2 = 0, so the Cayley map equals exp and lands in the group.
    quadratic = True

    def __init__(self, n: int):
        if int(n) != n or n < 1:
            raise ValueError(f"Rn needs a positive integer dimension; got {n!r}")
        self.dim = int(n)
        self.n = int(n) + 1
        self.name = f"R^{self.dim}"

    def hat(self, v):
        if type(v) is np.ndarray and v.shape == (self.dim,):  # one vector: write it in
            out = np.zeros((self.n, self.n))
            out[: self.dim, self.dim] = v
            return out
        xp = namespace(v)
        v = asarray(v, xp)
        batch = v.shape[:-1]
        top = xp.concatenate([xp.zeros(batch + (self.dim, self.dim)), v[..., :, None]], axis=-1)
        return xp.concatenate([top, xp.zeros(batch + (1, self.n))], axis=-2)

    def vee(self, X):
        return asarray(X)[..., : self.dim, self.dim]

    def exp(self, v):
        # hat(x)^2 = 0: the exponential series stops after the linear term
        if type(v) is np.ndarray and v.shape == (self.dim,):  # one vector: write it in
            out = np.eye(self.n)
            out[: self.dim, self.dim] = v
            return out
        return self.hat(v) + _eye(self.n, v)

    def log(self, g):
        return self.vee(g)

    def inverse(self, a):
        xp = namespace(a)
        return 2.0 * _eye(self.n, a) - asarray(a, xp)  # [[I, -x], [0, 1]]

    def project(self, g):
        """``[[I, x], [0, 1]]`` with the ``x`` of ``g``."""
        return self.exp(self.vee(np.asarray(g, dtype=float)))

    def defects(self, g):
        g = np.asarray(g, dtype=float)
        eye = np.eye(self.dim)
        bottom = np.eye(self.n)[-1]
        return {
            "||upper-left block - I||": np.linalg.norm(g[..., : self.dim, : self.dim] - eye,
                                                      axis=(-2, -1)),
            "||last row - (0, .., 0, 1)||": np.linalg.norm(g[..., -1, :] - bottom, axis=-1),
        }

    def Ad(self, g, v):
        xp = namespace(g, v)
        return asarray(v, xp) + 0.0 * self.vee(g)  # broadcast like the generic Ad

    def ad(self, u):
        xp = namespace(u)
        return xp.zeros(asarray(u, xp).shape[:-1] + (self.dim, self.dim))

    def bracket(self, a, b):
        xp = namespace(a, b)
        return 0.0 * (asarray(a, xp) + asarray(b, xp))

    def _dexp_right(self, u, v):
        if (type(v) is np.ndarray and type(u) is np.ndarray and v.shape == u.shape
                and v.dtype.char == "d"):
            return v  # the identity, with nothing to broadcast (arrays are never written to)
        return asarray(v, namespace(u, v)) + 0.0 * u

    def _dexpinv_right(self, u, v):
        return self._dexp_right(u, v)


def _eye(n, like):
    """``n x n`` identity in the namespace of ``like``."""
    return namespace(like).eye(n)


class Euclidean(Rn):
    """``R^n`` under addition with its points stored as the vectors themselves, ``(..., n)``.

    The same group as :class:`Rn` (whose elements are the homogeneous matrices
    ``[[I, x], [0, 1]]``, still its faithful :meth:`matrix`); the velocity part of a
    tangent bundle whose base group is not stored as matrices (:class:`DirectProduct`
    with ``lf.S3``) uses it, so the state holds ``n`` numbers, not ``(n+1)^2``.
    """

    matrix_points = False
    quadratic = False

    def __init__(self, n: int):
        super().__init__(n)
        self.name = f"R^{self.dim} (vectors)"

    @property
    def point_shape(self) -> tuple:
        return (self.dim,)

    @property
    def vector_shape(self) -> tuple:
        return (self.dim,)

    # the algebra element, the point and its log are the vector itself: returned as it is
    # (lieflow never writes into arrays, so no copy is needed)
    def hat(self, v):
        return asarray(v)

    def vee(self, x):
        return asarray(x)

    def exp(self, v):
        return asarray(v)

    def log(self, x):
        return asarray(x)

    def matrix(self, x):
        x = asarray(x)
        return Rn.hat(self, x) + _eye(self.n, x)

    def hat_matrix(self, v):
        return Rn.hat(self, asarray(v))

    def identity(self, batch_shape=()):
        return np.zeros(tuple(batch_shape) + (self.dim,))

    def compose(self, a, b):
        return a + b

    def right_exp(self, x, v):
        return x + v

    def left_exp(self, v, x):
        return v + x

    def inverse(self, a):
        return -asarray(a)

    def project(self, x):
        return np.asarray(x, dtype=float) + 0.0

    def defects(self, x):
        return {}

    def Ad(self, x, v):
        return asarray(v, namespace(x, v)) + 0.0 * x

    def act_on_vector(self, x, v):
        return v + x

    def vector_velocity(self, xi, v):
        return asarray(xi, namespace(xi, v)) + 0.0 * v

    def left_velocity(self, xi, x):
        return asarray(xi, namespace(xi, x)) + 0.0 * x

    def right_velocity(self, x, xi):
        return asarray(xi, namespace(xi, x)) + 0.0 * x
