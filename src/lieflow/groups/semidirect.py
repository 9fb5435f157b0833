"""The tangent bundle ``TG = G x| g``, seed appendix D, Tables I-II.

For a matrix group ``G``, ``TG`` is represented faithfully by ``2n x 2n`` block matrices,

* left trivialised:  ``(g, w) <-> [[g, g hat(w)], [0, g]]``, so that the matrix product
  is Table I's ``(g1, w1) * (g2, w2) = (g1 g2, Ad_{g2^-1} w1 + w2)``;
* right trivialised: ``(g, w) <-> [[g, hat(w) g], [0, g]]``, giving
  ``(g1 g2, Ad_{g1} w2 + w1)``. (The seed's Example 30 writes ``Ad_{g2}`` where
  Table I, and this product, have ``Ad_{g2^-1}``.)

In both, the algebra is ``(v, u) <-> [[hat v, hat u], [0, hat v]]``: the dual numbers
``v + eps u`` (``eps^2 = 0``) over ``g``. For a group stored otherwise (``lf.S3``:
quaternions), an element is the concatenation ``(g, w)`` and the products above are
computed from ``G``'s own ``compose`` and ``Ad``; the block matrices, built from ``G``'s
faithful :meth:`~lieflow.groups.base.LieGroup.matrix`, remain its :meth:`matrix`. Every
formula below is derived from this representation and reuses ``G``'s own functions:

* ``exp(v, u) = (exp_G v, dexp_{v,side} u)``: the off-diagonal block of the block
  exponential is ``int_0^1 e^{sV} U e^{(1-s)V} ds``, which is ``g dexp_{v,left}(u)``
  and ``dexp_{v,right}(u) g`` (Table II, row 1);
* ``log(g, w) = (log_G g, dexpinv_{log g, side} w)`` (Table II, row 2);
* ``Ad_{(g,w)}(v, u) = (Ad_g v, Ad_g(u - [v, w]))`` (left) and
  ``(Ad_g v, Ad_g u - [Ad_g v, w])`` (right) (Table II, row 3);
* ``[(v1,u1), (v2,u2)] = ([v1,v2], [v1,u2] - [v2,u1])`` for both sides (Table II, row 4),
  so ``ad_{(v,u)} = [[ad_v, 0], [ad_u, ad_v]]``.
"""

from __future__ import annotations

import math

import numpy as np

from .._backend import FLOATS, asarray, assemble, components, kernel_namespace, namespace
from .base import LieGroup
from .product import block_matrix, flatten, unflatten


#: The kernels on components (lists) a base group offers for the bundle's dexp and dexpinv
#: to be computed on components (:class:`SemidirectProduct`); ``dexpinv_right_derivative_
#: components`` is optional.
_ALGEBRA_COMPONENTS = ("dexp_right_components", "dexpinv_right_components",
                       "dexp_right_derivative_components")
#: ... and for its products, when its points are vectors.
_POINT_COMPONENTS = ("compose_components", "inverse_components", "Ad_components",
                     "exp_components")


