"""The interface every matrix Lie group implements, with generic fallbacks.

A group is a namespace of pure, batched functions on arrays. Group elements are
``(..., n, n)`` matrices; algebra elements are ``(..., dim)`` coordinate vectors in a
fixed basis ``E_1 .. E_dim`` of the Lie algebra, ``hat(v) = sum_i v_i E_i``. Every
function broadcasts over leading axes.

Conventions (seed note, appendix E, with ERRATA 6):

* ``ad_u v = [u, v] = vee(hat(u) hat(v) - hat(v) hat(u))``;
* ``dexp_{u,left}  = (I - exp(-ad_u)) / ad_u = sum_k (-1)^k ad_u^k / (k+1)!``, so that
  ``exp(u)^{-1} d/dt exp(u(t)) = hat(dexp_{u,left} u')``;
* ``dexp_{u,right} = (exp(ad_u) - I) / ad_u = sum_k ad_u^k / (k+1)!``, so that
  ``(d/dt exp(u(t))) exp(u)^{-1} = hat(dexp_{u,right} u')``;
* ``dexpinv_{u,right} = sum_k B_k / k! ad_u^k`` (``B_1 = -1/2``) and
  ``dexpinv_{u,left} = sum_k (-1)^k B_k / k! ad_u^k``.

Since ``dexp_{u,left} = dexp_{-u,right}`` (and likewise for the inverses), a subclass
with a closed form overrides only the right-trivialised kernels ``_dexp_right`` and
``_dexpinv_right``; the left side follows by negating ``u``. The generic kernels here
sum the series (``scipy.special.bernoulli``) and are what every closed form is tested
against.
"""

from __future__ import annotations

import functools
import math

from fractions import Fraction
from math import factorial as exact_factorial

import numpy as np
from scipy.special import factorial

from .._backend import asarray, namespace
from .coefficients import bernoulli

#: Most terms any series sums; the Bernoulli series converges only for ||ad_u|| < 2 pi,
#: and at ||ad_u|| = pi its terms fall like 4^-k, so 80 terms reach round-off there.
MAX_SERIES_TERMS = 80


@functools.lru_cache(maxsize=None)
def bernoulli_coefficients(n_terms: int) -> np.ndarray:
    """``B_k / k!`` for ``k = 0 .. n_terms-1``, with ``B_1 = -1/2``, from exact fractions
    (``scipy.special.bernoulli`` has ``B_4`` wrong by 1.7e-12 relative in SciPy 1.17)."""
    return np.array([float(bernoulli(k) / Fraction(exact_factorial(k))) for k in range(n_terms)])


def _oriented(u, side: str):
    """``u`` for the right-trivialised kernels: ``u`` for ``side="right"``, ``-u`` for
    ``"left"`` (the left derivatives are the right ones at ``-u``)."""
    if side == "right":
        return asarray(u)
    if side == "left":
        return -asarray(u)
    raise ValueError(f"side must be 'left' or 'right', got {side!r}")


def _sided(right, side: str):
    """The function ``(u, v) -> right(u, v)`` for ``side="right"`` (the kernel itself),
    ``right(-u, v)`` for ``"left"`` (:func:`_oriented` resolved once per solve: its tests
    of the side ran at every stage, S3, timeit, best of 15 interleaved: 4.15 -> 3.97 us a
    call)."""
    _oriented(0.0, side)  # checks the side
    if side == "right":
        return right
    return lambda u, v: right(-asarray(u), v)


def default_tol(x) -> float:
    """The membership tolerance for a point given as ``x``: 1e-10, or 64 ulps of its float
    type when that is coarser (float32: 7.6e-6), so a rotation stored in float32 passes
    at float32 round-off."""
    dtype = np.asarray(x).dtype
    eps = np.finfo(dtype).eps if dtype.kind == "f" else np.finfo(float).eps
    return max(1e-10, 64 * float(eps))



#: The public maps whose leading arguments are checked for shape (:func:`_shape_checked`),
#: and what each argument is: one algebra vector ``(..., dim)`` or one element
#: ``(..., *point_shape)``.
SHAPE_CHECKED = {"exp": ("vector",), "hat": ("vector",), "log": ("point",),
                 "inverse": ("point",), "project": ("point",), "Ad": ("point", "vector"),
                 "bracket": ("vector", "vector"), "dexp": ("vector", "vector"),
                 "dexpinv": ("vector", "vector")}


