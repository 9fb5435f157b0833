"""Direct products ``G_1 x G_2 x ...`` of Lie groups: block-diagonal matrices, or, when a
factor is not stored as matrices (``lf.S3``), the concatenation of the factors' points.

Every operation acts factor by factor and calls the factors' own functions, so their
closed forms (``exp``, ``log``, ``dexp``, ``dexpinv``, ``Ad``, ...) carry over unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from .._backend import asarray, namespace
from .base import LieGroup


class DirectProduct(LieGroup):
    """The direct product of the groups ``factors``.

    Shapes: when every factor is a matrix group an element is ``diag(g_1, g_2, ...)``,
    ``(..., n, n)`` with ``n = sum n_i``; otherwise (``matrix_points`` False) it is the
    concatenation of the factors' points, each flattened, ``(..., sum size_i)``. An
    algebra vector is the concatenation ``(v_1, v_2, ...)``, ``(..., dim)`` with
    ``dim = sum dim_i``. Use :meth:`split` / :meth:`join` to go between an element and
    its factors, :meth:`split_vector` / :meth:`join_vector` for algebra vectors.

    Parameters
    ----------
    *factors : LieGroup
        Two or more groups.
    """

    def __init__(self, *factors: LieGroup):
        if len(factors) < 2:
            raise ValueError(f"DirectProduct needs at least two factors; got {len(factors)}")
        for G in factors:
            if not isinstance(G, LieGroup):
                raise TypeError(f"DirectProduct factors must be LieGroup instances; got {G!r}")
        self.factors = tuple(factors)
        self.name = " x ".join(G.name for G in factors)
        self.dim = sum(G.dim for G in factors)
        self.matrix_points = all(G.matrix_points for G in factors)
        self.quadratic = self.matrix_points and all(G.quadratic for G in factors)
        self.exact_dexpinv = all(G.exact_dexpinv for G in factors)
        self.traceable = all(G.traceable for G in factors)
        # Python ints: slicing with them is cheaper than with NumPy integers
        self._dim_offsets = [int(k) for k in np.cumsum([0] + [G.dim for G in factors])]
        self._dim_slices = [slice(a, b) for a, b in zip(self._dim_offsets, self._dim_offsets[1:])]
        if self.matrix_points:
            self.n = sum(G.n for G in factors)
            self._n_offsets = [int(k) for k in np.cumsum([0] + [G.n for G in factors])]
        else:
            self._n_offsets = _offsets(math.prod(G.point_shape) for G in factors)
            self._point_shapes = [G.point_shape for G in factors]
            # every factor's points are vectors: one element splits into plain slices
            self._vector_parts = all(len(s) == 1 for s in self._point_shapes)
            hats = [np.shape(G.hat(np.zeros(G.dim))) for G in factors]
            self._hat_shapes, self._hat_offsets = hats, _offsets(math.prod(h) for h in hats)
        o = self._n_offsets
        if self.matrix_points:
            blocks = [(slice(a, b), slice(a, b)) for a, b in zip(o, o[1:])]
        elif self._vector_parts:
            blocks = [slice(a, b) for a, b in zip(o, o[1:])]
        else:  # a factor's points need a reshape: no one-point path (_one_point is never true)
            blocks = None
        #: the axes of one element, when its factors' elements are plain slices of it (a
        #: block of the diagonal, a stretch of the vector); None otherwise
        self._point_ndim = None if blocks is None else len(self.point_shape)
        #: ``(factor, its slice of an algebra vector, its slice of one element)``
        self._parts = tuple(zip(self.factors, self._dim_slices, blocks or [None] * len(factors)))

    @property
    def point_shape(self) -> tuple:
        return (self.n, self.n) if self.matrix_points else (self._n_offsets[-1],)

    # --- one point ----------------------------------------------------------------
    # Every unbatched step calls the kernels below on one element and one algebra vector
    # (NumPy arrays of the element's and of one axis). Then each factor's part is a plain
    # slice of them and the result the concatenation (or the block diagonal) of the
    # factors' results: the general path's values in the general path's order, without its
    # list of splits, its broadcasting and its type tests per part. Measured on the
    # spacecraft's S3 x R^3 (timeit, one call through the System of a right action): a
    # move (right_exp) 12.0 -> 7.8 us, the left dexpinv 10.6 -> 8.1 us, of which the
    # factors' kernels are 4.3 and 4.9; tests/test_overhead_paths.py checks them against
    # the general path bit for bit.

    def _one_point(self, g, v):
        """True when ``g`` is one element and ``v`` one algebra vector, both NumPy arrays,
        and the factors' parts of ``g`` are slices (:attr:`_point_ndim`)."""
        return (type(g) is np.ndarray and type(v) is np.ndarray and v.ndim == 1
                and g.ndim == self._point_ndim)

    def _join_one(self, blocks):
        """:meth:`join` of the factors' elements of one point (each unbatched)."""
        return self._diagonal(blocks) if self.matrix_points else np.concatenate(blocks)

    # --- between the product and its factors -------------------------------------
    def split_vector(self, v):
        """``(..., dim)`` -> list of the factors' algebra vectors ``(..., dim_i)``."""
        if type(v) is np.ndarray and v.ndim == 1:  # one vector (every unbatched step): slices
            return [v[s] for s in self._dim_slices]
        v = asarray(v)
        return [v[..., s] for s in self._dim_slices]

    def join_vector(self, parts):
        """Inverse of :meth:`split_vector`: concatenate ``(..., dim_i)`` vectors."""
        for p in parts:
            if type(p) is not np.ndarray or p.ndim != 1:
                break
        else:
            return np.concatenate(parts)  # one vector (every unbatched step): no broadcasting
        xp = namespace(*parts)
        parts = [asarray(p, xp) for p in parts]
        shape = np.broadcast_shapes(*(p.shape[:-1] for p in parts))
        return xp.concatenate([xp.broadcast_to(p, shape + p.shape[-1:]) for p in parts], axis=-1)

    def split(self, g):
        """Element(s) -> list of the factors' elements (the diagonal blocks
        ``(..., n_i, n_i)``, or each factor's slice reshaped to its ``point_shape``)."""
        if type(g) is np.ndarray and g.ndim == self._point_ndim:  # one element: slices
            return [g[p[2]] for p in self._parts]
        g = asarray(g)
        o = self._n_offsets
        if not self.matrix_points:
            return unflatten(g, o, self._point_shapes)
        return [g[..., o[i]:o[i + 1], o[i]:o[i + 1]] for i in range(len(self.factors))]

    def join(self, blocks):
        """Inverse of :meth:`split`: the block-diagonal matrix ``diag(g_1, g_2, ...)``, or
        the concatenation of the flattened factor elements."""
        if not self.matrix_points:
            return flatten(blocks, self._point_shapes)
        return self._diagonal(blocks)

    def _diagonal(self, blocks):
        """The block-diagonal matrix of square ``blocks``."""
        if all(type(b) is np.ndarray and b.ndim == 2 for b in blocks):
            # one matrix (an element, or the n_i or dim_i square blocks of Ad and ad):
            # write the blocks into zeros
            size = sum(b.shape[0] for b in blocks)
            out = np.zeros((size, size))
            at = 0
            for b in blocks:
                out[at:at + b.shape[0], at:at + b.shape[1]] = b
                at += b.shape[0]
            return out
        k = len(blocks)
        return block_matrix([[blocks[i] if i == j else None for j in range(k)] for i in range(k)])

    # --- required -----------------------------------------------------------------
    def hat(self, v):
        hats = [G.hat(p) for G, p in zip(self.factors, self.split_vector(v))]
        return self._diagonal(hats) if self.matrix_points else flatten(hats, self._hat_shapes)

    def vee(self, X):
        if self.matrix_points:
            parts = self.split(X)
        else:
            parts = unflatten(asarray(X), self._hat_offsets, self._hat_shapes)
        return self.join_vector([G.vee(b) for G, b in zip(self.factors, parts)])

    def exp(self, v):
        return self.join([G.exp(p) for G, p in zip(self.factors, self.split_vector(v))])

    def log(self, g):
        return self.join_vector([G.log(b) for G, b in zip(self.factors, self.split(g))])

    # --- how points are stored ----------------------------------------------------
    def matrix(self, g):
        if self.matrix_points:
            return g
        return self._diagonal([G.matrix(x) for G, x in zip(self.factors, self.split(g))])

    def hat_matrix(self, v):
        return self._diagonal([G.hat_matrix(p) for G, p in zip(self.factors, self.split_vector(v))])

    def left_velocity(self, xi, g):
        if self.matrix_points:
            return super().left_velocity(xi, g)
        if self._one_point(g, xi):
            return np.concatenate([G.left_velocity(xi[s], g[b]) for G, s, b in self._parts])
        return self.join([G.left_velocity(p, x) for G, p, x in zip(
            self.factors, self.split_vector(xi), self.split(g))])

    def right_velocity(self, g, xi):
        if self.matrix_points:
            return super().right_velocity(g, xi)
        if self._one_point(g, xi):
            return np.concatenate([G.right_velocity(g[b], xi[s]) for G, s, b in self._parts])
        return self.join([G.right_velocity(x, p) for G, x, p in zip(
            self.factors, self.split(g), self.split_vector(xi))])

    def left_exp(self, u, g):
        """``exp(u) g`` factor by factor, through each factor's fused kernel."""
        if self._one_point(g, u):
            return self._join_one([G.left_exp(u[s], g[b]) for G, s, b in self._parts])
        return self.join([G.left_exp(p, x) for G, p, x in zip(
            self.factors, self.split_vector(u), self.split(g))])

    def right_exp(self, g, u):
        """``g exp(u)`` factor by factor, through each factor's fused kernel."""
        if self._one_point(g, u):
            return self._join_one([G.right_exp(g[b], u[s]) for G, s, b in self._parts])
        return self.join([G.right_exp(x, p) for G, x, p in zip(
            self.factors, self.split(g), self.split_vector(u))])

    # --- group operations ---------------------------------------------------------
    def identity(self, batch_shape=()):
        return self.join([G.identity(batch_shape) for G in self.factors])

    def compose(self, a, b):
        return self.join([G.compose(x, y) for G, x, y in zip(self.factors, self.split(a),
                                                            self.split(b))])

    def inverse(self, a):
        return self.join([G.inverse(x) for G, x in zip(self.factors, self.split(a))])

    def project(self, g):
        """Each factor projected (off-diagonal blocks dropped)."""
        return self.join([G.project(x) for G, x in zip(self.factors, self.split(g))])

    def defects(self, g):
        """Each factor's defects of its diagonal block, and the size of the off-diagonal part."""
        g = np.asarray(g, dtype=float)
        out = {}
        for i, (G, block) in enumerate(zip(self.factors, self.split(g))):
            for label, value in G.defects(block).items():
                out[f"factor {i} ({G.name}): {label}"] = value
        if not self.matrix_points:
            return out
        off = g - self.join(self.split(g))
        out["||off-diagonal blocks||"] = np.linalg.norm(off, axis=(-2, -1))
        return out

    # --- adjoint representations --------------------------------------------------
    def Ad(self, g, v):
        return self.join_vector([G.Ad(x, p) for G, x, p in zip(self.factors, self.split(g),
                                                             self.split_vector(v))])

    # the (dim, dim) matrices of Ad and ad are block diagonal however points are stored
    def Ad_matrix(self, g):
        return self._diagonal([G.Ad_matrix(x) for G, x in zip(self.factors, self.split(g))])

    def ad(self, u):
        return self._diagonal([G.ad(p) for G, p in zip(self.factors, self.split_vector(u))])

    def bracket(self, a, b):
        if _one_vector(a, b):
            return np.concatenate([G.bracket(a[s], b[s]) for G, s, _ in self._parts])
        return self.join_vector([G.bracket(x, y) for G, x, y in zip(
            self.factors, self.split_vector(a), self.split_vector(b))])

    # --- derivative of exp --------------------------------------------------------
    def _dexp_right(self, u, v):
        if _one_vector(u, v):
            return np.concatenate([G._dexp_right(u[s], v[s]) for G, s, _ in self._parts])
        return self.join_vector([G._dexp_right(x, y) for G, x, y in zip(
            self.factors, self.split_vector(u), self.split_vector(v))])

    def _dexpinv_right(self, u, v):
        if _one_vector(u, v):
            return np.concatenate([G._dexpinv_right(u[s], v[s]) for G, s, _ in self._parts])
        return self.join_vector([G._dexpinv_right(x, y) for G, x, y in zip(
            self.factors, self.split_vector(u), self.split_vector(v))])