class SemidirectProduct(LieGroup):
    """``G x| g`` with the adjoint action, left or right trivialised.

    Shapes: elements ``(..., 2n, 2n)`` (``n = G.n``), algebra vectors
    ``(..., 2 dim)`` ordered ``(v, u)``, ``v`` (the ``G`` part) first. :meth:`pack` and
    :meth:`unpack` go between ``(g, w)`` and the matrix, :meth:`split_vector` and
    :meth:`join_vector` between ``(v, u)`` and the algebra vector.

    ``ad_{(v,u)} = [[ad_v, 0], [ad_u, ad_v]]`` is block lower-triangular, and so is
    ``dexp_{(v,u),right} = [[A, 0], [C, A]]``, ``A = dexp_{v,right}``, with
    ``C y = d/ds dexp_{v+su,right}(y)`` at ``s = 0``: ``ad`` is linear, so
    ``f(ad_v + eps ad_u) = f(ad_v) + eps Df(ad_v)[ad_u]`` for ``f(z) = (e^z - 1)/z``,
    and ``Df(ad_v)[ad_u] = d/ds f(ad_{v+su})``. The left side needs nothing more:
    ``dexp_{x,left} = dexp_{-x,right}`` (lieflow.groups.base). ``dexpinv`` is the block
    inverse ``[[A^-1, 0], [-A^-1 C A^-1, A^-1]]`` (the seed's Table II, row 5).

    Where ``G`` has the derivative in closed form (``G.dexp_right_derivative(v, u, y)``:
    SO(3) and S^3, :meth:`~lieflow.groups.so3.RotationAlgebra.dexp_right_derivative`,
    and SE(3), :meth:`~lieflow.groups.se3.SE3.dexp_right_derivative`), ``C`` is that
    and both kernels are closed forms built from ``G``'s. Where it also has the
    derivative of its dexpinv (``G.dexpinv_right_derivative``: SO(3) and S^3), the
    lower-left block of ``dexpinv`` is that derivative, ``-A^-1 C A^-1 = d/ds
    dexpinv_{v+su,right}`` (the same argument with ``f(z) = z/(e^z - 1)``), which needs
    two coefficients where the block inverse needs five. The bundle takes these, and
    ``G``'s ``dexp`` and ``dexpinv``, in their forms on components (the methods named in
    ``_ALGEBRA_COMPONENTS``, and ``dexpinv_right_derivative_components``; for points
    stored as vectors also ``G``'s group operations, ``_POINT_COMPONENTS``), so that
    each of its kernels converts its arguments and its result once ("on components"
    below). Otherwise (a ``G`` without them) ``dexp`` is the base class's series in the
    closed-form bracket, which is entire but whose terms cancel, so its error grows like
    ``eps e^|ad_v|``: round-off for the angles below 2 pi that ``log`` and steps
    produce, 4e-14 at ``|ad_v| = 10``, 1e-9 at 20; and ``C`` in ``dexpinv`` comes from
    that series, with ``A^-1`` from ``G.dexpinv`` (its closed form where it has one).

    Parameters
    ----------
    G : LieGroup
        The base group.
    side : {"left", "right"}
        Trivialisation of Table I.
    """

    def __init__(self, G: LieGroup, side: str = "left"):
        if not isinstance(G, LieGroup):
            raise TypeError(f"SemidirectProduct needs a LieGroup; got {G!r}")
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        self.G = G
        self.side = side
        self.name = f"{G.name} x| {G.name.lower()} ({side})"
        self.dim = 2 * G.dim
        self.matrix_points = G.matrix_points
        if self.matrix_points:
            self.n = 2 * G.n
        # cay(v + eps u) = cay(v) + eps Dcay_v(u) stays in TG when cay maps g into G
        self.quadratic = G.quadratic and self.matrix_points
        self.exact_dexpinv = G.exact_dexpinv
        self.traceable = G.traceable
        self._size = math.prod(G.point_shape)  # entries of g in a concatenated element
        # G's kernels on components (lists: lieflow._backend.components), from which the
        # bundle's dexp and dexpinv, and for points stored as vectors its products, are
        # one kernel each (see "on components" below)
        self._algebra_components = all(hasattr(G, name) for name in _ALGEBRA_COMPONENTS)
        self._point_components = (self._algebra_components and not self.matrix_points
                                  and len(G.point_shape) == 1
                                  and all(hasattr(G, name) for name in _POINT_COMPONENTS))

    @property
    def point_shape(self) -> tuple:
        return (self.n, self.n) if self.matrix_points else (self._size + self.G.dim,)

    # --- between (g, w) and the matrix -------------------------------------------
    def pack(self, g, w):
        """``(g, w)`` (``(..., *G.point_shape)``, ``(..., dim)``) -> element ``(..., 2n, 2n)``
        (or the concatenation, ``(..., size + dim)``, for a ``G`` not stored as matrices)."""
        if not self.matrix_points:
            return flatten([g, w], [self.G.point_shape, (self.G.dim,)])
        return self._block(g, self.G.hat(w))

    def _block(self, g, W):
        """``[[g, g W], [0, g]]`` (left) or ``[[g, W g], [0, g]]`` (right)."""
        corner = g @ W if self.side == "left" else W @ g
        if type(g) is np.ndarray and g.ndim == 2 and corner.ndim == 2:
            # one element (the exponential of every move): written into zeros, 4.4 us for
            # SE(3)'s bundle instead of 13.2 us through block_matrix's general layout
            m = g.shape[0]
            out = np.zeros((2 * m, 2 * m))
            out[:m, :m], out[:m, m:], out[m:, m:] = g, corner, g
            return out
        return block_matrix([[g, corner], [None, g]])

    def unpack(self, M):
        """Element -> ``(g, w)``; inverse of :meth:`pack`."""
        if not self.matrix_points:
            M = asarray(M)
            g, w = unflatten(M, [0, self._size, self._size + self.G.dim],
                              [self.G.point_shape, (self.G.dim,)])
            return g, w
        g, corner = self._blocks(M)
        g_inv = self.G.inverse(g)
        W = g_inv @ corner if self.side == "left" else corner @ g_inv
        return g, self.G.vee(W)

    def split_vector(self, x):
        """Algebra vector ``(..., 2 dim)`` -> ``(v, u)``, each ``(..., dim)``."""
        x = asarray(x)
        return x[..., : self.G.dim], x[..., self.G.dim:]

    def join_vector(self, v, u):
        """Inverse of :meth:`split_vector`."""
        if (type(v) is np.ndarray and type(u) is np.ndarray and v.shape == u.shape
                and v.dtype.kind == u.dtype.kind == "f"):
            return np.concatenate((v, u), axis=-1)  # every step's case, without broadcasting
        xp = namespace(v, u)
        v, u = asarray(v, xp), asarray(u, xp)
        shape = np.broadcast_shapes(v.shape, u.shape)
        return xp.concatenate([xp.broadcast_to(v, shape), xp.broadcast_to(u, shape)], axis=-1)

    def _blocks(self, M):
        m = self.G.n
        M = asarray(M)
        return M[..., :m, :m], M[..., :m, m:]

    # --- how points are stored ------------------------------------------------------
    def matrix(self, M):
        if self.matrix_points:
            return M
        g, w = self.unpack(M)
        return self._block(self.G.matrix(g), self.G.hat_matrix(w))

    def hat_matrix(self, x):
        v, u = self.split_vector(x)
        V = self.G.hat_matrix(v)
        return block_matrix([[V, self.G.hat_matrix(u)], [None, V]])

    def right_velocity(self, M, x):
        """``d/de M exp(e (v, u))``; concatenated: ``(g v, u - [v, w])`` (left
        trivialised) or ``(g v, Ad_g u)`` (right), from Table I's product."""
        if self.matrix_points:
            return self._matrix_product(M, self.hat(x))
        g, w = self.unpack(M)
        v, u = self.split_vector(x)
        du = u - self.G.bracket(v, w) if self.side == "left" else self.G.Ad(g, u)
        return self.pack(self.G.right_velocity(g, v), du)

    def left_velocity(self, x, M):
        """``d/de exp(e (v, u)) M``; concatenated: ``(v g, Ad_{g^-1} u)`` (left
        trivialised) or ``(v g, u + [v, w])`` (right)."""
        if self.matrix_points:
            return super().left_velocity(x, M)
        g, w = self.unpack(M)
        v, u = self.split_vector(x)
        G = self.G
        du = G.Ad(G.inverse(g), u) if self.side == "left" else u + G.bracket(v, w)
        return self.pack(G.left_velocity(v, g), du)

    # --- required -----------------------------------------------------------------
    def hat(self, x):
        v, u = self.split_vector(x)
        if not self.matrix_points:  # (hat_G(v), u), stored like an element (g, w)
            return self.pack(self.G.hat(v), u)
        V = self.G.hat(v)
        return block_matrix([[V, self.G.hat(u)], [None, V]])

    def vee(self, X):
        if not self.matrix_points:
            V, u = self.unpack(X)
            return self.join_vector(self.G.vee(V), u)
        V, U = self._blocks(X)
        return self.join_vector(self.G.vee(V), self.G.vee(U))

    def exp(self, x):
        return self.pack(*self._exp_parts(x))

    def _exp_parts(self, x):
        """``(exp_G v, dexp_{v,side} u)``, the parts of ``exp(v, u)`` (Table II, row 1)."""
        v, u = self.split_vector(x)
        return self.G.exp(v), self.G.dexp(v, u, self.side)

    # For a G not stored as matrices, exp(x) M and M exp(x) are Table I's product of the
    # parts: the exponential is not packed into an element to be unpacked again (S^3's
    # bundle: 40 us -> 31 us a move), and on NumPy it is computed on components (12 us).
    # Matrix points keep the block product.
    def left_exp(self, x, M):
        if self.matrix_points:
            return super().left_exp(x, M)
        xp = self._point_namespace(x, M)
        if xp is not None:
            m, s = components(M, xp), self._size
            return assemble(self._product_components(*self._exp_components(components(x, xp)),
                                                     m[:s], m[s:]), xp)
        return self._product(*self._exp_parts(x), *self.unpack(M))

    def right_exp(self, M, x):
        if self.matrix_points:
            return super().right_exp(M, x)
        xp = self._point_namespace(M, x)
        if xp is not None:
            m, s = components(M, xp), self._size
            return assemble(self._product_components(m[:s], m[s:],
                                                     *self._exp_components(components(x, xp))), xp)
        return self._product(*self.unpack(M), *self._exp_parts(x))

    def _point_namespace(self, *arrays):
        """The namespace (:func:`~lieflow._backend.kernel_namespace`) in which to compute a
        product on components (:meth:`_product_components`), or None for the general
        composition (:meth:`_product`): for a ``G`` without the kernels, and on JAX, where
        XLA compiles the composition of ``G``'s array kernels into a faster loop (the
        spacecraft's compiled rkmk4 on S^3's bundle: 0.83 us of CPU time per step, against
        1.0-1.3 on components)."""
        if not self._point_components:
            return None
        xp = kernel_namespace(*arrays)
        return xp if xp is FLOATS or xp is np else None

    def log(self, M):
        # Table II, row 2
        g, w = self.unpack(M)
        v = self.G.log(g)
        return self.join_vector(v, self.G.dexpinv(v, w, self.side))

    # --- group operations ---------------------------------------------------------
    def identity(self, batch_shape=()):
        g = self.G.identity(batch_shape)
        return self.pack(g, np.zeros(tuple(batch_shape) + (self.G.dim,)))

    def compose(self, a, b):
        """Table I: ``(g1 g2, Ad_{g2^-1} w1 + w2)`` (left), ``(g1 g2, Ad_{g1} w2 + w1)``
        (right); the matrix product for a matrix group."""
        if self.matrix_points:
            return self._matrix_product(a, b)
        return self._product(*self.unpack(a), *self.unpack(b))

    # XLA:CPU (JAX 0.10) hands a dot of 8 x 8 or larger matrices to its YNNPACK library
    # fusion, and a loop that contains one is not compiled into one function (the
    # small-loop hoisting that lieflow.jax_runtime.LOOP_FLAG enables skips it): each of
    # the step's ~180 kernels is then dispatched on its own. SE(3)'s bundle (8 x 8
    # points) took 23-25 us per compiled rkmk4 step of the multirotor so, against 1.4-1.9
    # for its direct product; taken by blocks (three 4 x 4 products, which XLA keeps as
    # its own dots), 3.1-3.7 us (tests/test_tangent_bundle.py checks that no library
    # fusion is left). NumPy keeps the one matrix product: 1.3 us for two 8 x 8
    # elements, against 16 us by blocks.
    def _matrix_product(self, a, b):
        """``a b`` for ``2n x 2n`` matrices of the form ``[[A, B], [0, A]]`` (elements, and
        algebra elements from :meth:`hat`): ``[[A E, A F + B E], [0, A E]]``."""
        if type(a) is np.ndarray and type(b) is np.ndarray:
            return a @ b
        (A, B), (E, F) = self._blocks(a), self._blocks(b)
        diagonal = A @ E
        return block_matrix([[diagonal, A @ F + B @ E], [None, diagonal]])

    def _product(self, g1, w1, g2, w2):
        """Table I's product ``(g1, w1) (g2, w2)``, packed."""
        G = self.G
        if self.side == "left":
            return self.pack(G.compose(g1, g2), G.Ad(G.inverse(g2), w1) + w2)
        return self.pack(G.compose(g1, g2), G.Ad(g1, w2) + w1)

    def inverse(self, M):
        # Table I: (g^-1, -Ad_g w) left, (g^-1, -Ad_{g^-1} w) right
        g, w = self.unpack(M)
        g_inv = self.G.inverse(g)
        return self.pack(g_inv, -self.G.Ad(g if self.side == "left" else g_inv, w))

    def project(self, M):
        """``g`` projected onto ``G``; ``w`` the algebra vector of the trivialised corner
        (least squares), so the block structure is exact again."""
        M = np.asarray(M, dtype=float)
        if not self.matrix_points:
            g, w = self.unpack(M)
            return self.pack(self.G.project(g), w)
        g, corner = self._blocks(M)
        g_inv = np.linalg.inv(g)
        W = g_inv @ corner if self.side == "left" else corner @ g_inv
        return self.pack(self.G.project(g), self.G.vee(W))

    def defects(self, M):
        """Block structure of ``M`` and ``G``'s defects of its diagonal block.

        Labels: ``||lower-left block||``, ``||lower-right - upper-left block||``,
        ``||W - hat(vee(W))||`` (``W`` the trivialised off-diagonal block, which must lie
        in the algebra) and ``G: <G's label>``.
        """
        M = np.asarray(M, dtype=float)
        if not self.matrix_points:
            return {f"G: {label}": value for label, value in self.G.defects(self.unpack(M)[0]).items()}
        m = self.G.n
        g, corner = self._blocks(M)
        g_inv = np.linalg.pinv(g)  # not G.inverse: g may be off the group (or singular) here
        W = g_inv @ corner if self.side == "left" else corner @ g_inv
        out = {f"G: {label}": value for label, value in self.G.defects(g).items()}
        out["||lower-left block||"] = np.linalg.norm(M[..., m:, :m], axis=(-2, -1))
        out["||lower-right - upper-left block||"] = np.linalg.norm(M[..., m:, m:] - g,
                                                                   axis=(-2, -1))
        out["||W - hat(vee(W))||"] = np.linalg.norm(W - self.G.hat(self.G.vee(W)),
                                                    axis=(-2, -1))
        return out

    # --- adjoint representations --------------------------------------------------
    def Ad(self, M, x):
        # Table II, row 3: M hat(v, u) M^-1 in the block representation
        g, w = self.unpack(M)
        v, u = self.split_vector(x)
        Ad_v = self.G.Ad(g, v)
        if self.side == "left":
            return self.join_vector(Ad_v, self.G.Ad(g, u - self.G.bracket(v, w)))
        return self.join_vector(Ad_v, self.G.Ad(g, u) - self.G.bracket(Ad_v, w))

    def ad(self, x):
        v, u = self.split_vector(x)
        ad_v = self.G.ad(v)
        return block_matrix([[ad_v, None], [self.G.ad(u), ad_v]])

    def bracket(self, a, b):
        # Table II, row 4, the same for both sides
        v1, u1 = self.split_vector(a)
        v2, u2 = self.split_vector(b)
        G = self.G
        return self.join_vector(G.bracket(v1, v2), G.bracket(v1, u2) - G.bracket(v2, u1))

    # --- derivative of exp --------------------------------------------------------
    def _dexp_right(self, x, y):
        # [[A, 0], [C, A]] (class docstring), on (v2, u2) in that order
        if not self._algebra_components:
            return super()._dexp_right(x, y)
        xp = kernel_namespace(x, y)
        return assemble(self._dexp_parts(components(x, xp), components(y, xp)), xp)

    def _dexpinv_right(self, x, y):
        # Table II, row 5, acting on (v2, u2) in that order (ERRATA 9), in block form
        if self._algebra_components:
            xp = kernel_namespace(x, y)
            return assemble(self._dexpinv_parts(components(x, xp), components(y, xp)), xp)
        # A^-1 from G, C a = dexp_{(v,u)}(a, 0)'s lower half from the series (class docstring)
        v, u = self.split_vector(x)
        v2, u2 = self.split_vector(y)
        G = self.G
        a = G.dexpinv(v, v2, "right")
        corner = self.split_vector(super()._dexp_right(x, self.join_vector(a, 0.0 * a)))[1]
        return self.join_vector(a, G.dexpinv(v, u2 - corner, "right"))

    # --- on components ------------------------------------------------------------
    # Where G has its kernels on components (SO(3), S^3: lieflow.groups.so3.
    # RotationAlgebra and lieflow.groups.s3; SE(3): lieflow.groups.se3), the bundle's
    # kernels take the components of their arguments once, compose G's kernels on them
    # and assemble once: the formulas of the class docstring in the floating-point
    # operations of G's array kernels (one point or a batch: the same numbers as composing
    # those, bit for bit), without converting to arrays and back between G's kernels and
    # without splitting and joining vectors. On one point (Python floats: the steps of
    # benchmarks/second_order.py), measured per call (CPU time, best of 9 x 20000):
    # SE(3) x| se(3)'s dexpinv 56 -> 43 us, S^3 x| su(2)'s 22 -> 13 us and its right_exp
    # 31 -> 12 us (rkmk4's semidirect/direct time per step, the spacecraft: 1.66 -> 1.1).
    # Products stay on G's array kernels under JAX (_point_namespace).

    def _halves(self, x):
        """The components ``x`` of an algebra vector split into those of ``(v, u)``."""
        k = self.G.dim
        return x[:k], x[k:]

    def _dexp_parts(self, x, y):
        """``dexp_{x,right}(y)`` on components: ``(A v2, C v2 + A u2)``."""
        G = self.G
        (v, u), (v2, u2) = self._halves(x), self._halves(y)
        corner = G.dexp_right_derivative_components(v, u, v2)
        return G.dexp_right_components(v, v2) + _add(corner, G.dexp_right_components(v, u2))

    def _dexpinv_parts(self, x, y):
        """``dexpinv_{x,right}(y)`` on components: ``(a, A^-1 (u2 - C a))``,
        ``a = A^-1 v2``; or, where ``G`` has the derivative of its dexpinv,
        ``(a, D(A^-1)[u] v2 + A^-1 u2)`` (class docstring)."""
        G = self.G
        (v, u), (v2, u2) = self._halves(x), self._halves(y)
        a = G.dexpinv_right_components(v, v2)
        inverse_derivative = getattr(G, "dexpinv_right_derivative_components", None)
        if inverse_derivative is not None:
            return a + _add(inverse_derivative(v, u, v2), G.dexpinv_right_components(v, u2))
        corner = G.dexp_right_derivative_components(v, u, a)
        return a + G.dexpinv_right_components(v, [p - q for p, q in zip(u2, corner)])

    def _exp_components(self, x):
        """``(exp_G v, dexp_{v,side} u)`` (:meth:`_exp_parts`) on components, for points
        stored as vectors; ``dexp_{v,left} = dexp_{-v,right}``."""
        G = self.G
        v, u = self._halves(x)
        oriented = v if self.side == "right" else [-c for c in v]
        return G.exp_components(v), G.dexp_right_components(oriented, u)

    def _product_components(self, g1, w1, g2, w2):
        """Table I's product on components: :meth:`_product`'s operations, in its order
        (tests/test_closed_forms.py compares the two bit for bit)."""
        G = self.G
        if self.side == "left":
            return G.compose_components(g1, g2) + _add(G.Ad_components(G.inverse_components(g2), w1), w2)
        return G.compose_components(g1, g2) + _add(G.Ad_components(g1, w2), w1)


def _add(a, b):
    """``a + b`` on components."""
    return [p + q for p, q in zip(a, b)]
