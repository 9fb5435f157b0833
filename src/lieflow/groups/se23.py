"""SE_2(3), the extended poses ``(R, v, p)`` of inertial navigation, in closed form.

Elements are the ``5 x 5`` matrices ``[[R, v, p], [0, 1, 0], [0, 0, 1]]`` (attitude,
velocity, position; Barrau & Bonnabel's group of the invariant EKF). Algebra vectors are
``x = (nu, rho, omega)``, the two translation parts first as in SE(3)'s ``(rho, omega)``
(``nu`` moves the velocity column, ``rho`` the position column), with
``hat(x) = [[hat(omega), nu, rho], [0, 0, 0], [0, 0, 0]]``.

Everything is SE(3)'s with a second translation column, so each formula reuses SO(3)'s
and SE(3)'s kernels (Barfoot, *State Estimation for Robotics*, 2nd ed., sec. 10.1;
Brossard, Barrau & Bonnabel, IEEE T-RO 2020):

* ``exp(x) = [[exp(omega), J nu, J rho], ...]``, ``J = J_l(omega)`` (SO(3)'s
  ``dexp_right``); ``log`` inverts it through ``J^{-1}``, regular up to and at angle pi;
* ``ad_x = [[W, 0, N], [0, W, P], [0, 0, W]]`` (``W, N, P`` the hats of ``omega, nu,
  rho``), ``Ad_g = [[R, 0, hat(v) R], [0, R, hat(p) R], [0, 0, R]]``;
* ``ad_x^k`` keeps that block pattern, with SE(3)'s upper-right polynomial in each
  translation block, so ``dexp_{x,right} = [[J, 0, Q(nu)], [0, J, Q(rho)], [0, 0, J]]``
  with SE(3)'s ``Q`` (:func:`lieflow.groups.se3.q_components`), and ``dexpinv`` its
  block inverse ``[[J^-1, 0, -J^-1 Q(nu) J^-1], [0, J^-1, -J^-1 Q(rho) J^-1], [0, 0, J^-1]]``.
"""

from __future__ import annotations

import numpy as np

from .._backend import asarray, assemble, components, is_jax_array, kernel_namespace, namespace
from . import coefficients as coef
from .base import LieGroup
from .so3 import (SO3, cross, cross_components, dot_components, exp_components,
                  hat_components, rodrigues_components, rows)
from .se3 import q_components
from .matrix import orthogonality_defects

_LOWER = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # the last two rows


def _element_components(R, v, p):
    """The entries of ``[[R, v, p], [0, 1, 0], [0, 0, 1]]`` row by row."""
    return [R[0], R[1], R[2], v[0], p[0], R[3], R[4], R[5], v[1], p[1],
            R[6], R[7], R[8], v[2], p[2]] + _LOWER


#: The scalars of one rotation angle that SE_2(3)'s kernels use: ``exp`` (``sinc``,
#: ``one_minus_cos``), ``J`` (``one_minus_cos``, ``t_minus_sin``), ``dexp`` and ``dexpinv``
#: (with ``half_cot``, ``se3_c``, ``se3_d``).
_ANGLE = (coef.sinc, coef.one_minus_cos, coef.t_minus_sin, coef.half_cot, coef.se3_c,
          coef.se3_d)


def _angle_coefficients(t2, *which):
    """The coefficients ``which`` (members of :data:`_ANGLE`) at ``t2 = |omega|^2``.

    All six are one kernel on JAX (:func:`lieflow.groups.coefficients.together`), which
    ``y exp(U)`` and ``dexpinv_U`` of one RKMK stage share after common-subexpression
    elimination, their ``t2`` being the same expression (with :meth:`dexpinv` taking ``u``,
    not ``-u``, for the right action); NumPy evaluates only ``which``.
    """
    if type(t2) is float or not is_jax_array(t2):
        return [c(t2) for c in which]
    values = coef.together(t2, _ANGLE)
    return [values[_ANGLE.index(c)] for c in which]


