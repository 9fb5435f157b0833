"""Curved, time- and state-dependent test problems with DOP853 references.

A constant or merely time-dependent generator makes many Lie methods exact or hides
stage-ordering bugs (REFERENCES 2.2), so every field here depends on both ``t`` and
the state. References: SciPy DOP853 at rtol = atol = 1e-13 on the embedded system
(on S^3 the 4-dim quaternion ODE ``q' = velocity(xi(t, q), q)``, which keeps ``|q| = 1``
to that tolerance).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

import lieflow as lf
from lieflow._backend import namespace


@dataclass(frozen=True)
class Problem:
    name: str
    generator: object
    y0: np.ndarray
    action: object
    t1: float

    @functools.cached_property
    def reference(self) -> np.ndarray:
        """Final state by DOP853 (rtol = atol = 1e-13) on the embedding."""
        shape = self.y0.shape

        def rhs(t, z):
            y = z.reshape(shape)
            return np.asarray(self.action.velocity(self.generator(t, y), y)).ravel()

        sol = solve_ivp(rhs, (0.0, self.t1), self.y0.ravel(), method="DOP853", rtol=1e-13, atol=1e-13)
        assert sol.success
        return sol.y[:, -1].reshape(shape)


# The generators follow their input's namespace (NumPy or jax.numpy), so the compiled
# path's tests run the very same functions.


def _so3_left(t, R):
    # y' = hat(xi) y with xi built from entries of R and t: curved and non-autonomous
    xp = namespace(R)
    return xp.stack([xp.sin(t) + R[2, 1], 0.7 * xp.cos(2 * t) * R[0, 2] + 0.3, 1.0 + R[1, 0] ** 2])


def _s3_field(t, q):
    # so3_left's field read through the covering map: the same angular velocity at the
    # same rotation, so S^3 and SO(3) solutions agree through S3.to_matrix
    return _so3_left(t, lf.S3.to_matrix(q))


def _se3_right(t, g):
    xp = namespace(g)
    R, p = g[:3, :3], g[:3, 3]
    rho = xp.stack([1.0 + 0.3 * p[1], 0.5 * xp.cos(t), 0.2 * R[2, 0]])
    omega = xp.stack([0.4 * xp.sin(2 * t) + R[1, 2], 0.3 * p[0], 0.8 - 0.5 * R[0, 0]])
    return xp.concatenate([rho, omega])


_INERTIA = np.array([2.0, 1.0, 2.0 / 3.0])


def _sphere(t, m):
    # forced free rigid body: m' = xi x m with xi = -I^{-1} m + time-dependent spin
    xp = namespace(m)
    return -m / _INERTIA + xp.stack([0.0 * t, 1.5 * xp.cos(2 * t), 0.5 * t])


def _toda_like(t, L):
    # isospectral flow L' = [B(L), L], B skew; the t-factor keeps it non-autonomous
    xp = namespace(L)
    B = xp.tril(L, -1) - xp.tril(L, -1).T
    return (1.0 + 0.5 * xp.sin(t)) * lf.SO3.vee(B)


_ROTATION0 = np.array([0.3, -0.5, 0.9])

PROBLEMS = {
    "so3_left": Problem("so3_left", _so3_left, lf.SO3.exp(_ROTATION0), lf.LeftAction(lf.SO3), 1.0),
    "s3_left": Problem("s3_left", _s3_field, lf.S3.exp(_ROTATION0), lf.LeftAction(lf.S3), 1.0),
    "s3_right": Problem("s3_right", _s3_field, lf.S3.exp(_ROTATION0), lf.RightAction(lf.S3), 1.0),
    "se3_right": Problem("se3_right", _se3_right,
                         lf.SE3.exp(np.array([0.2, -0.1, 0.4, 0.5, 0.3, -0.2])),
                         lf.RightAction(lf.SE3), 1.0),
    "sphere": Problem("sphere", _sphere, np.array([np.cos(1.1), 0.0, np.sin(1.1)]),
                      lf.LeftAction(lf.SO3), 3.0),
    "isospectral": Problem("isospectral", _toda_like,
                           np.array([[-1.0, 1.0, 0.0], [1.0, 0.5, 1.0], [0.0, 1.0, 0.5]]),
                           lf.ConjugationAction(lf.SO3), 1.0),
}

#: The SO(3) problem each S^3 problem covers: the same field, initial rotation and action
#: side (``so3_right`` is used only for that comparison, tests/test_s3.py).
SO3_TWINS = {
    "s3_left": PROBLEMS["so3_left"],
    "s3_right": Problem("so3_right", _so3_left, lf.SO3.exp(_ROTATION0), lf.RightAction(lf.SO3), 1.0),
}


def entrywise(G):
    """A generator of ``G`` computed entry by entry from the point's entries (for any
    point shape), so that a batch and one point get the same numbers; NumPy or JAX."""
    n_point = len(G.point_shape)

    def generator(t, y):
        xp = namespace(y)
        entries = y.reshape(y.shape[:y.ndim - n_point] + (-1,))
        pick = [(3 * j + 1) % entries.shape[-1] for j in range(G.dim)]
        return xp.sin(2.0 * entries[..., pick]) + 0.3 * xp.cos(t)

    return generator