def _one_vector(a, b) -> bool:
    """True when ``a`` and ``b`` are each one algebra vector, a NumPy array of one axis:
    the factors' parts are slices and the result their concatenation (the one-point
    path of :class:`DirectProduct`)."""
    return type(a) is np.ndarray and type(b) is np.ndarray and a.ndim == 1 and b.ndim == 1


def _offsets(sizes) -> list:
    """Python-int offsets ``[0, s_0, s_0 + s_1, ...]``."""
    return [int(k) for k in np.cumsum([0] + list(sizes))]


def unflatten(x, offsets, shapes):
    """The slices ``x[..., o_i:o_{i+1}]`` reshaped to ``shapes[i]``."""
    if x.ndim == 1 and all([len(s) == 1 for s in shapes]):  # one element of vector parts
        return [x[offsets[i]:offsets[i + 1]] for i in range(len(shapes))]
    batch = x.shape[:-1]
    return [x[..., offsets[i]:offsets[i + 1]] if len(s) == 1 else  # already the shape
            x[..., offsets[i]:offsets[i + 1]].reshape(batch + tuple(s))
            for i, s in enumerate(shapes)]


def flatten(parts, shapes):
    """Inverse of :func:`unflatten`: each part's trailing ``shapes[i]`` axes flattened,
    the parts broadcast and concatenated."""
    if all([type(p) is np.ndarray and p.ndim == len(s) for p, s in zip(parts, shapes)]):
        return np.concatenate([p.ravel() for p in parts])  # one element: nothing to broadcast
    xp = namespace(*parts)
    parts = [asarray(p, xp) for p in parts]
    batch = np.broadcast_shapes(*(p.shape[:p.ndim - len(s)] for p, s in zip(parts, shapes)))
    return xp.concatenate([xp.broadcast_to(p, batch + tuple(s)).reshape(batch + (-1,))
                           for p, s in zip(parts, shapes)], axis=-1)


