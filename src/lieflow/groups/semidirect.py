"""The tangent bundle ``TG = G x| g`` of a matrix group, seed appendix D, Tables I-II.

``TG`` is represented faithfully by ``2n x 2n`` block matrices,

* left trivialised:  ``(g, w) <-> [[g, g hat(w)], [0, g]]``, so that the matrix product
  is Table I's ``(g1, w1) * (g2, w2) = (g1 g2, Ad_{g2^-1} w1 + w2)``;
* right trivialised: ``(g, w) <-> [[g, hat(w) g], [0, g]]``, giving
  ``(g1 g2, Ad_{g1} w2 + w1)``. (The seed's Example 30 writes ``Ad_{g2}`` where
  Table I, and this product, have ``Ad_{g2^-1}``.)

In both, the algebra is ``(v, u) <-> [[hat v, hat u], [0, hat v]]``: the dual numbers
``v + eps u`` (``eps^2 = 0``) over ``g``. Every formula below is derived from this
representation and reuses ``G``'s own functions:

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

import numpy as np

from .._backend import asarray, namespace
from .base import LieGroup
from .product import block_matrix


class SemidirectProduct(LieGroup):
    """``G x| g`` with the adjoint action, left or right trivialised.

    Shapes: elements ``(..., 2n, 2n)`` (``n = G.n``), algebra vectors
    ``(..., 2 dim)`` ordered ``(v, u)``, ``v`` (the ``G`` part) first. :meth:`pack` and
    :meth:`unpack` go between ``(g, w)`` and the matrix, :meth:`split_vector` and
    :meth:`join_vector` between ``(v, u)`` and the algebra vector.

    ``ad_{(v,u)} = [[ad_v, 0], [ad_u, ad_v]]`` is block lower-triangular, and so is
    ``dexp_{(v,u)} = [[dexp_v, 0], [C, dexp_v]]`` with ``C w = d/dt dexp_{v+tu}(w)`` at
    ``t = 0``, since ``f(ad_v + eps ad_u) = f(ad_v) + eps Df(ad_v)[ad_u]``. ``C`` needs
    the derivative of ``G``'s dexp in ``v``, which the group interface does not give, so
    ``dexp`` is the base class's series in the closed-form bracket. The series is
    entire, but its terms cancel, so its error grows like ``eps e^|ad_v|``: round-off
    for the angles below 2 pi that ``log`` and steps produce, 4e-14 at
    ``|ad_v| = 10``, 1e-9 at 20. ``dexpinv`` is the exact block inverse
    ``[[A, 0], [C, A]]^-1 = [[A^-1, 0], [-A^-1 C A^-1, A^-1]]`` with ``A^-1 = dexpinv_v``
    from ``G`` (its closed form where it has one) and ``C`` from that series, so it is
    exact wherever ``G.dexpinv`` is, up to the round-off of ``C``.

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
        self.n = 2 * G.n
        # cay(v + eps u) = cay(v) + eps Dcay_v(u) stays in TG when cay maps g into G
        self.quadratic = G.quadratic
        self.exact_dexpinv = G.exact_dexpinv

    # --- between (g, w) and the matrix -------------------------------------------
    def pack(self, g, w):
        """``(g, w)`` (``(..., n, n)``, ``(..., dim)``) -> element ``(..., 2n, 2n)``."""
        W = self.G.hat(w)
        corner = g @ W if self.side == "left" else W @ g
        return block_matrix([[g, corner], [None, g]])

    def unpack(self, M):
        """Element ``(..., 2n, 2n)`` -> ``(g, w)``; inverse of :meth:`pack`."""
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
        xp = namespace(v, u)
        v, u = asarray(v, xp), asarray(u, xp)
        shape = np.broadcast_shapes(v.shape, u.shape)
        return xp.concatenate([xp.broadcast_to(v, shape), xp.broadcast_to(u, shape)], axis=-1)

    def _blocks(self, M):
        m = self.G.n
        M = asarray(M)
        return M[..., :m, :m], M[..., :m, m:]

    # --- required -----------------------------------------------------------------
    def hat(self, x):
        v, u = self.split_vector(x)
        V = self.G.hat(v)
        return block_matrix([[V, self.G.hat(u)], [None, V]])

    def vee(self, X):
        V, U = self._blocks(X)
        return self.join_vector(self.G.vee(V), self.G.vee(U))

    def exp(self, x):
        # Table II, row 1 (module docstring)
        v, u = self.split_vector(x)
        return self.pack(self.G.exp(v), self.G.dexp(v, u, self.side))

    def log(self, M):
        # Table II, row 2
        g, w = self.unpack(M)
        v = self.G.log(g)
        return self.join_vector(v, self.G.dexpinv(v, w, self.side))

    # --- group operations ---------------------------------------------------------
    def inverse(self, M):
        # Table I: (g^-1, -Ad_g w) left, (g^-1, -Ad_{g^-1} w) right
        g, w = self.unpack(M)
        g_inv = self.G.inverse(g)
        return self.pack(g_inv, -self.G.Ad(g if self.side == "left" else g_inv, w))

    def defects(self, M):
        """Block structure of ``M`` and ``G``'s defects of its diagonal block.

        Labels: ``||lower-left block||``, ``||lower-right - upper-left block||``,
        ``||W - hat(vee(W))||`` (``W`` the trivialised off-diagonal block, which must lie
        in the algebra) and ``G: <G's label>``.
        """
        M = np.asarray(M, dtype=float)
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
    def _dexpinv_right(self, x, y):
        # Table II, row 5, acting on (v2, u2) in that order (ERRATA 9), in block form
        v, _ = self.split_vector(x)
        v2, u2 = self.split_vector(y)
        a = self.G.dexpinv(v, v2, "right")
        # dexp_{(v,u)}(a, 0) = (dexp_v a, C a)
        _, c_a = self.split_vector(self._dexp_right(x, self.join_vector(a, 0.0 * a)))
        return self.join_vector(a, self.G.dexpinv(v, u2 - c_a, "right"))
