"""SO(3) in closed form: Rodrigues ``exp``, quaternion ``log`` exact up to angle pi,
and the closed-form ``dexp``/``dexpinv`` of the seed note (appendix F)."""

from __future__ import annotations

import numpy as np

from .._backend import asarray, assemble, components, is_jax_array, kernel_namespace, namespace
from . import coefficients as coef
from .base import LieGroup, default_tol
from .matrix import nearest_rotation, orthogonality_defects

# vee(W) = (W21, W02, W10) - (W12, W20, W01), halved
_VEE_ROW = np.array([2, 0, 1])
_VEE_COL = np.array([1, 2, 0])
_VEE_PAIRS = tuple(zip(_VEE_ROW.tolist(), _VEE_COL.tolist()))
# The symmetric 4 q q^T of the unit quaternion q = (w, x, y, z) of R has ten distinct
# entries, SO3.log's ``terms`` = (1 + tr R, 4 w (x, y, z) = vee(R - R^T) * 2,
# 1 + 2 diag(R) - tr R = 4 (x^2, y^2, z^2), 4 (xy, xz, yz) = R + R^T off the diagonal);
# entry [i, j] of 4 q q^T is terms[_QUAT_INDEX[i, j]] (Shepperd 1978).
_QUAT_INDEX = np.array([[0, 1, 2, 3], [1, 4, 7, 8], [2, 7, 5, 9], [3, 8, 9, 6]])
_QUAT_DIAGONAL = np.array([0, 4, 5, 6])
_UPPER_ROW = np.array([0, 0, 1])
_UPPER_COL = np.array([1, 2, 2])


# The kernels below are written on components (lieflow._backend.components): lists of
# three floats for one vector, three arrays ``x[..., i]`` otherwise; one copy of each
# formula serves NumPy scalars, NumPy batches and JAX.


def cross_components(a, b):
    """``a x b`` on components."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]


def dot_components(a, b):
    """``a . b`` on components."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def rodrigues_components(u, v, c1, c2):
    """``v + c1 u x v + c2 u x (u x v)``, i.e. ``(I + c1 U + c2 U^2) v`` with ``U = hat(u)``,
    on components.

    The common shape of ``exp(u) v`` (``c1 = sin t/t``, ``c2 = (1-cos t)/t^2``),
    ``J_l(u) v`` and ``J_l(u)^{-1} v``; ``c1`` and ``c2`` are scalars or arrays of the
    batch shape ``(...)``.
    """
    uv = cross_components(u, v)
    uuv = cross_components(u, uv)
    return [v[0] + c1 * uv[0] + c2 * uuv[0], v[1] + c1 * uv[1] + c2 * uuv[1],
            v[2] + c1 * uv[2] + c2 * uuv[2]]


def hat_components(w):
    """The entries of ``hat(w)``, row by row."""
    x, y, z = w
    return [0.0, -z, y, z, 0.0, -x, -y, x, 0.0]


def exp_components(w):
    """The entries of ``exp(w) = I + s W + a W^2`` row by row, ``s = sin t/t``,
    ``a = (1-cos t)/t^2``, ``t = |w|``."""
    t2 = dot_components(w, w)
    return quadratic_components(w, t2, *angle_coefficients(t2)[:2])


def cayley_components(w):
    """The entries of the Cayley map ``(I - W/2)^{-1} (I + W/2) = I + c W + (c/2) W^2``
    row by row, ``c = 4 / (4 + t^2)``, ``t = |w|``: ``(I - W/2)^{-1} = I + (c/2) W +
    (c/4) W^2`` (multiply out with ``W^3 = -t^2 W``), and ``cay = 2 (I - W/2)^{-1} - I``."""
    t2 = dot_components(w, w)
    c = 4.0 / (4.0 + t2)
    return quadratic_components(w, t2, c, 0.5 * c)


def quadratic_components(w, t2, s, a):
    """The entries of ``I + s W + a W^2`` row by row (``W = hat(w)``, ``t2 = |w|^2``),
    through ``W^2 = w w^T - t^2 I``: the shape of ``exp(w)`` and of ``cay(w)``."""
    x, y, z = w
    c = 1.0 - a * t2  # I + a W^2 = c I + a w w^T (c = cos t for exp)
    ax, ay, az = a * x, a * y, a * z
    sx, sy, sz = s * x, s * y, s * z
    axy, axz, ayz = ax * y, ax * z, ay * z
    return [c + ax * x, axy - sz, axz + sy,
            axy + sz, c + ay * y, ayz - sx,
            axz - sy, ayz + sx, c + az * z]


