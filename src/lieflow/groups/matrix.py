"""A generic matrix Lie group given by a basis of its algebra.

``exp`` is ``scipy.linalg.expm``, ``log`` is ``scipy.linalg.logm`` projected onto the
algebra, ``ad`` comes from the structure constants ``[E_i, E_j] = sum_k C_ijk E_k``,
and ``dexp``/``dexpinv`` are the series of :mod:`lieflow.groups.base`. This is the
reference every closed form is tested against, and it works for any matrix group
(``GL(n)``, ``SO(n)``, ``SL(n)``, ...), on NumPy only.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import scipy.linalg

from .base import LieGroup


class MatrixGroup(LieGroup):
    """Matrix group with algebra spanned by ``basis`` (shape ``(dim, n, n)``).

    Parameters
    ----------
    basis : array_like, shape (dim, n, n)
        Linearly independent matrices spanning the Lie algebra (closed under the
        commutator); algebra vectors are coordinates in this basis.
    name : str
        Display name.
    defects : callable, optional
        ``g -> dict(label -> array)`` measuring distance from the group (see
        :meth:`LieGroup.defects`); defaults to invertibility only.
    quadratic : bool
        Whether the Cayley map takes the algebra into the group.
    projection : callable, optional
        ``g -> nearest element`` (:meth:`project`); without one, only invertible
        matrices are required (GL) and ``project`` returns ``g``.
    logarithm : callable, optional
        ``(n, n) -> (n, n)``, the logarithm of one element (:meth:`log`); without one,
        ``scipy.linalg.logm``, refused (``ValueError``) where it is not real.
    exact_dexpinv : bool
        If False (the default), integrators of order ``p`` truncate the ``dexpinv``
        series at ``ad_u^(p-2)`` (enough for order ``p``, REFERENCES 1.2) instead of
        summing it to round-off; ``dexpinv(u, v)`` itself always sums to round-off.
    """

    traceable = False  # scipy.linalg.expm and logm, NumPy only

    def __init__(self, basis, name="G", defects=None, quadratic=False, exact_dexpinv=False,
                 projection=None, logarithm=None):
        basis = np.asarray(basis, dtype=float)
        if basis.ndim != 3 or basis.shape[1] != basis.shape[2]:
            raise ValueError(f"basis must have shape (dim, n, n); got {basis.shape}")
        self.basis = basis
        self.dim, self.n = basis.shape[0], basis.shape[1]
        flat = basis.reshape(self.dim, -1)
        if np.linalg.matrix_rank(flat) != self.dim:
            raise ValueError("basis matrices are linearly dependent")
        self._dual = np.linalg.pinv(flat)  # (n*n, dim): vee(X) = X.flat @ dual
        self.name = name
        self._defects = defects
        self._projection = projection
        self._logarithm = logarithm
        self.quadratic = quadratic
        self.exact_dexpinv = exact_dexpinv
        C = np.empty((self.dim, self.dim, self.dim))
        for i, j in itertools.product(range(self.dim), repeat=2):
            comm = basis[i] @ basis[j] - basis[j] @ basis[i]
            C[i, j] = comm.reshape(-1) @ self._dual
            if not np.allclose(np.einsum("k,kab->ab", C[i, j], basis), comm, atol=1e-12):
                raise ValueError("basis does not span a Lie algebra: a commutator leaves its span")
        self.structure_constants = C

    def hat(self, v):
        return np.einsum("...i,iab->...ab", np.asarray(v, dtype=float), self.basis)

    def vee(self, X):
        X = np.asarray(X, dtype=float)
        return X.reshape(X.shape[:-2] + (self.n * self.n,)) @ self._dual

    def exp(self, v):
        return _batched(scipy.linalg.expm, self.hat(v))

    def log(self, g):
        logarithm = self._logarithm or self._principal_log
        return self.vee(_batched(logarithm, np.asarray(g, dtype=float)))

    def _principal_log(self, m):
        """``scipy.linalg.logm(m)`` when it is real; else (an eigenvalue on the negative real
        axis, where the principal logarithm is complex or not unique) a ``ValueError``."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # logm's accuracy estimate
            L = scipy.linalg.logm(m)
        if np.iscomplexobj(L):
            if np.abs(L.imag).max() > 1e-10 * max(1.0, np.abs(L.real).max()):
                raise ValueError(
                    f"{self.name}.log: this element has no real principal logarithm (an "
                    "eigenvalue lies on the negative real axis, e.g. a rotation by pi or -I): "
                    "lieflow's log is the principal branch")
            L = L.real
        return L

    def ad(self, u):
        # ad(u)[k, j] = sum_i u_i C[i, j, k]
        return np.einsum("...i,ijk->...kj", np.asarray(u, dtype=float), self.structure_constants)

    def bracket(self, a, b):
        return np.einsum("...i,...j,ijk->...k", np.asarray(a, float), np.asarray(b, float),
                         self.structure_constants)

    def project(self, g):
        return self._projection(g) if self._projection is not None else np.asarray(g, float) + 0.0

    def defects(self, g):
        if self._defects is None:
            return super().defects(g)
        return self._defects(np.asarray(g, dtype=float))


def _batched(fn, mats):
    """Apply a function of one square matrix over leading axes."""
    flat = mats.reshape((-1,) + mats.shape[-2:])
    return np.stack([fn(m) for m in flat]).reshape(mats.shape)


