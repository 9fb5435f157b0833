"""One generic suite over every group of ``tests/group_list.py`` (docs/design.md, testing policy).

Algebra samples come in three regimes, near identity (components ~1e-6), generic
(~0.5) and large (uniform in +-2.5), each shrunk where needed so that rotation angles
stay below 0.9 pi and ``ad_u`` keeps its spectral radius below pi (``log`` and
``dexpinv`` are singular at 2 pi, and the reference series, 80 terms at most, reaches
round-off only up to about pi), plus hostile vectors: 0, 1e-12, 1e-8 and a rotation
by pi - 1e-9 (and exactly pi for ``exp(log g)``). References are independent of the
code under test: ``scipy.linalg.expm`` of ``hat_matrix``, finite differences of it,
matrix commutators, and the generic Bernoulli-series ``MatrixGroup`` on ``G``'s own basis.

Elements need not be stored as matrices (S^3: 4-vectors), so wherever a test multiplies
elements or algebra elements as matrices it goes through the group's faithful
representation, ``G.matrix(g)`` and ``G.hat_matrix(v)`` (``expm(G.hat_matrix(v)) ==
G.matrix(G.exp(v))``), and reads algebra coordinates back with the reference's
least-squares ``vee`` in that basis. On a matrix group both maps are the identity, and
that ``vee`` is ``G.vee`` on algebra elements, so the tests mean there what they always did.

Errors are measured relative to ``max(1, |expected|)`` of each sample (see
:func:`assert_close`), so one tolerance serves O(1) and O(e^5) matrices alike.
"""

from __future__ import annotations

import functools
import re
import zlib

import numpy as np
import pytest
import scipy.linalg
from scipy.special import bernoulli, factorial

import lieflow as lf
from convergence import log_slope
from group_list import GROUPS
from lieflow.groups.matrix import GL, SO, MatrixGroup
from lieflow.groups.product import DirectProduct
from lieflow.groups.rn import Rn
from lieflow.groups.semidirect import SemidirectProduct

CASES = pytest.mark.parametrize("case", GROUPS, ids=[c.id for c in GROUPS])
ALL_REGIMES = pytest.mark.parametrize("regime", ["near", "generic", "large", "hostile"])
SIDES = pytest.mark.parametrize("side", ["left", "right"])
N_SAMPLES = 4

# round-off of a few matrix products / a closed form on O(1)-scaled values, with margin
ROUND_OFF = 1e-12


# --- references and samples -------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def reference(G):
    """The generic series group on ``G``'s basis (in the representation ``G.hat_matrix``):
    an implementation independent of G's."""
    return MatrixGroup(G.hat_matrix(np.eye(G.dim)), name=f"series {G.name}")


def vee(G, X):
    """Algebra coordinates of matrices ``X`` in the basis ``G.hat_matrix(e_i)`` (least squares)."""
    return reference(G).vee(X)


def matrix_size(G) -> int:
    """Size of the matrices of ``G.matrix``."""
    return reference(G).n


def expm(X):
    """``scipy.linalg.expm`` over leading axes."""
    flat = X.reshape((-1,) + X.shape[-2:])
    return np.stack([scipy.linalg.expm(m) for m in flat]).reshape(X.shape)


def _rng(case, *salt):
    return np.random.default_rng(zlib.crc32("/".join(map(str, (case.id,) + salt)).encode()))


def _shrink(G, u):
    """Factor <= 1 per row of ``u`` keeping angles < 0.9 pi and rho(ad_u) < pi."""
    tiny = 1e-300  # a zero sample needs no shrinking; avoid 0/0 without overflow
    angle = np.abs(np.linalg.eigvals(G.hat_matrix(u)).imag).max(axis=-1)
    rho = np.abs(np.linalg.eigvals(reference(G).ad(u))).max(axis=-1)
    return np.minimum(1.0, np.minimum(0.9 * np.pi / np.maximum(angle, tiny),
                                      np.pi / np.maximum(rho, tiny)))