#: The coefficients of :func:`angle_coefficients`, in its order.
_ANGLE = (coef.sinc, coef.one_minus_cos, coef.half_cot)
#: Those of ``dexp_u`` (Rodrigues' ``a``, ``b``) and of its derivative in ``u`` (with SE(3)'s
#: ``c``, ``d``): each set one kernel on JAX (:func:`lieflow.groups.coefficients.together`),
#: not a select of series and closed form per coefficient.
_DEXP = (coef.one_minus_cos, coef.t_minus_sin)
_DEXP_DERIVATIVE = (coef.one_minus_cos, coef.t_minus_sin, coef.se3_c, coef.se3_d)


def angle_coefficients(t2):
    """``(sin t/t, (1 - cos t)/t^2, g(t))`` of one angle, ``t2 = t^2``: the coefficients of
    ``exp(u)`` and of ``dexpinv_u`` (``g`` of :data:`~lieflow.groups.coefficients.half_cot`).

    On NumPy ``g`` is None unless needed (:func:`dexpinv_coefficient`). On JAX the three are
    one kernel (:func:`lieflow.groups.coefficients.together`), which the ``exp`` and the
    ``dexpinv`` of the same ``u`` in an RKMK stage share.
    """
    if type(t2) is float or not is_jax_array(t2):
        return coef.sinc(t2), coef.one_minus_cos(t2), None
    return tuple(coef.together(t2, _ANGLE))


def dexpinv_coefficient(t2):
    """``g(t)`` of ``dexpinv_u = I - U/2 + g U^2``, shared with ``exp(u)`` on JAX
    (:func:`angle_coefficients`)."""
    if type(t2) is float or not is_jax_array(t2):
        return coef.half_cot(t2)
    return angle_coefficients(t2)[2]


def columns(g):
    """The columns of matrices ``g`` ``(..., 3, 3)`` as component lists ``[g0j, g1j, g2j]``."""
    return [[g[..., 0, j], g[..., 1, j], g[..., 2, j]] for j in range(3)]


def rows(g):
    """The rows of matrices ``g`` ``(..., 3, 3)`` as component lists ``[gi0, gi1, gi2]``."""
    return [[g[..., i, 0], g[..., i, 1], g[..., i, 2]] for i in range(3)]


def from_columns(cols, xp):
    """The matrix ``(..., 3, 3)`` with these columns (component lists)."""
    return assemble([cols[j][i] for i in range(3) for j in range(3)], xp, (3, 3))


def dexp_derivative_components(w, dw, y, a, b, c, d):
    """``d/ds J_l(w + s dw) y`` at ``s = 0`` (``J_l = dexp_right``), on components.

    ``J_l(w) y = y + a w x y + b w x (w x y)`` with ``a = (1-cos t)/t^2``,
    ``b = (t-sin t)/t^3``; their derivatives in ``t^2`` are ``-c/2`` and ``d/2`` (``c``,
    ``d`` the SE(3) scalars ``se3_c``, ``se3_d`` of :mod:`.coefficients`), and
    ``d t^2 = 2 w . dw``, so the derivative is
    ``a dw x y + b (dw x (w x y) + w x (dw x y)) + (w . dw) (d w x (w x y) - c w x y)``:
    the lower-left block of the dexp of ``SO(3) x| so(3)``
    (:class:`~lieflow.groups.semidirect.SemidirectProduct`), and SE(3)'s ``Q`` block at
    ``(rho, omega) = (dw, w)``.
    """
    wy = cross_components(w, y)
    dy = cross_components(dw, y)
    mixed = [p + q for p, q in zip(cross_components(dw, wy), cross_components(w, dy))]
    wwy = cross_components(w, wy)
    k = dot_components(w, dw)
    kd, kc = k * d, k * c
    return [a * dy[i] + b * mixed[i] + (kd * wwy[i] - kc * wy[i]) for i in range(3)]