def _exp_parts(x):
    """``(exp(omega), J nu, J rho)`` of the algebra vector's components ``x``: the blocks of
    ``exp(x)`` (9 entries row by row, 3, 3)."""
    nu, rho, omega = x[:3], x[3:6], x[6:]
    t2 = dot_components(omega, omega)
    a, b = coef.one_minus_cos(t2), coef.t_minus_sin(t2)
    return (exp_components(omega), rodrigues_components(omega, nu, a, b),
            rodrigues_components(omega, rho, a, b))


def _rotate_components(R, x):
    """``R x`` for the entries ``R`` (row by row) and components ``x``."""
    return [R[3 * i] * x[0] + R[3 * i + 1] * x[1] + R[3 * i + 2] * x[2] for i in range(3)]


def _product(a, b):
    """``a @ b`` for matrices ``(..., 5, 5)`` as a sum of broadcast products (JAX: fused)."""
    return (a[..., :, :, None] * b[..., None, :, :]).sum(axis=-2)


def _minus(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _plus(a, b):
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


class _SE23(LieGroup):
    """Extended poses SE_2(3), ``dim = 9``, ``n = 5``; see the module docstring for the
    element layout ``[[R, v, p], ...]`` and the algebra ordering ``(nu, rho, omega)``."""

    symbol = "SE23"

    name = "SE_2(3)"
    dim = 9
    n = 5
    quadratic = True  # hat(x) has SE(3)'s block form: the Cayley map lands in the group

    def parts(self, g):
        """``(R, v, p)`` of element(s) ``g`` (..., 5, 5): shapes (..., 3, 3), (..., 3), (..., 3)."""
        return g[..., :3, :3], g[..., :3, 3], g[..., :3, 4]

    def element(self, R, v, p):
        """The element(s) ``[[R, v, p], [0, 1, 0], [0, 0, 1]]`` (..., 5, 5) of attitude(s)
        ``R`` (..., 3, 3), velocity ``v`` and position ``p`` (..., 3); NumPy or JAX."""
        xp = namespace(R, v, p)
        R, v, p = (asarray(x, xp) for x in (R, v, p))
        if R.shape[-2:] != (3, 3) or v.shape[-1:] != (3,) or p.shape[-1:] != (3,):
            raise ValueError(f"SE_2(3).element takes R (..., 3, 3), v (..., 3) and p (..., 3); "
                             f"got shapes {R.shape}, {v.shape} and {p.shape}")
        batch = np.broadcast_shapes(R.shape[:-2], v.shape[:-1], p.shape[:-1])
        R = xp.broadcast_to(R, batch + (3, 3))
        v, p = (xp.broadcast_to(x, batch + (3,)) for x in (v, p))
        top = xp.concatenate([R, v[..., None], p[..., None]], axis=-1)
        bottom = xp.broadcast_to(xp.asarray(np.eye(5)[3:]), top.shape[:-2] + (2, 5))
        return xp.concatenate([top, bottom], axis=-2)

    # --- required -----------------------------------------------------------------
    def hat(self, x):
        xp = kernel_namespace(x)
        x = components(x, xp)
        return assemble(_element_components(hat_components(x[6:]), x[:3], x[3:6])[:15]
                        + [0.0] * 10, xp, (5, 5))

    def vee(self, X):
        xp = namespace(X)
        X = asarray(X, xp)
        return xp.concatenate([X[..., :3, 3], X[..., :3, 4], SO3.vee(X[..., :3, :3])], axis=-1)

    def exp(self, x):
        xp = kernel_namespace(x)
        return assemble(_element_components(*_exp_parts(components(x, xp))), xp, (5, 5))

    def log(self, g):
        xp = namespace(g)
        R, v, p = self.parts(asarray(g, xp))
        phi = SO3.log(R)
        return xp.concatenate([SO3.dexpinv(phi, v, "right"), SO3.dexpinv(phi, p, "right"), phi],
                              axis=-1)

    # --- group operations ---------------------------------------------------------
    def compose(self, a, b):
        """``a b``, using the block structure: ``[[R_a R_b, R_a v_b + v_a, R_a p_b + p_a], ...]``.

        On JAX written as broadcast products and sums, which XLA's CPU compiler fuses with
        the surrounding arithmetic; a ``dot`` of two 5 x 5 matrices is a library call that
        cost 0.9 us inside a compiled loop against 0.1 us for this (measured, JAX 0.10). On
        NumPy, ``@`` is the fastest.
        """
        xp = namespace(a, b)
        if xp is np:
            return np.asarray(a, dtype=float) @ np.asarray(b, dtype=float)
        R_a = a[..., :3, :3]
        top = (R_a[..., :, :, None] * b[..., None, :3, :]).sum(axis=-2)
        top = top + xp.concatenate([xp.zeros_like(R_a), a[..., :3, 3:]], axis=-1)
        bottom = xp.broadcast_to(xp.asarray(np.eye(5)[3:]), top.shape[:-2] + (2, 5))
        return xp.concatenate([top, bottom], axis=-2)

    def left_velocity(self, xi, g):
        """``hat(xi) g`` (``(..., 5, 5)``); on JAX as broadcast products and sums, as
        :meth:`compose` (one fused kernel; as a matrix product, the ``dim`` velocities of
        :func:`lieflow.linearize`'s directions were a library call of 5 us per step)."""
        xp = namespace(xi, g)
        if xp is np:
            return super().left_velocity(xi, g)
        return _product(self.hat(xi), g)

    def right_velocity(self, g, xi):
        """``g hat(xi)`` (``(..., 5, 5)``); on JAX as :meth:`left_velocity`."""
        xp = namespace(g, xi)
        if xp is np:
            return super().right_velocity(g, xi)
        return _product(g, self.hat(xi))

    def right_exp(self, g, u):
        """``g exp(u) = [[R E, v + R J nu, p + R J rho], ...]`` (``E = exp(omega)``).

        On JAX one component kernel, as :meth:`lieflow.SO3.right_exp`: the rows of ``R E``
        by Rodrigues' formula (row ``r`` of ``R E`` is ``exp(-omega) r``), on the
        coefficients that ``dexpinv_u`` shares (:func:`_angle_coefficients`), so that
        ``exp(u)`` is never assembled. On NumPy, ``g @ exp(u)``.
        """
        xp = namespace(g, u)
        if xp is np:
            return self.compose(g, self.exp(u))
        u = components(u, xp)
        nu, rho, omega = u[:3], u[3:6], u[6:]
        s, a, b = _angle_coefficients(dot_components(omega, omega), coef.sinc,
                                      coef.one_minus_cos, coef.t_minus_sin)
        R = [g[..., i, j] for i in range(3) for j in range(3)]
        RE = [e for r in rows(g[..., :3, :3]) for e in rodrigues_components(omega, r, -s, a)]
        v = _plus([g[..., i, 3] for i in range(3)],
                  _rotate_components(R, rodrigues_components(omega, nu, a, b)))
        p = _plus([g[..., i, 4] for i in range(3)],
                  _rotate_components(R, rodrigues_components(omega, rho, a, b)))
        return assemble(_element_components(RE, v, p), xp, (5, 5))

    def inverse(self, g):
        """``[[R^T, -R^T v, -R^T p], ...]``."""
        xp = namespace(g)
        R, v, p = self.parts(asarray(g, xp))
        Rt = xp.swapaxes(R, -1, -2)
        return self.element(Rt, -xp.matmul(Rt, v[..., None])[..., 0],
                             -xp.matmul(Rt, p[..., None])[..., 0])

    def project(self, g):
        """The rotation block projected (polar factor), ``v`` and ``p`` kept, exact rows."""
        R, v, p = self.parts(np.asarray(g, dtype=float))
        return self.element(SO3.project(R), v, p)

    def defects(self, g):
        g = np.asarray(g, dtype=float)
        defects = dict(orthogonality_defects(g[..., :3, :3]))
        defects["||last two rows - (0, I)||"] = np.linalg.norm(g[..., 3:, :] - np.eye(5)[3:],
                                                               axis=(-2, -1))
        return defects

    # --- adjoint representations --------------------------------------------------
    def Ad(self, g, x):
        xp = namespace(g, x)
        R, v, p = self.parts(asarray(g, xp))
        x = asarray(x, xp)

        def rotate(u):
            return xp.matmul(R, u[..., None])[..., 0]

        R_omega = rotate(x[..., 6:])
        return xp.concatenate([rotate(x[..., :3]) + cross(v, R_omega),
                               rotate(x[..., 3:6]) + cross(p, R_omega), R_omega], axis=-1)

    def ad(self, x):
        xp = namespace(x)
        x = asarray(x, xp)
        W, N, P = SO3.hat(x[..., 6:]), SO3.hat(x[..., :3]), SO3.hat(x[..., 3:6])
        zero = xp.zeros_like(W)
        return xp.concatenate([xp.concatenate([W, zero, N], axis=-1),
                               xp.concatenate([zero, W, P], axis=-1),
                               xp.concatenate([zero, zero, W], axis=-1)], axis=-2)

    def bracket(self, x, y):
        xp = kernel_namespace(x, y)
        x, y = components(x, xp), components(y, xp)
        w1, w2 = x[6:], y[6:]
        nu = _plus(cross_components(w1, y[:3]), cross_components(x[:3], w2))
        rho = _plus(cross_components(w1, y[3:6]), cross_components(x[3:6], w2))
        return assemble(nu + rho + cross_components(w1, w2), xp)

    # --- derivative of exp --------------------------------------------------------
    def _dexp_right(self, x, y):
        xp = kernel_namespace(x, y)
        x, y = components(x, xp), components(y, xp)
        nu, rho, omega, y_omega = x[:3], x[3:6], x[6:], y[6:]
        a, b, c, d = _angle_coefficients(dot_components(omega, omega), coef.one_minus_cos,
                                         coef.t_minus_sin, coef.se3_c, coef.se3_d)
        top = _plus(rodrigues_components(omega, y[:3], a, b),
                    q_components(nu, omega, y_omega, a, b, c, d))
        middle = _plus(rodrigues_components(omega, y[3:6], a, b),
                       q_components(rho, omega, y_omega, a, b, c, d))
        return assemble(top + middle + rodrigues_components(omega, y_omega, a, b), xp)

    def dexpinv(self, u, v, side: str = "left", order: int | None = None):
        """``dexpinv_{u,side}(v)`` (:meth:`lieflow.groups.base.LieGroup.dexpinv`); the exact
        left-trivialised one is computed at ``u`` itself, not at ``-u``.

        ``dexpinv_{u,left} = dexpinv_{-u,right}``, and negating ``u`` flips the sign of the
        terms odd in ``u``: :meth:`_dexpinv` takes that sign instead, which gives the same
        numbers (a sign flip is exact in floating point) from the angle of ``u`` itself, so
        that on JAX the right action's ``y exp(U)`` and ``dexpinv_{U,left}`` share their
        coefficients' kernel (:func:`_angle_coefficients`).
        """
        if order is None and side == "left":
            return self._dexpinv(u, v, -1.0)
        return super().dexpinv(u, v, side, order)

    def _dexpinv_right(self, x, y):
        return self._dexpinv(x, y, 1.0)

    def _dexpinv(self, x, y, sign):
        """``dexpinv_{sign x, right}(y)`` (module docstring's block inverse) for ``sign =
        +-1``: the coefficients of the terms odd in ``x`` (``-1/2`` of ``J^{-1}``, ``a``
        and ``c`` of ``Q``) times ``sign``."""
        xp = kernel_namespace(x, y)
        x, y = components(x, xp), components(y, xp)
        nu, rho, omega = x[:3], x[3:6], x[6:]
        g, a, b, c, d = _angle_coefficients(dot_components(omega, omega), coef.half_cot,
                                            coef.one_minus_cos, coef.t_minus_sin, coef.se3_c,
                                            coef.se3_d)
        half, a, c = -0.5 * sign, sign * a, sign * c
        bottom = rodrigues_components(omega, y[6:], half, g)  # J^{-1} y_omega
        top = rodrigues_components(
            omega, _minus(y[:3], q_components(nu, omega, bottom, a, b, c, d)), half, g)
        middle = rodrigues_components(
            omega, _minus(y[3:6], q_components(rho, omega, bottom, a, b, c, d)), half, g)
        return assemble(top + middle + bottom, xp)


#: Extended poses SE_2(3) (module-level singleton).
SE23 = _SE23()