def _unit(n, i, j):
    e = np.zeros((n, n))
    e[i, j] = 1.0
    return e


def GL(n: int) -> MatrixGroup:
    """General linear group ``GL(n)``; algebra basis ``E_ij`` in row-major order."""
    basis = [_unit(n, i, j) for i in range(n) for j in range(n)]
    group = MatrixGroup(basis, name=f"GL({n})")
    group.symbol = f"GL({n})"
    return group


def _unit_determinant(g):
    """``g / det(g)^(1/n)``: the nearest element of SL(n) along the scaling (det > 0)."""
    g = np.asarray(g, dtype=float)
    det = np.linalg.det(g)
    if np.any(det <= 0):
        raise ValueError("SL(n).project needs det(g) > 0 (a scaling cannot fix the sign)")
    return g / (det ** (1.0 / g.shape[-1]))[..., None, None]


def SO(n: int) -> MatrixGroup:
    """Special orthogonal group ``SO(n)``.

    The basis is ``E_ij - E_ji`` for ``i < j`` except for ``n = 3``, where it is the
    cross-product basis of :class:`lieflow.SO3` (``hat(w) v = w x v``), so the two
    implementations share coordinates.
    """
    if n == 3:
        basis = [_unit(3, 2, 1) - _unit(3, 1, 2), _unit(3, 0, 2) - _unit(3, 2, 0),
                 _unit(3, 1, 0) - _unit(3, 0, 1)]
    else:
        basis = [_unit(n, j, i) - _unit(n, i, j) for i in range(n) for j in range(i + 1, n)]
    group = MatrixGroup(basis, name=f"SO({n})", defects=orthogonality_defects, quadratic=True,
                        projection=nearest_rotation, logarithm=rotation_logarithm)
    group.symbol = f"SO({n})"
    return group


def SL(n: int) -> MatrixGroup:
    """Special linear group ``SL(n)``: off-diagonal ``E_ij`` then ``E_ii - E_nn``."""
    basis = [_unit(n, i, j) for i in range(n) for j in range(n) if i != j]
    basis += [_unit(n, i, i) - _unit(n, n - 1, n - 1) for i in range(n - 1)]
    group = MatrixGroup(basis, name=f"SL({n})", defects=_det_defect, projection=_unit_determinant)
    group.symbol = f"SL({n})"
    return group


def nearest_rotation(R):
    """The rotation nearest to ``R`` ``(..., n, n)`` in the Frobenius norm: the orthogonal
    polar factor ``U diag(1, .., 1, det(U V^T)) V^T`` of ``R = U S V^T`` (Higham, *Functions
    of Matrices*, 2008, sec. 8.1); the sign fix keeps ``det = +1``."""
    R = np.asarray(R, dtype=float)
    U, _, Vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(U @ Vt))
    U = np.concatenate([U[..., :-1], U[..., -1:] * d[..., None, None]], axis=-1)
    return U @ Vt


def rotation_logarithm(R):
    """A real logarithm ``L`` (skew-symmetric) of one rotation ``R`` ``(n, n)``, with
    ``exp(L) = R`` and every rotation angle in ``[-pi, pi]``, also at angle pi, where
    ``logm`` is complex and loses accuracy nearby (3.7e-9 at ``pi - 1e-12``).

    From the real Schur form ``R = Z T Z^T`` (Golub & Van Loan, *Matrix Computations*,
    7.4.1): ``R`` is normal, so ``T`` is block diagonal up to round-off, with ``2 x 2``
    rotations by ``phi = atan2(sin, cos)`` (logarithm ``phi [[0, -1], [1, 0]]``) and
    ``1 x 1`` blocks ``+1`` (logarithm 0) or ``-1``, which come in pairs when ``det R =
    1``; each pair is a rotation by pi in the plane of its two Schur vectors.
    """
    T, Z = scipy.linalg.schur(R, output="real")
    n = len(T)
    logT = np.zeros((n, n))
    half_turns, i = [], 0
    while i < n:
        if i + 1 < n and abs(T[i + 1, i]) > 0.0:  # a 2 x 2 block
            phi = np.arctan2(0.5 * (T[i + 1, i] - T[i, i + 1]), 0.5 * (T[i, i] + T[i + 1, i + 1]))
            logT[i + 1, i], logT[i, i + 1] = phi, -phi
            i += 2
            continue
        if T[i, i] < 0.0:
            half_turns.append(i)
        i += 1
    if len(half_turns) % 2:
        raise ValueError("SO(n).log: det(R) = -1 (an odd number of eigenvalues -1): R is not "
                         "a rotation; SO(n).project(R) gives the nearest rotation")
    for a, b in zip(half_turns[::2], half_turns[1::2]):
        logT[b, a], logT[a, b] = np.pi, -np.pi
    L = Z @ logT @ Z.T
    return 0.5 * (L - L.T)  # skew-symmetric to round-off: make it exactly so


def orthogonality_defects(R):
    """``||R^T R - I||`` (Frobenius) and ``|det R - 1|`` for ``(..., n, n)`` matrices."""
    R = np.asarray(R, dtype=float)
    eye = np.eye(R.shape[-1])
    return {
        "||R^T R - I||": np.linalg.norm(np.swapaxes(R, -1, -2) @ R - eye, axis=(-2, -1)),
        "|det R - 1|": np.abs(np.linalg.det(R) - 1.0),
    }


def _det_defect(g):
    return {"|det g - 1|": np.abs(np.linalg.det(g) - 1.0)}