def dexpinv_derivative_components(w, dw, y, g, g_prime):
    """``d/ds J_l(w + s dw)^{-1} y`` at ``s = 0``, on components.

    ``J_l(w)^{-1} y = y - w x y / 2 + g w x (w x y)`` with ``g = half_cot``, whose
    derivative in ``t^2`` is ``g_prime = half_cot_prime`` (:mod:`.coefficients`), so the
    derivative is ``-dw x y / 2 + g (dw x (w x y) + w x (dw x y)) + 2 (w . dw) g_prime
    w x (w x y)``: the lower-left block of the dexpinv of ``SO(3) x| so(3)``.
    """
    wy = cross_components(w, y)
    dy = cross_components(dw, y)
    mixed = [p + q for p, q in zip(cross_components(dw, wy), cross_components(w, dy))]
    wwy = cross_components(w, wy)
    k = 2.0 * dot_components(w, dw) * g_prime
    return [-0.5 * dy[i] + g * mixed[i] + k * wwy[i] for i in range(3)]


def vee_entries(e, width=3):
    """The vee of the skew part of the upper-left 3 x 3 block of one matrix given by its
    entries ``e`` row by row (Python floats), ``width`` entries a row."""
    return [0.5 * (e[width * r + c] - e[width * c + r]) for r, c in _VEE_PAIRS]


def cross(a, b):
    """Cross product over the last axis, ``(..., 3), (..., 3) -> (...., 3)`` (broadcasting)."""
    xp = kernel_namespace(a, b)
    return assemble(cross_components(components(a, xp), components(b, xp)), xp)


def dot(a, b):
    """Dot product over the last axis, ``(..., k), (..., k) -> (...)``."""
    return (a * b).sum(axis=-1)


def _one_element(u, g):
    """True for one float64 algebra vector ``u`` ``(3,)`` and one matrix ``g`` ``(3, 3)``
    (NumPy arrays): the case of every unbatched step, which :func:`_exp_matrix` serves."""
    return u.ndim == 1 and g.ndim == 2 and u.dtype.char == "d"


def _cayley_matrix(u):
    """``cay(u)`` ``(3, 3)`` of one float64 vector ``u`` ``(3,)`` on floats (as :func:`_exp_matrix`)."""
    return np.array(cayley_components(u.tolist())).reshape(3, 3)


def _exp_matrix(u):
    """``exp(u)`` ``(3, 3)`` of one float64 vector ``u`` ``(3,)``: :meth:`_SO3.exp`'s float
    path without its dispatch.

    ``exp_components`` on floats; ``left_exp``/``right_exp`` multiply by ``np.dot``, which
    gives the same numbers as ``@`` on two ``(3, 3)`` arrays in 0.9 us instead of 1.2.
    Measured on Example 23's stages (valgrind, instructions per stage): a move and its
    ``dexpinv_u`` (the float path of :meth:`RotationAlgebra._dexpinv_right`) 69,000 ->
    51,000; rkmk87's solve at tolerance 1e-8 176.8M -> 158.6M, wall time 0.93-0.95 of
    before in the same run, the same states bit for bit.
    """
    return np.array(exp_components(u.tolist())).reshape(3, 3)


def on_vector_pairs(kernel, u, v):
    """``kernel`` (on components, ``(u, v) -> w``) on arrays ``(..., 3)``: for one float64
    vector each (every unbatched RKMK stage) the float path, decided in one test, without
    the dispatch of ``kernel_namespace``, ``components`` and ``assemble``."""
    if (type(u) is np.ndarray and type(v) is np.ndarray and u.ndim == v.ndim == 1
            and u.dtype.char == v.dtype.char == "d"):
        return np.array(kernel(u.tolist(), v.tolist()))
    xp = kernel_namespace(u, v)
    return assemble(kernel(components(u, xp), components(v, xp)), xp)


