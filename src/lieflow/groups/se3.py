"""SE(3) in closed form: ``exp``/``log`` through SO(3), and the seed note's closed-form
``dexp``/``dexpinv`` (appendix G with ERRATA 7 and 8)."""

from __future__ import annotations

import numpy as np

from .._backend import asarray, assemble, components, kernel_namespace, namespace
from . import coefficients as coef
from .se2 import _RigidMotions
from .so3 import (SO3, cross, cross_components, dexp_derivative_components, dot_components,
                  exp_components, hat_components, rodrigues_components,
                  vee_entries)

# hat(w) = w[..., _HAT_INDEX] * _HAT_SIGN for a 3-vector w
_HAT_INDEX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
_HAT_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])
# ad(x) = [[hat(omega), hat(rho)], [0, hat(omega)]] as one gather
_AD_INDEX = np.block([[_HAT_INDEX + 3, _HAT_INDEX], [_HAT_INDEX, _HAT_INDEX + 3]])
_AD_SIGN = np.block([[_HAT_SIGN, _HAT_SIGN], [np.zeros((3, 3)), _HAT_SIGN]])


def _pose_components(R, p):
    """The entries of ``[[R, p], [0, 1]]`` row by row, from those of ``R`` (row by row) and ``p``."""
    return [R[0], R[1], R[2], p[0], R[3], R[4], R[5], p[1], R[6], R[7], R[8], p[2],
            0.0, 0.0, 0.0, 1.0]


def q_components(rho, omega, y, a, b, c, d):
    """``Q y``, the upper-right block of ``dexp_{x,right}`` applied to ``y``, on components.

    ``Q = a V + b (W V + V W) + (omega . rho) (-c W + d W^2)`` with ``V = hat(rho)``,
    ``W = hat(omega)`` and the scalars of :mod:`.coefficients` at ``t = |omega|``
    (scalars or arrays of the batch shape):
    ``a = (1-cos t)/t^2`` (the seed's ``-a_theta``), ``b = (t-sin t)/t^3``,
    ``c = se3_c``, ``d = se3_d``. This is the seed note's appendix G form with ERRATA 7;
    it equals Barfoot's ``Q = V/2 + B (WV + VW + WVW) + C (WWV + VWW - 3 WVW)
    + D (WVWW + WWVW)`` through ``W V W = -(omega . rho) W`` and
    ``W^2 V + V W^2 = -t^2 V - (omega . rho) W``. It is ``d/ds J_l(omega + s rho) y`` at
    ``s = 0`` (:func:`lieflow.groups.so3.dexp_derivative_components`).
    """
    # the same expression as the derivative of SO(3)'s dexp along rho (one formula, two uses)
    return dexp_derivative_components(omega, rho, y, a, b, c, d)