def algebra(case, regime, salt=0, shape=(N_SAMPLES,)):
    """Algebra vectors ``shape + (dim,)`` of one regime (module docstring)."""
    G = case.group
    rng = _rng(case, regime, salt)
    if regime == "hostile":
        d = rng.normal(size=G.dim)
        rows = [0.0 * d, 1e-12 * d / np.linalg.norm(d), 1e-8 * d / np.linalg.norm(d)]
        if case.rotation is not None:
            rows.append((np.pi - 1e-9) * case.rotation)
        return np.array(rows)
    if regime == "large":
        u = rng.uniform(-2.5, 2.5, size=shape + (G.dim,))
    else:
        u = rng.normal(scale={"near": 1e-6, "generic": 0.5}[regime], size=shape + (G.dim,))
    flat = u.reshape(-1, G.dim)
    return (flat * _shrink(G, flat)[:, None]).reshape(u.shape)


def directions(case, count, salt=0):
    """Unit-scale algebra vectors to differentiate along / act on."""
    return _rng(case, "direction", salt).normal(size=(count, case.group.dim))


def assert_close(actual, expected, tol):
    """``|actual - expected| <= tol * max(1, max |expected|)`` for each sample (axis 0)."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"shape {actual.shape} != {expected.shape}"
    assert np.all(np.isfinite(actual)), "non-finite values"
    a = actual.reshape(len(actual), -1) if actual.ndim else actual.reshape(1, 1)
    e = expected.reshape(a.shape)
    err = np.max(np.abs(a - e), axis=1) / np.maximum(1.0, np.max(np.abs(e), axis=1))
    assert np.max(err) <= tol, f"relative error {np.max(err):.3g} > {tol:g} (per sample {err})"


# --- group axioms, hat/vee, exp, log ------------------------------------------------------
@CASES
@ALL_REGIMES
def test_group_axioms(case, regime):
    G = case.group
    a, b, c = (G.exp(algebra(case, regime, salt)) for salt in range(3))
    eye = G.identity((len(a),))
    assert eye.shape == a.shape
    assert_close(G.compose(G.compose(a, b), c), G.compose(a, G.compose(b, c)), ROUND_OFF)
    assert_close(G.compose(eye, a), a, ROUND_OFF)
    assert_close(G.compose(a, eye), a, ROUND_OFF)
    assert_close(G.compose(a, G.inverse(a)), eye, ROUND_OFF)
    # the representation: a homomorphism, identity to I (exact data movement)
    M = G.matrix
    assert_close(M(G.compose(a, b)), M(a) @ M(b), ROUND_OFF)
    assert_close(M(eye), np.broadcast_to(np.eye(matrix_size(G)), M(a).shape), 0.0)
    # inverse against LAPACK: both are backward stable and cond(g) <= e^5 here
    assert_close(M(G.inverse(a)), np.linalg.inv(M(a)), 1e-10)


@CASES
@ALL_REGIMES
def test_hat_vee(case, regime):
    G = case.group
    u = algebra(case, regime)
    v = directions(case, len(u))
    assert G.hat(u).shape == u.shape[:-1] + G.point_shape
    assert G.hat_matrix(u).shape == u.shape[:-1] + (matrix_size(G),) * 2
    assert_close(G.vee(G.hat(u)), u, 1e-15)  # pure data movement / exact basis
    for hat in (G.hat, G.hat_matrix):
        assert_close(hat(u + 2.0 * v), hat(u) + 2.0 * hat(v), 1e-15)


@CASES
def test_arguments_of_the_wrong_shape_are_named(case):
    # one algebra axis too many or too few, or a point of another size: a ValueError that
    # names the shape wanted, not an error from inside the kernel or a quiet wrong answer
    G = case.group
    for u in (np.zeros(G.dim + 1), np.zeros((2, G.dim + 1)), np.zeros(max(G.dim - 1, 0) or 2)):
        for kernel in (G.exp, G.hat):
            with pytest.raises(ValueError, match=rf"takes algebra vectors of shape \(\.\.\., {G.dim}\)"):
                kernel(u)
    wrong = tuple(k + 1 for k in G.point_shape)
    with pytest.raises(ValueError, match=r"takes elements of shape"):
        G.log(np.zeros(wrong))


@CASES
@ALL_REGIMES
def test_exp_matches_expm(case, regime):
    G = case.group
    u = algebra(case, regime)
    # expm (Pade, scaling and squaring) is accurate to ~1e-15 relative; so is a closed form
    assert_close(G.matrix(G.exp(u)), expm(G.hat_matrix(u)), ROUND_OFF)


@CASES
@ALL_REGIMES
def test_log_inverts_exp(case, regime):
    G = case.group
    u = algebra(case, regime)
    # log is well conditioned for angles < pi (dexpinv bounded): round-off amplified by
    # cond(exp(u)) <= e^5 for GL; 1e-10 still catches any wrong O(|u|^2) term
    assert_close(G.log(G.exp(u)), u, 1e-10)


@CASES
@ALL_REGIMES
def test_exp_inverts_log(case, regime):
    G = case.group
    g = G.exp(algebra(case, regime))
    if regime == "hostile" and case.exact_pi:
        # at exactly pi either of the two logs is accepted (docs/design.md): test exp(log g) only
        g = np.concatenate([g, G.exp(np.pi * case.rotation[None])])
    if regime == "hostile" and case.max_angle > np.pi:
        # a log beyond pi (S^3): next to its end, where log(exp(u)) cannot be accurate (the
        # axis is ill conditioned at the cut locus) but exp(log(g)) still is
        ends = [case.max_angle - 1e-6, case.max_angle - 1e-9, case.max_angle]
        g = np.concatenate([g, G.exp(np.array(ends)[:, None] * case.rotation)])
    assert_close(G.exp(G.log(g)), g, 1e-10)  # as above


# --- adjoint representations and the bracket -------------------------------------------
@CASES
@ALL_REGIMES
def test_Ad(case, regime):
    G = case.group
    u = algebra(case, regime)
    g, v = G.exp(u), directions(case, len(u))
    M = G.matrix(g)
    expected = vee(G, M @ G.hat_matrix(v) @ np.linalg.inv(M))
    assert_close(G.Ad(g, v), expected, 1e-10)  # conditioned like inv(g), cond <= e^5
    assert_close(np.einsum("...ij,...j->...i", G.Ad_matrix(g), v), expected, 1e-10)


@CASES
@ALL_REGIMES
def test_bracket(case, regime):
    G = case.group
    u = algebra(case, regime)
    v, w = directions(case, len(u)), directions(case, len(u), salt=1)
    U, V = G.hat_matrix(u), G.hat_matrix(v)
    commutator = vee(G, U @ V - V @ U)
    assert_close(G.bracket(u, v), commutator, ROUND_OFF)
    assert_close(np.einsum("...ij,...j->...i", G.ad(u), v), commutator, ROUND_OFF)
    assert_close(G.bracket(v, u), -G.bracket(u, v), ROUND_OFF)
    jacobi = (G.bracket(u, G.bracket(v, w)) + G.bracket(v, G.bracket(w, u))
              + G.bracket(w, G.bracket(u, v)))
    assert_close(jacobi, np.zeros_like(u), ROUND_OFF)


@CASES
@ALL_REGIMES
def test_Ad_is_a_homomorphism(case, regime):
    G = case.group
    a, b = G.exp(algebra(case, regime)), G.exp(algebra(case, regime, salt=1))
    u, v = directions(case, len(a)), directions(case, len(a), salt=1)
    tol = 1e-9  # two Ad's: round-off times cond(a) cond(b) <= e^10 for GL, else ~1e-15
    assert_close(G.Ad(G.compose(a, b), v), G.Ad(a, G.Ad(b, v)), tol)
    assert_close(G.Ad(a, G.bracket(u, v)), G.bracket(G.Ad(a, u), G.Ad(a, v)), tol)
    conjugate = G.compose(G.compose(a, G.exp(0.5 * v)), G.inverse(a))
    assert_close(G.exp(G.Ad(a, 0.5 * v)), conjugate, tol)


# --- dexp and dexpinv ------------------------------------------------------------------
def expm_derivative(G, u, v, h=1e-3):
    """``d/dt expm(hat_matrix(u + t v))`` at ``t = 0`` by the 5-point central difference.

    Error ``h^4 |f^(5)| / 30 + ~eps |f| / h``: ~1e-12 and ~1e-13 relative for ``h = 1e-3``.
    """
    def f(t):
        return expm(G.hat_matrix(u + t * v))

    return (f(-2 * h) - 8 * f(-h) + 8 * f(h) - f(2 * h)) / (12 * h)


@CASES
@ALL_REGIMES
@SIDES
def test_dexp_matches_finite_differences(case, regime, side):
    # ERRATA 6: exp(u)^-1 d/dt exp(u + t v) = hat(dexp_left(u, v)),
    #           (d/dt exp(u + t v)) exp(u)^-1 = hat(dexp_right(u, v))
    G = case.group
    u = algebra(case, regime)
    v = directions(case, len(u))
    E, D = expm(G.hat_matrix(u)), expm_derivative(G, u, v)
    trivialised = np.linalg.solve(E, D) if side == "left" else D @ np.linalg.inv(E)
    # FD error ~1e-12 relative to |exp|, times cond(exp(u)) <= e^5 after trivialising
    assert_close(G.dexp(u, v, side), vee(G, trivialised), 1e-9)


@CASES
@ALL_REGIMES
@SIDES
def test_dexpinv_inverts_dexp(case, regime, side):
    G = case.group
    u = algebra(case, regime)
    v = directions(case, len(u))
    # closed forms reach ~1e-15; the generic series on a non-normal ad_u (GL(3), large:
    # ||ad_u|| ~ 10 >> rho(ad_u)) sums terms up to ~1e3 before they decay: ~1e-12
    tol = 1e-10
    assert_close(G.dexpinv(u, G.dexp(u, v, side), side), v, tol)
    assert_close(G.dexp(u, G.dexpinv(u, v, side), side), v, tol)


@CASES
@ALL_REGIMES
def test_matches_series_reference(case, regime):
    """Closed forms (exp is covered by test_exp_matches_expm) against the Bernoulli series."""
    G, R = case.group, reference(case.group)
    u = algebra(case, regime)
    v = directions(case, len(u))
    # the series is summed to round-off; its terms fall at least like 2^-k
    for side in ("left", "right"):
        assert_close(G.dexp(u, v, side), R.dexp(u, v, side), ROUND_OFF)
        assert_close(G.dexpinv(u, v, side), R.dexpinv(u, v, side), ROUND_OFF)
    assert_close(G.bracket(u, v), R.bracket(u, v), ROUND_OFF)
    assert_close(G.ad(u), R.ad(u), ROUND_OFF)
    # logm loses ~eps / (pi - angle) next to pi: leave the pi - 1e-9 sample to
    # test_log_inverts_exp, which compares with u itself
    g = G.exp(u[:3] if regime == "hostile" else u)
    assert_close(G.log(g), R.log(G.matrix(g)), 1e-10)  # as test_log_inverts_exp


@CASES
@SIDES
@pytest.mark.parametrize("kind", ["dexp", "dexpinv"])
def test_truncated_series(case, side, kind):
    """``order=q`` keeps ``ad_u^0 .. ad_u^q``, so it misses the exact value by O(|u|^k*).

    ``k*`` is the first dropped power with a non-zero coefficient: ``q + 1`` for dexp;
    for dexpinv also ``q + 1``, or ``q + 2`` where ``B_{q+1} = 0`` (odd ``q + 1 >= 3``).
    """
    G = case.group
    rng = _rng(case, "truncation", side, kind)
    u, v = rng.normal(size=G.dim), rng.normal(size=G.dim)
    ad = reference(G).ad(u)
    # spectral radius 1, so that ||ad_u^k v|| does not decay with k (a norm could be
    # dominated by a nilpotent part, e.g. SE(2) with a small angle); 0: ad_u nilpotent
    rho = np.max(np.abs(np.linalg.eigvals(ad)))
    scale = rho if rho > 1e-12 else np.linalg.norm(u)
    u, ad = u / scale, ad / scale
    sign = -1.0 if side == "left" else 1.0
    k = np.arange(8)
    coefficients = 1.0 / factorial(k + 1) if kind == "dexp" else bernoulli(7) / factorial(k)
    coefficients = coefficients * sign ** k
    fn = getattr(G, kind)
    ts = np.array([0.2, 0.1, 0.05])
    for q in range(1, 5):
        # the definition: the partial sum of the series, through independent ad matrices
        partial = sum(coefficients[j] * np.linalg.matrix_power(0.3 * ad, j) @ v
                      for j in range(q + 1))
        assert_close(fn(0.3 * u, v, side, order=q), partial, ROUND_OFF)
        k_star = next(j for j in range(q + 1, 8) if coefficients[j] != 0.0)
        errors = np.array([np.linalg.norm(fn(t * u, v, side, order=q) - fn(t * u, v, side))
                           for t in ts])
        if np.linalg.norm(np.linalg.matrix_power(ad, k_star) @ v) < 1e-12:
            assert np.all(errors < 1e-14)  # ad_u^k* v = 0 (abelian): truncation is exact
            continue
        # smallest error ~ 0.05^6 / 30240 ~ 5e-13 >> round-off, so the fit is clean
        slope = log_slope(ts, errors)
        assert abs(slope - k_star) < 0.3, f"order={q}: error ~ |u|^{slope:.2f}, want {k_star}"


# --- batching and membership ------------------------------------------------------------
@CASES
@pytest.mark.slow
def test_batching(case):
    G = case.group
    u = algebra(case, "generic", shape=(4, 3))
    v = algebra(case, "generic", salt=1, shape=(4, 3))
    g, h = G.exp(u), G.exp(v)
    v0 = v[0, 0]
    calls = {
        "hat": (G.hat, u), "vee": (G.vee, G.hat(u)), "exp": (G.exp, u), "log": (G.log, g),
        "matrix": (G.matrix, g), "hat_matrix": (G.hat_matrix, u),
        "left_velocity": (G.left_velocity, u, g), "right_velocity": (G.right_velocity, g, v),
        "compose": (G.compose, g, h), "inverse": (G.inverse, g), "Ad": (G.Ad, g, v),
        "Ad_matrix": (G.Ad_matrix, g), "ad": (G.ad, u), "bracket": (G.bracket, u, v),
        "dexp left": (lambda a, b: G.dexp(a, b, "left"), u, v),
        "dexp right": (lambda a, b: G.dexp(a, b, "right"), u, v),
        "dexpinv left": (lambda a, b: G.dexpinv(a, b, "left"), u, v),
        "dexpinv right": (lambda a, b: G.dexpinv(a, b, "right"), u, v),
        "dexpinv order 2": (lambda a, b: G.dexpinv(a, b, "right", order=2), u, v),
        "dexp broadcast": (lambda a: G.dexp(a, v0), u),
    }
    for name, (fn, *args) in calls.items():
        batched = fn(*args)
        looped = np.array([[fn(*(a[i, j] for a in args)) for j in range(3)] for i in range(4)])
        assert batched.shape == looped.shape, name
        # the series stop when the whole batch reached round-off: looped ones may stop earlier
        assert_close(batched.reshape(12, -1), looped.reshape(12, -1), 1e-14)
    for label, value in G.defects(g).items():
        assert np.shape(value) == (4, 3), label


@CASES
def test_check(case):
    G = case.group
    g = G.exp(algebra(case, "generic"))
    G.check(g)
    assert G.is_member(g)
    bad = case.perturb(g)
    with pytest.raises(ValueError, match=re.escape(case.defect)):
        G.check(bad)
    assert not G.is_member(bad)
    wrong = np.pad(G.identity(), [(0, 1)] * len(G.point_shape))  # one more row and column
    with pytest.raises(ValueError, match=re.escape(f"got shape {wrong.shape}")):
        G.check(wrong)
    with pytest.raises(ValueError, match="NaN"):
        G.check(np.full(G.point_shape, np.nan))


@CASES
def test_velocities_are_derivatives_of_the_products(case):
    # right_velocity(g, xi) = d/de g exp(e xi), left_velocity(xi, g) = d/de exp(e xi) g at 0:
    # what the actions and error norms use, for every storage (matrices, quaternions,
    # concatenations); 4-point central differences, error O(e^4) + round-off / e ~ 1e-10
    G = case.group
    g = G.exp(algebra(case, "generic"))
    xi = directions(case, len(g))
    e = 1e-3

    def derivative(f):
        return (8 * (f(e) - f(-e)) - (f(2 * e) - f(-2 * e))) / (12 * e)

    right = derivative(lambda s: G.compose(g, G.exp(s * xi)))
    left = derivative(lambda s: G.compose(G.exp(s * xi), g))
    assert_close(G.right_velocity(g, xi), right, 1e-9)
    assert_close(G.left_velocity(xi, g), left, 1e-9)


@CASES
def test_project(case):
    # members are fixed points (to round-off: the polar factor of an exact rotation is
    # itself to a few ulps); a point off the group by the case's known defect comes back
    # onto it, close to where it was (the defect is 0.1: the projection moves it by less)
    G = case.group
    g = G.exp(algebra(case, "generic"))
    assert_close(G.project(g), g, 1e-14)
    if type(G) is MatrixGroup and G.name.startswith("GL"):
        return  # GL asks only for invertibility: nothing to project (it returns g)
    bad = case.perturb(g)
    fixed = G.project(bad)
    G.check(fixed)
    assert np.abs(fixed - bad).max() < 0.2


# --- construction-specific checks --------------------------------------------------------
@pytest.mark.parametrize("G", [SO(3), GL(2)], ids=["SO(3)", "GL(2)"])
@SIDES
def test_semidirect_matrix_product_is_table_I(G, side):
    T = SemidirectProduct(G, side)
    rng = np.random.default_rng(7)
    (g1, g2), (w1, w2) = G.exp(0.5 * rng.normal(size=(2, G.dim))), rng.normal(size=(2, G.dim))
    M1, M2 = T.pack(g1, w1), T.pack(g2, w2)
    g, w = T.unpack(M1 @ M2)
    table_w = G.Ad(G.inverse(g2), w1) + w2 if side == "left" else G.Ad(g1, w2) + w1
    assert_close(g[None], (g1 @ g2)[None], ROUND_OFF)
    assert_close(w[None], table_w[None], ROUND_OFF)
    g_inv, w_inv = T.unpack(T.inverse(M1))
    table_inv = -G.Ad(g1 if side == "left" else G.inverse(g1), w1)
    assert_close(w_inv[None], table_inv[None], ROUND_OFF)
    assert_close(T.identity()[None], T.pack(G.identity(), np.zeros(G.dim))[None], 0.0)
    # Table II, row 1: exp(v, u) = (exp_G v, dexp_{v,side} u)
    v, u = 0.5 * rng.normal(size=(2, G.dim))
    g_exp, w_exp = T.unpack(T.exp(T.join_vector(v, u)))
    assert_close(g_exp[None], G.exp(v)[None], ROUND_OFF)
    assert_close(w_exp[None], G.dexp(v, u, side)[None], ROUND_OFF)


def test_semidirect_defects_name_the_block():
    T = SemidirectProduct(SO(3), "left")
    M = T.exp(np.arange(6) / 10.0)
    stretched = np.concatenate([M[:, :1] * np.sqrt(1.1), M[:, 1:]], axis=1)
    with pytest.raises(ValueError, match=re.escape("G: ||R^T R - I|| = 0.1")):
        T.check(stretched)
    unequal = M + np.pad(0.1 * np.eye(1), ((5, 0), (5, 0)))  # lower-right block only
    with pytest.raises(ValueError, match=re.escape("||lower-right - upper-left block|| = 0.1")):
        T.check(unequal)
    g, corner = M[:3, :3], M[:3, 3:]
    symmetric = np.block([[g, corner + g @ np.diag([0.1, 0, 0])], [np.zeros((3, 3)), g]])
    with pytest.raises(ValueError, match=re.escape("||W - hat(vee(W))|| = 0.1")):
        T.check(symmetric)


def test_direct_product_split_join():
    P = DirectProduct(SO(3), Rn(2), GL(2))
    x = np.random.default_rng(3).normal(size=(5, P.dim))
    assert_close(P.join_vector(P.split_vector(x)), x, 0.0)
    g = P.exp(x)
    assert [b.shape for b in P.split(g)] == [(5, 3, 3), (5, 3, 3), (5, 2, 2)]
    assert_close(P.join(P.split(g)), g, 0.0)
    off = g + np.pad(0.1 * np.eye(1), ((0, 7), (7, 0)))  # top-right corner
    with pytest.raises(ValueError, match=re.escape("||off-diagonal blocks|| = 0.1")):
        P.check(off)


def test_rn_is_addition():
    G = Rn(3)
    x, y = np.random.default_rng(5).normal(size=(2, 4, 3))
    assert_close(G.compose(G.exp(x), G.exp(y)), G.exp(x + y), 1e-15)
    assert_close(G.exp(x)[..., :3, 3], x, 0.0)  # the point sits in the last column


def test_generic_rotation_log_is_real_at_and_near_pi():
    # SO(n)'s logarithm from the real Schur form: exp(log R) = R to round-off at angle pi
    # (where logm is complex) and next to it (where logm lost 3.7e-9), and the closed form's
    # value below pi; SO(4) with one and two half turns
    G = lf.SO(3)
    axis = np.array([0.6, 0.0, 0.8])
    for angle in (1e-9, 1.0, np.pi - 1e-12, np.pi):
        R = lf.SO3.exp(angle * axis)
        L = G.log(R)
        np.testing.assert_allclose(G.exp(L), R, rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(L), angle, rtol=4e-16, atol=1e-15)
        if angle < np.pi - 1e-6:  # inside the injectivity radius: the closed form's
            np.testing.assert_allclose(L, lf.SO3.log(R), rtol=0, atol=1e-15)
    G4 = lf.SO(4)
    for v in ([np.pi, 0, 0, 0, 0, 0], [np.pi, 0, 0, 0, 0, np.pi], [0.3, -1.1, 0.2, 2.0, 0.4, -0.7]):
        R = G4.exp(np.asarray(v, dtype=float))
        np.testing.assert_allclose(G4.exp(G4.log(R)), R, rtol=0, atol=2e-15)
    np.testing.assert_allclose(G4.exp(G4.log(-np.eye(4))), -np.eye(4), rtol=0, atol=2e-15)


@pytest.mark.parametrize("group, g", [(lf.SL(2), -np.eye(2)), (lf.SL(2), np.diag([-2.0, -0.5])),
                                      (lf.GL(2), np.diag([-1.0, 1.0]))], ids=["-I", "negative", "GL"])
def test_generic_log_without_a_real_principal_branch_is_refused(group, g):
    # logm is complex there; its real part is not a logarithm (it was returned as one)
    with pytest.raises(ValueError, match="no real principal logarithm"):
        group.log(g)