class RotationAlgebra(LieGroup):
    """What SO(3) and its double cover S^3 share: the algebra so(3) = su(2) with the
    cross-product basis (``[a, b] = a x b``, ``ad_w = hat_so3(w)``) and the closed-form
    ``dexp``/``dexpinv`` below, which are functions of the algebra alone (the two groups
    have the same exponential coordinates up to the covering map)."""

    dim = 3

    def ad(self, w):
        xp = kernel_namespace(w)
        return assemble(hat_components(components(w, xp)), xp, (3, 3))

    def bracket(self, a, b):
        return cross(a, b)

    # The kernels below are each written once on components (lists, lieflow._backend.
    # components) as ``*_components`` methods; the array kernels wrap them, and the tangent
    # bundle of the group (lieflow.groups.semidirect) calls them on the components it
    # holds, so that its dexpinv is one kernel with one conversion each way (S^3 x| su(2)'s,
    # on one point: 22 -> 13 us).

    def dexp_right_components(self, u, v):
        """``dexp_{u,right}(v) = J_l(u) v`` on components (the kernel of :meth:`_dexp_right`)."""
        t2 = dot_components(u, u)
        return rodrigues_components(u, v, *coef.together(t2, _DEXP))

    def dexpinv_right_components(self, u, v):
        """``dexpinv_{u,right}(v) = J_l(u)^{-1} v`` on components (the kernel of
        :meth:`_dexpinv_right`)."""
        return rodrigues_components(u, v, -0.5, dexpinv_coefficient(dot_components(u, u)))

    def _dexp_right(self, u, v):
        xp = kernel_namespace(u, v)
        return assemble(self.dexp_right_components(components(u, xp), components(v, xp)), xp)

    def _dexpinv_right(self, u, v):
        return on_vector_pairs(self.dexpinv_right_components, u, v)

    def dexp_right_derivative_components(self, w, dw, y):
        """:meth:`dexp_right_derivative` on components (:func:`dexp_derivative_components`
        with its coefficients at ``t^2 = w . w``)."""
        t2 = dot_components(w, w)
        return dexp_derivative_components(w, dw, y, *coef.together(t2, _DEXP_DERIVATIVE))

    def dexpinv_right_derivative_components(self, w, dw, y):
        """:meth:`dexpinv_right_derivative` on components
        (:func:`dexpinv_derivative_components` with its coefficients at ``t^2 = w . w``)."""
        t2 = dot_components(w, w)
        # g from the kernel of exp(w) and dexpinv_w (one kernel per angle on JAX)
        return dexpinv_derivative_components(w, dw, y, dexpinv_coefficient(t2),
                                             coef.half_cot_prime(t2))

    def dexp_right_derivative(self, w, dw, y):
        """``d/ds dexp_{w + s dw, right}(y)`` at ``s = 0``, ``(..., 3)`` each -> ``(..., 3)``:
        the corner of the tangent bundle's dexp (:func:`dexp_derivative_components`)."""
        xp = kernel_namespace(w, dw, y)
        return assemble(self.dexp_right_derivative_components(
            components(w, xp), components(dw, xp), components(y, xp)), xp)

    def dexpinv_right_derivative(self, w, dw, y):
        """``d/ds dexpinv_{w + s dw, right}(y)`` at ``s = 0``, ``(..., 3)`` each -> ``(..., 3)``:
        the corner of the tangent bundle's dexpinv (:func:`dexpinv_derivative_components`)."""
        xp = kernel_namespace(w, dw, y)
        return assemble(self.dexpinv_right_derivative_components(
            components(w, xp), components(dw, xp), components(y, xp)), xp)

    def scipy_input(self, x, what: str, check=True, tol=None):
        """``x`` as a float array of one element or a batch of them (``what`` names the
        shapes), with ``check`` verified to lie on the group to ``tol`` (default: as
        :meth:`~lieflow.groups.base.LieGroup.check` for ``x``'s own float type, so float32
        points pass at float32 round-off): what ``to_scipy`` hands to SciPy, which would
        silently normalise a point off the group."""
        tol = default_tol(x) if tol is None else tol
        x = np.asarray(x, dtype=float)
        k = len(self.point_shape)
        if x.ndim not in (k, k + 1):
            raise ValueError(f"to_scipy takes {what}; got shape {x.shape}")
        if check:
            self.check(x, tol)
        return x