class _SE3(_RigidMotions):
    """Rigid motions SE(3), ``dim = 6``, ``n = 4``.

    Algebra vectors are ``x = (rho, omega)``, translation first (Barfoot's and manif's
    ordering, and the seed note's block layout), with
    ``hat(x) = [[hat(omega), rho], [0, 0]]``; elements are ``[[R, p], [0, 1]]``.

    * ``exp(x) = [[exp(omega), J_l(omega) rho], [0, 1]]`` with ``J_l`` the SO(3)
      ``dexp_right``; ``log(g) = (J_l(phi)^{-1} p, phi)``, ``phi = SO3.log(R)``, regular
      up to and at angle pi;
    * ``ad_x = [[W, V], [0, W]]`` (``W = hat(omega)``, ``V = hat(rho)``),
      ``Ad_g = [[R, hat(p) R], [0, R]]``;
    * ``dexp_{x,right} = sum_k ad_x^k/(k+1)! = [[J_l, Q], [0, J_l]]`` (seed appendix G,
      ERRATA 7; ``Q`` in :func:`q_components`), ``dexpinv_{x,right}`` its block inverse
      ``[[J_l^{-1}, -J_l^{-1} Q J_l^{-1}], [0, J_l^{-1}]]`` (ERRATA 8: minus sign).
    """

    symbol = "SE3"

    name = "SE(3)"
    dim = 6
    n = 4
    rotations = SO3

    def hat(self, x):
        xp = kernel_namespace(x)
        x = components(x, xp)
        return assemble(_pose_components(hat_components(x[3:]), x[:3])[:12] + [0.0] * 4, xp, (4, 4))

    def vee(self, X):
        if type(X) is np.ndarray and X.shape == (4, 4) and X.dtype.char == "d":
            # one matrix (the tangent bundle reads every velocity back through a vee): on
            # floats, SO(3)'s vee of the rotation block, 2.7 us instead of 6.4 us
            e = X.ravel().tolist()
            return np.array(e[3:12:4] + vee_entries(e, 4))
        xp = namespace(X)
        X = asarray(X, xp)
        return xp.concatenate([X[..., :3, 3], SO3.vee(X[..., :3, :3])], axis=-1)

    def exp(self, x):
        xp = kernel_namespace(x)
        x = components(x, xp)
        rho, omega = x[:3], x[3:]
        t2 = dot_components(omega, omega)
        p = rodrigues_components(omega, rho, coef.one_minus_cos(t2), coef.t_minus_sin(t2))
        return assemble(_pose_components(exp_components(omega), p), xp, (4, 4))

    def log(self, g):
        xp = namespace(g)
        R, p = self._split(asarray(g, xp))
        phi = SO3.log(R)
        return xp.concatenate([SO3._dexpinv_right(phi, p), phi], axis=-1)

    def Ad(self, g, x):
        xp = namespace(g, x)
        R, p = self._split(asarray(g, xp))
        x = asarray(x, xp)
        R_omega = xp.matmul(R, x[..., 3:, None])[..., 0]
        R_rho = xp.matmul(R, x[..., :3, None])[..., 0]
        return xp.concatenate([R_rho + cross(p, R_omega), R_omega], axis=-1)

    def Ad_matrix(self, g):
        xp = namespace(g)
        R, p = self._split(asarray(g, xp))
        top = xp.concatenate([R, xp.matmul(SO3.hat(p), R)], axis=-1)
        bottom = xp.concatenate([xp.zeros_like(R), R], axis=-1)
        return xp.concatenate([top, bottom], axis=-2)

    def ad(self, x):
        xp = namespace(x)
        return asarray(x, xp)[..., _AD_INDEX] * _AD_SIGN

    def bracket(self, x, y):
        xp = kernel_namespace(x, y)
        x, y = components(x, xp), components(y, xp)
        rho1, omega1, rho2, omega2 = x[:3], x[3:], y[:3], y[3:]
        wr, rw = cross_components(omega1, rho2), cross_components(rho1, omega2)
        return assemble([wr[0] + rw[0], wr[1] + rw[1], wr[2] + rw[2]]
                        + cross_components(omega1, omega2), xp)

    # Each kernel is written once on components (lists) as a ``*_components`` method,
    # which the array kernels wrap and the tangent bundle SE(3) x| se(3) calls on the
    # components it holds (as for SO(3): lieflow.groups.so3.RotationAlgebra).

    def dexp_right_components(self, x, y):
        """``dexp_{x,right}(y)`` on components (the kernel of :meth:`_dexp_right`)."""
        rho, omega, y_rho, y_omega = x[:3], x[3:], y[:3], y[3:]
        t2 = dot_components(omega, omega)
        a, b, c, d = (coef.one_minus_cos(t2), coef.t_minus_sin(t2), coef.se3_c(t2),
                      coef.se3_d(t2))
        top = rodrigues_components(omega, y_rho, a, b)
        q = q_components(rho, omega, y_omega, a, b, c, d)
        return ([top[0] + q[0], top[1] + q[1], top[2] + q[2]]
                + rodrigues_components(omega, y_omega, a, b))

    def dexpinv_right_components(self, x, y):
        """``dexpinv_{x,right}(y)`` on components (the kernel of :meth:`_dexpinv_right`)."""
        rho, omega, y_rho, y_omega = x[:3], x[3:], y[:3], y[3:]
        t2 = dot_components(omega, omega)
        g, a, b, c, d = (coef.half_cot(t2), coef.one_minus_cos(t2), coef.t_minus_sin(t2),
                         coef.se3_c(t2), coef.se3_d(t2))
        bottom = rodrigues_components(omega, y_omega, -0.5, g)  # J_l^{-1} y_omega
        q = q_components(rho, omega, bottom, a, b, c, d)
        top = rodrigues_components(omega, [y_rho[0] - q[0], y_rho[1] - q[1], y_rho[2] - q[2]],
                                   -0.5, g)
        return top + bottom

    def _dexp_right(self, x, y):
        xp = kernel_namespace(x, y)
        return assemble(self.dexp_right_components(components(x, xp), components(y, xp)), xp)

    def _dexpinv_right(self, x, y):
        xp = kernel_namespace(x, y)
        return assemble(self.dexpinv_right_components(components(x, xp), components(y, xp)), xp)

    def dexp_right_derivative(self, x, dx, y):
        """``d/ds dexp_{x + s dx, right}(y)`` at ``s = 0``, ``(..., 6)`` each -> ``(..., 6)``.

        The corner of ``SE(3) x| se(3)``'s dexp. With ``dexp_{x,right} = [[J_l, Q], [0,
        J_l]]`` (class docstring) and ``dx = (drho, domega)``: ``DJ_l[domega]`` is
        :func:`~lieflow.groups.so3.dexp_derivative_components`, ``Q`` is linear in
        ``rho`` (so ``DQ[drho] = Q(drho, omega)``), and ``DQ[domega] y`` differentiates
        :func:`q_components` term by term, with ``a' = -c/2``, ``b' = d/2``,
        ``c' = se3_c_prime``, ``d' = se3_d_prime`` (derivatives in ``t^2``, ``dt^2 = 2
        omega . domega``).
        """
        xp = kernel_namespace(x, dx, y)
        return assemble(self.dexp_right_derivative_components(
            components(x, xp), components(dx, xp), components(y, xp)), xp)

    def dexp_right_derivative_components(self, x, dx, y):
        """:meth:`dexp_right_derivative` on components."""
        rho, omega, drho, domega, y_rho, y_omega = x[:3], x[3:], dx[:3], dx[3:], y[:3], y[3:]
        t2 = dot_components(omega, omega)
        a, b, c, d = (coef.one_minus_cos(t2), coef.t_minus_sin(t2), coef.se3_c(t2),
                      coef.se3_d(t2))
        c_prime, d_prime = coef.se3_c_prime(t2), coef.se3_d_prime(t2)
        bottom = dexp_derivative_components(omega, domega, y_omega, a, b, c, d)
        dj_rho = dexp_derivative_components(omega, domega, y_rho, a, b, c, d)
        q_drho = q_components(drho, omega, y_omega, a, b, c, d)
        # DQ[domega] y_omega
        ry, wy, dy = (cross_components(rho, y_omega), cross_components(omega, y_omega),
                      cross_components(domega, y_omega))
        wry, rwy, wwy = cross_components(omega, ry), cross_components(rho, wy), cross_components(omega, wy)
        dry, rdy = cross_components(domega, ry), cross_components(rho, dy)
        dwy, wdy = cross_components(domega, wy), cross_components(omega, dy)
        s, k, k_prime = (dot_components(omega, domega), dot_components(omega, rho),
                         dot_components(domega, rho))
        top = [dj_rho[i] + q_drho[i]
               + s * (-c * ry[i] + d * (wry[i] + rwy[i])
                      + 2.0 * k * (d_prime * wwy[i] - c_prime * wy[i]))
               + b * (dry[i] + rdy[i]) + k_prime * (d * wwy[i] - c * wy[i])
               + k * (d * (dwy[i] + wdy[i]) - c * dy[i]) for i in range(3)]
        return top + bottom


#: Rigid motions SE(3) (module-level singleton).
SE3 = _SE3()