def _shape_checked(kernel, name, kinds):
    """``kernel`` (a group's public map ``name``) refusing a leading argument whose trailing
    axes are not what ``kinds`` says: one algebra vector (``"vector"``: ``(dim,)``) or one
    element (``"point"``: ``point_shape``), with a ``ValueError`` that names both shapes
    (else the components of a wrong shape fail somewhere inside with an unrelated error,
    or give a wrong result quietly)."""

    @functools.wraps(kernel)
    def checked(self, *args, **kwargs):
        # the kernels call each other through these maps, so the check is kept cheap: the
        # array's own shape (NumPy's, JAX's; np.shape costs 0.4 us), one slice, one comparison
        for position, (x, kind) in enumerate(zip(args, kinds)):
            shape = getattr(x, "shape", None)
            if shape is None:  # a list, a number
                shape = np.shape(x)
            want = (self.dim,) if kind == "vector" else self.point_shape
            if shape[-len(want):] != want:
                what = "algebra vectors" if kind == "vector" else "elements"
                which = f"argument {position + 1} of " if len(kinds) > 1 else ""
                raise ValueError(f"{which}{self.name}.{name} takes {what} of shape (..., "
                                 f"{', '.join(map(str, want))}); got shape {shape}")
        return kernel(self, *args, **kwargs)

    return checked


def _check_order(order):
    """``order`` of a truncated series: None (exact) or an int ``>= 0``."""
    if order is not None and (isinstance(order, bool) or not isinstance(order, (int, np.integer))
                              or order < 0):
        raise ValueError(f"order must be None (the exact map) or an int >= 0 (the highest "
                         f"power of ad_u kept); got {order!r}")