class _SO3(RotationAlgebra):
    """The rotation group SO(3), ``dim = 3``, ``n = 3``.

    Algebra vectors ``w`` (shape ``(..., 3)``) are angular velocities in the
    cross-product basis, ``hat(w) v = w x v``; the bracket is the cross product,
    ``Ad_R w = R w`` and ``ad_w = hat(w)``. With ``t = |w|``:

    * ``exp(w) = I + sin t/t W + (1-cos t)/t^2 W^2`` (Rodrigues);
    * ``dexp_{w,right} = J_l(w) = I + (1-cos t)/t^2 W + (t-sin t)/t^3 W^2``
      (seed note appendix F; REFERENCES 6.1), ``dexp_{w,left} = J_l(-w)``;
    * ``dexpinv_{w,right} = J_l(w)^{-1} = I - W/2 + g(t) W^2``,
      ``g = (1 - (t/2) cot(t/2))/t^2``, regular for ``t < 2 pi``;
    * ``log(R)``: the quaternion of ``R`` from its largest pivot (Shepperd 1978), then
      ``2 atan2(|v|, |w|)`` times the axis (Hertzberg et al. 2011), which is accurate to
      round-off up to and at angle pi (the naive ``acos`` formula is off by 5.6e-4 at
      ``pi - 1e-6``, REFERENCES 6.1); at exactly pi it returns one of the two answers.

    The scalar coefficients come from :mod:`lieflow.groups.coefficients`.
    """

    symbol = "SO3"

    name = "SO(3)"
    n = 3
    quadratic = True

    def hat(self, w):
        if type(w) is np.ndarray and w.shape == (3,) and w.dtype.char == "d":
            # one vector (the error norm of every adaptive step): its entries on floats,
            # 1.0 us instead of 2.6 through the component dispatch
            return np.array(hat_components(w.tolist())).reshape(3, 3)
        xp = kernel_namespace(w)
        return assemble(hat_components(components(w, xp)), xp, (3, 3))

    def vee(self, W):
        # the skew part's coordinates: the least-squares vee, as in MatrixGroup
        W = asarray(W)
        if W.shape == (3, 3) and type(W) is np.ndarray:
            # one matrix: the same entries on floats (0.9 us instead of 3.4 us of fancy
            # indexing; the tangent bundles read every velocity back through a vee)
            return np.array(vee_entries(W.ravel().tolist()))
        return 0.5 * (W[..., _VEE_ROW, _VEE_COL] - W[..., _VEE_COL, _VEE_ROW])

    def exp(self, w):
        xp = kernel_namespace(w)
        return assemble(exp_components(components(w, xp)), xp, (3, 3))

    def cayley(self, w):
        """``(I - W/2)^{-1} (I + W/2) = I + c W + (c/2) W^2``, ``c = 4 / (4 + |w|^2)``
        (:func:`cayley_components`): no linear solve, no trigonometry."""
        if type(w) is np.ndarray and w.shape == (3,) and w.dtype.char == "d":
            return _cayley_matrix(w)
        xp = kernel_namespace(w)
        return assemble(cayley_components(components(w, xp)), xp, (3, 3))

    def dcayinv_right_components(self, u, v):
        """``dcayinv_{u,right}(v) = vee((I - U/2) V (I + U/2)) = v - u x v / 2 + (u . v) u / 4``
        on components (``U V U = -(u . v) U`` in so(3))."""
        uv = cross_components(u, v)
        k = 0.25 * dot_components(u, v)
        return [v[i] - 0.5 * uv[i] + k * u[i] for i in range(3)]

    def _dcayinv_right(self, u, v):
        return on_vector_pairs(self.dcayinv_right_components, u, v)

    # On JAX, exp(u) g and g exp(u) are written entrywise (Rodrigues' formula on each column
    # or row of g), which XLA fuses into one kernel with the coefficients' arithmetic; the
    # 3x3 product they replace is a kernel of its own (Example 23, compiled rkmk4: 38 -> 29
    # kernels per step, benchmarks/compiled.py). On NumPy one 3x3 product is cheaper than
    # the entrywise arithmetic, and is kept. (The velocities hat(xi) g, written so, measured
    # no faster: the product is kept there.)

    def _entrywise(self, u, g):
        """``(components of u, sin t/t, (1-cos t)/t^2)`` when ``exp(u)`` is to be applied to
        ``g`` entrywise (JAX), None on NumPy."""
        xp = namespace(u, g)
        if xp is np:
            return None
        u = components(u, xp)
        return (u, *angle_coefficients(dot_components(u, u))[:2])

    def left_exp(self, u, g):
        if type(u) is np.ndarray and type(g) is np.ndarray:  # NumPy, decided in one test
            if _one_element(u, g):
                return np.dot(_exp_matrix(u), g)
            return self.exp(u) @ g
        entrywise = self._entrywise(u, g)
        if entrywise is None:
            return super().left_exp(u, g)
        u, s, a = entrywise
        # exp(u) v = v + s u x v + a u x (u x v) on each column v
        return from_columns([rodrigues_components(u, v, s, a) for v in columns(g)], namespace(g, s))

    def right_exp(self, g, u):
        if type(u) is np.ndarray and type(g) is np.ndarray:
            if _one_element(u, g):
                return np.dot(g, _exp_matrix(u))
            return g @ self.exp(u)
        entrywise = self._entrywise(u, g)
        if entrywise is None:
            return super().right_exp(g, u)
        u, s, a = entrywise
        # row r of g exp(u) is (exp(u)^T r^T)^T = (exp(-u) r^T)^T
        return assemble([e for r in rows(g) for e in rodrigues_components(u, r, -s, a)],
                        namespace(g, s), (3, 3))

    def log(self, R):
        xp = namespace(R)
        R = asarray(R, xp)
        diagonal = xp.diagonal(R, axis1=-2, axis2=-1)
        trace = diagonal.sum(axis=-1, keepdims=True)
        terms = xp.concatenate([
            1.0 + trace,
            R[..., _VEE_ROW, _VEE_COL] - R[..., _VEE_COL, _VEE_ROW],
            1.0 + 2.0 * diagonal - trace,
            R[..., _UPPER_ROW, _UPPER_COL] + R[..., _UPPER_COL, _UPPER_ROW]], axis=-1)
        pivot = xp.argmax(terms[..., _QUAT_DIAGONAL], axis=-1)
        # row i of 4 q q^T is 4 q_i q; the largest diagonal has 4 q_i^2 >= 1, so that
        # row gives q (up to scale) without cancellation
        rows = xp.asarray(_QUAT_INDEX)[pivot]
        q = xp.take_along_axis(terms, rows, axis=-1)
        scalar = q[..., 0]
        # q and -q are the same rotation: take scalar >= 0 so the angle is in [0, pi]
        axis = xp.where((scalar < 0.0)[..., None], -q[..., 1:], q[..., 1:])
        # |axis| with a where on both sides, so that the gradient at the identity is not
        # 0 * inf (sqrt' at 0); the coefficient below is even, so zero is its right slope
        sin_half2 = dot(axis, axis)
        at_identity = sin_half2 == 0.0
        sin_half = xp.where(at_identity, 0.0, xp.sqrt(xp.where(at_identity, 1.0, sin_half2)))
        half = xp.arctan2(sin_half, xp.abs(scalar))
        # phi = 2 half * axis / |axis|; |axis| = |q| sin(half), so this is regular at 0
        norm_q = xp.sqrt(sin_half * sin_half + scalar * scalar)
        return axis * (2.0 / (norm_q * coef.sinc(half * half)))[..., None]

    def inverse(self, R):
        return namespace(R).swapaxes(R, -1, -2)

    def project(self, R):
        """The nearest rotation (the orthogonal polar factor, :func:`~lieflow.groups.matrix.nearest_rotation`)."""
        return nearest_rotation(R)

    def defects(self, R):
        return orthogonality_defects(R)

    def Ad(self, R, w):
        xp = namespace(R, w)
        return xp.matmul(R, asarray(w, xp)[..., None])[..., 0]

    def Ad_matrix(self, R):
        return asarray(R) + 0.0  # a fresh array, not a view of the caller's

    def from_scipy(self, rotation):
        """Rotation matrices ``(3, 3)``, or ``(N, 3, 3)`` for a ``Rotation`` holding ``N``,
        from a ``scipy.spatial.transform.Rotation`` (active rotations, both libraries)."""
        return scipy_rotation(rotation).as_matrix()

    def to_scipy(self, R, check=True, tol=None):
        """A ``scipy.spatial.transform.Rotation`` of rotation matrices ``R`` (``(3, 3)``
        or ``(N, 3, 3)``), with ``check`` verified to lie on SO(3) to ``tol`` first (default
        1e-10, or 64 ulps of ``R``'s float type when coarser: SciPy would silently
        orthogonalise a matrix that does not)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(self.scipy_input(
            R, "one (3, 3) rotation or a batch (N, 3, 3)", check, tol))


def scipy_rotation(rotation):
    """``rotation`` if it is a ``scipy.spatial.transform.Rotation``, else a ``TypeError``."""
    from scipy.spatial.transform import Rotation

    if not isinstance(rotation, Rotation):
        raise TypeError("from_scipy takes a scipy.spatial.transform.Rotation (e.g. "
                        f"Rotation.from_euler('xyz', angles)); got {type(rotation).__name__}")
    return rotation


#: The rotation group SO(3) (module-level singleton).
SO3 = _SO3()