def block_matrix(rows):
    """Assemble a batched block matrix from a nested list of ``(..., r_i, c_j)`` blocks.

    ``None`` stands for a zero block; its size is read from the other blocks of its
    block row and column. Leading axes broadcast. Builds the result by concatenation
    (no in-place writes), in the namespace of the blocks.
    """
    given = [b for row in rows for b in row if b is not None]
    if all(type(b) is np.ndarray and b.ndim == 2 for b in given):
        return _one_block_matrix(rows)
    xp = namespace(*given)
    given = [asarray(b, xp) for b in given]
    batch = np.broadcast_shapes(*(b.shape[:-2] for b in given))
    heights = [next(asarray(b).shape[-2] for b in row if b is not None) for row in rows]
    widths = [next(asarray(row[j]).shape[-1] for row in rows if row[j] is not None)
              for j in range(len(rows[0]))]

    def full(b, h, w):
        if b is None:
            return xp.zeros(batch + (h, w))
        return xp.broadcast_to(asarray(b, xp), batch + (h, w))

    return xp.concatenate(
        [xp.concatenate([full(b, h, w) for b, w in zip(row, widths)], axis=-1)
         for row, h in zip(rows, heights)], axis=-2)


def _one_block_matrix(rows):
    """:func:`block_matrix` for unbatched NumPy blocks, written into one zero matrix
    (a fraction of the cost of the broadcasting concatenation, which every unbatched
    step pays)."""
    heights = [next(b.shape[0] for b in row if b is not None) for row in rows]
    widths = [next(row[j].shape[1] for row in rows if row[j] is not None)
              for j in range(len(rows[0]))]
    out = np.zeros((sum(heights), sum(widths)))
    top = 0
    for row, height in zip(rows, heights):
        left = 0
        for b, width in zip(row, widths):
            if b is not None:
                out[top:top + height, left:left + width] = b
            left += width
        top += height
    return out