class LieGroup:
    """A matrix Lie group: required data and the API derived from it.

    Subclasses set ``name``, ``dim`` (dimension of the algebra) and ``n`` (matrix
    size), and implement ``hat``, ``vee``, ``exp`` and ``log``; everything else has a
    generic definition that closed forms may override.

    Attributes
    ----------
    quadratic : bool
        True when the group preserves a quadratic form (``SO(n)``, ``SE(n)`` in
        homogeneous form), so that the Cayley map takes its algebra into it.
    """

    name: str = "G"
    #: the Python name of a shipped group (``lf.<symbol>``), for messages; None for others
    symbol: str | None = None
    dim: int
    n: int
    quadratic: bool = False
    #: True when ``_dexpinv_right`` is exact (closed form or a series summed to
    #: round-off); False when integrators should truncate the series themselves.
    exact_dexpinv: bool = True
    #: True when elements are stored as ``(n, n)`` matrices multiplied by ``@`` (False:
    #: another storage, e.g. quaternions as 4-vectors; see "how points are stored")
    matrix_points: bool = True
    #: True when every kernel runs on ``jax.numpy`` too (the compiled path); False for
    #: the groups built on SciPy's ``expm``/``logm`` (:class:`~lieflow.groups.matrix.MatrixGroup`)
    traceable: bool = True

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # the shapes of the arguments of the public maps, checked once for every group
        for name, kinds in SHAPE_CHECKED.items():
            if name in cls.__dict__:
                setattr(cls, name, _shape_checked(cls.__dict__[name], name, kinds))

    # --- required -------------------------------------------------------------
    def hat(self, v):
        """Algebra vector ``(..., dim)`` -> matrix ``(..., n, n)``."""
        raise NotImplementedError

    def vee(self, X):
        """Algebra matrix ``(..., n, n)`` -> vector ``(..., dim)``."""
        raise NotImplementedError

    def exp(self, v):
        """Exponential map, ``(..., dim)`` -> ``(..., n, n)``."""
        raise NotImplementedError

    def log(self, g):
        """Logarithm (principal branch), ``(..., n, n)`` -> ``(..., dim)``."""
        raise NotImplementedError

    # --- how points are stored -------------------------------------------------
    # Matrix groups store elements as (n, n) matrices and move vectors (n,) of a
    # homogeneous space by matrix products; a group stored otherwise (unit quaternions:
    # 4-vectors) overrides these, and every layer above (actions, methods, drivers) goes
    # through them, never through ``@``.

    @property
    def point_shape(self) -> tuple:
        """Shape of one element: ``(n, n)`` for a matrix group."""
        return (self.n, self.n)

    @property
    def vector_shape(self) -> tuple:
        """Shape of one point of the space the group moves by :meth:`act_on_vector`
        (``(n,)``: S^2 or R^3 under SO(3), homogeneous points under SE(3))."""
        return (self.n,)

    def matrix(self, g):
        """A faithful matrix representation of element(s) ``g``: ``g`` itself here."""
        return g

    def hat_matrix(self, v):
        """The algebra element of ``v`` in the representation of :meth:`matrix`
        (``d/dt matrix(exp(t v))`` at 0): ``hat(v)`` here."""
        return self.hat(v)

    def act_on_vector(self, g, v):
        """Point(s) ``v`` ``(..., n)`` moved by element(s) ``g``: ``g v``."""
        xp = namespace(g, v)
        return (asarray(g, xp) @ asarray(v, xp)[..., None])[..., 0]

    def vector_velocity(self, xi, v):
        """``d/de exp(e xi) v`` at ``e = 0``: ``hat(xi) v``."""
        return self.act_on_vector(self.hat(xi), v)

    def left_velocity(self, xi, g):
        """``d/de exp(e xi) g`` at ``e = 0`` (spatial rates): ``hat(xi) g``."""
        return self.hat(xi) @ g

    def right_velocity(self, g, xi):
        """``d/de g exp(e xi)`` at ``e = 0`` (body rates): ``g hat(xi)``."""
        return g @ self.hat(xi)

    def left_exp(self, u, g):
        """``exp(u) g``; a group may fuse the two (one kernel, no intermediate element)."""
        return self.compose(self.exp(u), g)

    def right_exp(self, g, u):
        """``g exp(u)``; a group may fuse the two."""
        return self.compose(g, self.exp(u))

    # --- group operations -----------------------------------------------------
    def identity(self, batch_shape=()):
        """Identity element, shape ``batch_shape + point_shape``."""
        return np.broadcast_to(np.eye(self.n), tuple(batch_shape) + (self.n, self.n)).copy()

    def compose(self, a, b):
        """Group product ``a b``."""
        if type(a) is np.ndarray and type(b) is np.ndarray:  # in every move: decided in one test
            return a @ b
        xp = namespace(a, b)
        return asarray(a, xp) @ asarray(b, xp)  # lists too

    def inverse(self, a):
        """Group inverse ``a^{-1}``."""
        xp = namespace(a)
        return xp.linalg.inv(a)

    # --- membership -------------------------------------------------------------
    def defects(self, g) -> dict:
        """Named measures of how far ``g`` (``(..., n, n)``) is from the group.

        Returns a dict ``label -> array of shape (...)``; all zero on the group.
        The generic group only requires invertibility.
        """
        g = np.asarray(g, dtype=float)
        return {"singular (1 if cond(g) > 1e12)": np.where(np.linalg.cond(g) > 1e12, 1.0, 0.0)}

    def project(self, g):
        """The nearest element of the group to ``g`` (slightly off it: rounded, float32,
        drifted). Groups with a defect define it (the polar factor for rotations)."""
        raise NotImplementedError(f"{self.name} has no projection onto it")

    def check(self, g, tol: float | None = None):
        """Raise ``ValueError`` naming the first defect of ``g`` above ``tol`` (default:
        :func:`default_tol` of ``g``: 1e-10, or 64 ulps of a coarser float type)."""
        tol = default_tol(g) if tol is None else tol
        if not (isinstance(tol, (int, float, np.integer, np.floating)) and 0 <= tol < math.inf):
            raise ValueError(f"tol must be a finite number >= 0; got {tol!r}")
        g = asarray(g, np)
        k = len(self.point_shape)
        if g.shape[g.ndim - k:] != self.point_shape:
            raise ValueError(f"{self.name} elements have shape {self.point_shape}; got shape "
                             f"{g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"{self.name} element contains NaN or inf")
        if g.size == 0:  # an empty batch: nothing to check
            return
        for label, value in self.defects(g).items():
            value = np.asarray(value)
            worst = float(np.max(value))
            if worst > tol:
                index = tuple(int(i) for i in np.unravel_index(int(np.argmax(value)), value.shape))
                where = f" at index {index[0] if len(index) == 1 else index} of the batch" \
                    if index else ""
                G = f"lf.{self.symbol}" if self.symbol else "G"
                raise ValueError(
                    f"not an element of {self.name}: {label} = {worst:.3g} > tol = {tol:g}"
                    f"{where}; {G}.project(g) gives the nearest element (the solvers skip this "
                    "test with check=False)"
                )

    def is_member(self, g, tol: float | None = None) -> bool:
        """True when every defect of ``g`` is at most ``tol``."""
        try:
            self.check(g, tol)
        except ValueError:
            return False
        return True

    # --- adjoint representations ------------------------------------------------
    def Ad(self, g, v):
        """Adjoint action ``vee(g hat(v) g^{-1})``; ``(..., n, n), (..., dim) -> (..., dim)``."""
        return self.vee(g @ self.hat(v) @ self.inverse(g))

    def Ad_matrix(self, g):
        """Matrix of ``Ad_g`` in the algebra basis, ``(..., *point_shape) -> (..., dim, dim)``."""
        xp = namespace(g)
        g = asarray(g, xp)
        eye = xp.eye(self.dim)
        # one axis for the basis vectors, in front of the element's own axes
        cols = self.Ad(xp.expand_dims(g, g.ndim - len(self.point_shape)), eye)
        return xp.swapaxes(cols, -1, -2)  # (..., dim, dim(col))

    def ad(self, u):
        """Matrix of ``ad_u = [u, .]``, ``(..., dim) -> (..., dim, dim)``."""
        xp = namespace(u)
        u = asarray(u, xp)
        eye = xp.eye(self.dim)
        cols = self.bracket(u[..., None, :], eye)  # column j is [u, e_j]
        return xp.swapaxes(cols, -1, -2)

    def bracket(self, a, b):
        """Lie bracket ``[a, b] = vee(hat(a) hat(b) - hat(b) hat(a))``."""
        A, B = self.hat(a), self.hat(b)
        return self.vee(A @ B - B @ A)

    # --- derivative of exp ----------------------------------------------------
    def dexp(self, u, v, side: str = "left", order: int | None = None):
        """``dexp_{u,side}(v)`` (module docstring); ``order`` truncates the series at ``ad_u^order``."""
        _check_order(order)
        u = _oriented(u, side)
        if order is not None:
            return self._series(u, v, dexp_coefficients(order + 1), order + 1)
        return self._dexp_right(u, v)

    def dexpinv(self, u, v, side: str = "left", order: int | None = None):
        """``dexpinv_{u,side}(v)``, the inverse of :meth:`dexp`.

        ``order`` keeps the Bernoulli series up to ``ad_u^order`` (RKMK of order p needs
        ``order >= p - 2``, REFERENCES 1.2); ``None`` gives the exact value, which exists
        where ``dexp_u`` is invertible: for the rotation groups ``|u| < 2 pi`` (the closed
        forms have poles at ``2 pi k`` and grow without bound near them; the generic series
        refuses ``||ad_u|| >= 2 pi``).
        """
        _check_order(order)
        u = _oriented(u, side)
        if order is not None:
            return self._series(u, v, bernoulli_coefficients(order + 1), order + 1)
        return self._dexpinv_right(u, v)

    # --- the Cayley map (quadratic groups: lieflow.coordinates.CayleyCoordinates) -------
    # cay(U) = (I - U/2)^{-1} (I + U/2), U = hat(u), maps the algebra of a group that
    # preserves a quadratic form into the group. Differentiating it, d cay = (I - U/2)^{-1}
    # dU (I - U/2)^{-1}, gives the exact inverse derivatives dcayinv_{u,right}(v) =
    # vee((I - U/2) V (I + U/2)) (for y = cay(u) y0) and dcayinv_{u,left}(v) =
    # vee((I + U/2) V (I - U/2)) (for y = y0 cay(u)), the right one at -u. The generic
    # kernels below are one linear solve and two matrix products; a group with closed
    # forms overrides ``cayley`` and ``_dcayinv_right``.

    def check_cayley(self):
        """Raise ``ValueError`` unless the Cayley map takes this group's algebra into it."""
        if not self.quadratic:
            raise ValueError(
                f"the Cayley map does not take the algebra of {self.name} into the group "
                "(it needs a quadratic group such as SO(n) or SE(n)); use coordinates='exp'")

    def cayley(self, u):
        """The Cayley map ``(I - U/2)^{-1} (I + U/2)``, ``(..., dim) -> (..., n, n)``."""
        self.check_cayley()
        xp = namespace(u)
        half = self.hat(u) / 2
        eye = xp.eye(self.n)
        return xp.linalg.solve(eye - half, eye + half)

    def dcayinv(self, u, v, side: str = "left"):
        """``dcayinv_{u,side}(v)``: the algebra vector ``u'`` for which ``cay(u(t))`` moves
        at the trivialised velocity ``v`` (see above), ``(..., dim)`` each."""
        return self._dcayinv_right(_oriented(u, side), v)

    def dcayinv_function(self, side: str = "left"):
        """The function ``(u, v) -> dcayinv(u, v, side)``, resolved once per solve."""
        return _sided(self._dcayinv_right, side)

    def _dcayinv_right(self, u, v):
        self.check_cayley()
        xp = namespace(u, v)
        half, V = self.hat(u) / 2, self.hat(v)
        eye = xp.eye(self.n)
        return self.vee((eye - half) @ V @ (eye + half))

    def dexpinv_function(self, side: str = "left"):
        """The function ``(u, v) -> dexpinv(u, v, side)`` (exact), resolved once per solve
        (:class:`~lieflow.methods.System`): the kernel itself for ``side="right"``."""
        return _sided(self._dexpinv_right, side)

    def _dexp_right(self, u, v):
        return self._series(u, v, dexp_coefficients(MAX_SERIES_TERMS), None)

    def _dexpinv_right(self, u, v):
        return self._series(u, v, bernoulli_coefficients(MAX_SERIES_TERMS), None)

    def _series(self, u, v, coefficients, n_terms):
        """``sum_k coefficients[k] ad_u^k v``: all ``n_terms`` terms, or until round-off when None."""
        xp = namespace(u, v)
        u, v = asarray(u, xp), asarray(v, xp)
        term = v + 0.0 * u  # broadcast once so the loop keeps a fixed shape
        total = coefficients[0] * term
        if n_terms is None and xp is not np:
            return self._traced_series(xp, u, term, total, coefficients)
        limit = len(coefficients) if n_terms is None else n_terms
        small = 0
        converged = n_terms is not None
        for k in range(1, limit):
            term = self.bracket(u, term)
            if coefficients[k] == 0.0:
                continue
            contribution = coefficients[k] * term
            total = total + contribution
            if n_terms is None:
                # stop after two consecutive non-zero terms below round-off
                scale = np.max(np.abs(np.asarray(total))) + np.finfo(float).tiny
                small = small + 1 if np.max(np.abs(np.asarray(contribution))) <= 1e-17 * scale else 0
                if small >= 2:
                    converged = True
                    break
        if not converged:
            raise ValueError(
                f"the series in ad_u did not converge in {limit} terms; the Bernoulli series needs "
                "||ad_u|| < 2 pi (for RKMK: a smaller step)")
        return total

    def _traced_series(self, xp, u, term, total, coefficients):
        """:meth:`_series` to round-off under JAX, which cannot stop on values: all the
        terms in one ``lax.fori_loop`` (traced once), and NaN where the final power
        ``ad_u^K v``, weighted by the last non-zero coefficient, is not below round-off (not
        converged: the solve then fails at that step)."""
        from jax import lax

        c = xp.asarray(coefficients)

        def add_term(k, carry):
            term, total = carry
            term = self.bracket(u, term)
            return term, total + c[k] * term

        term, total = lax.fori_loop(1, len(coefficients), add_term, (term, total))
        last = float(coefficients[np.flatnonzero(coefficients)[-1]])
        scale = xp.max(xp.abs(total), axis=-1, keepdims=True) + np.finfo(float).tiny
        converged = xp.max(xp.abs(last * term), axis=-1, keepdims=True) <= 1e-17 * scale
        return xp.where(converged, total, xp.nan)

    def __repr__(self):
        return self.name


@functools.lru_cache(maxsize=None)
def dexp_coefficients(n_terms: int) -> np.ndarray:
    """``1 / (k+1)!`` for ``k = 0 .. n_terms-1``."""
    return 1.0 / factorial(np.arange(n_terms) + 1)


# the generic maps of LieGroup itself, which every group that does not override them inherits
for _name, _kinds in SHAPE_CHECKED.items():
    setattr(LieGroup, _name, _shape_checked(LieGroup.__dict__[_name], _name, _kinds))
del _name, _kinds
