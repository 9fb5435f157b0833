"""Closed-form SO(2), SO(3), S^3, SE(2), SE(3) against expm, the generic series and mpmath.

The generic group-axiom suite is tests/test_groups.py; this file checks what is
specific to the closed forms: their accuracy (including hostile angles near 0, at every
coefficient switch and near pi), their agreement with the generic series counterpart
``MatrixGroup(G.hat(eye(dim)))``, and batching. Every error is measured in the max
norm, relative to the size of the quantity where that is O(1) or larger. Elements
enter matrix products through ``G.matrix`` and ``G.hat_matrix`` (S^3 stores 4-vectors;
on the matrix groups both are the identity).
"""

from math import factorial

import mpmath as mp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from group_list import CLOSED_FORM
from lieflow.groups import coefficients as coef
from lieflow.groups.base import bernoulli_coefficients
from lieflow.groups.matrix import MatrixGroup
from lieflow.groups.s3 import S3
from lieflow.groups.se3 import SE3
from lieflow.groups.so3 import SO3

pytestmark = pytest.mark.filterwarnings("error")

GROUPS = [case.group for case in CLOSED_FORM]
IDS = [G.name for G in GROUPS]
GENERIC = {G.name: MatrixGroup(G.hat_matrix(np.eye(G.dim)), name=f"generic {G.name}")
           for G in GROUPS}
# where the rotation coordinates sit in each algebra vector
ROTATION = {case.group.name: case.closed_form for case in CLOSED_FORM}
#: the largest rotation angle of each log's principal branch
MAX_ANGLE = {case.group.name: case.max_angle for case in CLOSED_FORM}
#: the groups whose elements are stored as matrices
MATRIX_STORED = [G for G in GROUPS if len(G.point_shape) == 2]
#: the planar groups: one angle coordinate
PLANAR = [G for G in GROUPS if ROTATION[G.name].stop - ROTATION[G.name].start == 1]


def has_translation(G):
    """Rigid motions: more coordinates than the rotation's."""
    rot = ROTATION[G.name]
    return G.dim > rot.stop - rot.start
EPS = np.finfo(float).eps

# Rotation angles that stress the singular formulas: 0, tiny, each coefficient's switch
# +- 1e-9, and close to pi (log's branch point).
SWITCHES = sorted({c.switch for c in coef.ALL})
HOSTILE = ([0.0, 1e-12, 1e-8, 1e-5, 1e-3]
           + [s + d for s in SWITCHES for d in (-1e-9, 1e-9)]
           + [np.pi - 1e-6, np.pi - 1e-9])


@pytest.fixture(autouse=True)
def _strict_floats_and_50_digit_mpmath():
    # 0/0, inf - inf and overflow must not happen anywhere; underflow is harmless.
    # The mpmath references run at 50 digits (restored afterwards for other modules).
    with np.errstate(divide="raise", invalid="raise", over="raise"), mp.workdps(50):
        yield


def algebra(G, rng, shape=(), angle=None):
    """Random algebra vectors; rotation part of norm ``angle`` (default uniform in [0, 3])."""
    v = rng.normal(size=tuple(shape) + (G.dim,))
    rot = ROTATION[G.name]
    direction = v[..., rot] / np.linalg.norm(v[..., rot], axis=-1, keepdims=True)
    size = rng.uniform(0.0, 3.0, size=tuple(shape) + (1,)) if angle is None else angle
    v[..., rot] = direction * size
    return v


def cases(G, n_random=30, seed=0):
    """Random vectors in three regimes plus one per hostile angle, shape (N, dim)."""
    rng = np.random.default_rng(seed)
    rows = [algebra(G, rng, (n_random,), angle=1e-3), algebra(G, rng, (n_random,)),
            algebra(G, rng, (n_random,), angle=rng.uniform(2.5, 3.1, (n_random, 1)))]
    rows += [algebra(G, rng, (1,), angle=a) for a in HOSTILE]
    return np.concatenate(rows)


def exact_ad(G, u):
    """``ad_u`` from the generic group's structure constants, which are 0 or +-1 up to
    the round-off of its pseudo-inverse: rounded, this is exact."""
    C = np.round(GENERIC[G.name].structure_constants)
    return np.einsum("...i,ijk->...kj", u, C)


def err(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


# ---- mpmath references (50 digits, set by the fixture above) ---------------------------
def mp_matrix(a):
    return mp.matrix(np.asarray(a, dtype=float).tolist())


def mp_dexp_matrix(ad_matrix, sign):
    """``sum_k (sign ad)^k / (k+1)!`` in 50-digit arithmetic."""
    A = mp_matrix(sign * ad_matrix)
    total, term, k = mp.zeros(A.rows, A.cols), mp.eye(A.rows), 0
    while True:
        contribution = term / mp.factorial(k + 1)
        total += contribution
        if k > 4 and mp.mnorm(contribution, 1) < mp.mpf(10) ** -45:
            return total
        term, k = term * A, k + 1


def to_numpy(m):
    return np.array(m.tolist(), dtype=float)


# ---- structure maps --------------------------------------------------------------------
@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_structure_maps_match_the_generic_group(G):
    generic = GENERIC[G.name]
    rng = np.random.default_rng(1)
    u, v = cases(G), algebra(G, rng, (len(cases(G)),))
    g = G.exp(algebra(G, rng, (len(u),)))
    M = G.matrix(g)
    # hat and ad of these bases have entries +-u_i (or +-u_i/2: exact); vee(hat(u)) too
    assert err(G.hat_matrix(u), generic.hat(u)) == 0.0
    assert err(G.vee(G.hat(u)), u) == 0.0
    assert err(G.ad(u), exact_ad(G, u)) == 0.0
    # bracket: two products per entry, a few ulp. The generic Ad goes through
    # np.linalg.inv and two matmuls: measured <= 22 ulp of |g|^2 |v|, so 32 ulp
    size = np.abs(u).max() * np.abs(v).max()
    assert err(G.bracket(u, v), generic.bracket(u, v)) <= 4 * EPS * size
    scale = np.abs(M).max() ** 2 * np.abs(v).max()
    assert err(G.Ad(g, v), generic.Ad(M, v)) <= 32 * EPS * scale
    assert err(G.Ad_matrix(g), generic.Ad_matrix(M)) <= 32 * EPS * np.abs(M).max() ** 2
    assert err(G.matrix(G.inverse(g)), np.linalg.inv(M)) <= 32 * EPS * np.abs(M).max() ** 2


# ---- exp and log -----------------------------------------------------------------------
@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_exp_matches_expm(G):
    u = cases(G)
    expected = np.stack([scipy.linalg.expm(X) for X in G.hat_matrix(u)])
    # limited by expm: it is 2.6e-15 off even on SO(2) at angle 3, where exp here
    # matches mpmath to the last bit
    assert err(G.matrix(G.exp(u)), expected) <= 4e-15


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_exp_matches_mpmath_at_hostile_angles(G):
    rng = np.random.default_rng(2)
    for angle in HOSTILE:
        u = algebra(G, rng, angle=angle)
        expected = to_numpy(mp.expm(mp_matrix(G.hat_matrix(u))))
        # Rodrigues from coefficients accurate to 6e-16 relative: measured <= 0.8 ulp
        assert err(G.matrix(G.exp(u)), expected) <= 4 * EPS * (1 + np.abs(u).max()), angle


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_log_inverts_exp(G):
    u = cases(G)
    # log is well conditioned below pi (its derivative J_r^{-1} stays bounded there):
    # measured <= 1.1 ulp of 1 + |u|
    assert err(G.log(G.exp(u)), u) <= 4 * EPS * (1 + np.abs(u).max())


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_exp_inverts_log(G):
    rng = np.random.default_rng(3)
    u = algebra(G, rng, (200,), angle=rng.uniform(0, 20, (200, 1)))  # angles wrap
    g = G.exp(u)  # checked against expm and mpmath above; expm itself is 1e-13 off at 20
    x = G.log(g)
    # measured <= 2 ulp of 1 + |g|
    assert err(G.exp(x), g) <= 8 * EPS * (1 + np.abs(g).max())
    rot = x[..., ROTATION[G.name]]
    # the principal branch, and all of it: 200 wrapped angles come within 10% of its end
    angles = np.linalg.norm(rot, axis=-1)
    assert np.all(angles <= MAX_ANGLE[G.name] + 1e-15)
    assert np.max(angles) > 0.9 * MAX_ANGLE[G.name]


def mp_rotation(axis, angle):
    """Rodrigues in 50 digits, rounded once: the double closest to exp(angle * axis)."""
    a = [mp.mpf(float(x)) for x in axis]
    n = mp.sqrt(sum(x * x for x in a))
    a = [x / n for x in a]
    t = mp.mpf(angle)
    K = mp.matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return to_numpy(mp.eye(3) + mp.sin(t) * K + (1 - mp.cos(t)) * K * K), np.array(a, float)


@pytest.mark.parametrize("delta", [0.5, 1e-3, 1e-6, 1e-9, 0.0])
def test_so3_log_near_and_at_pi(delta):
    rng = np.random.default_rng(4)
    for axis in list(rng.normal(size=(20, 3))) + [np.eye(3)[i] for i in range(3)]:
        angle = mp.pi - delta
        R, unit = mp_rotation(axis, angle)
        phi = SO3.log(R)
        expected = float(angle) * unit
        scipy_phi = Rotation.from_matrix(R).as_rotvec()
        if delta == 0.0:  # at pi, phi and -phi are both right
            expected = np.sign(phi @ expected) * expected
            scipy_phi = np.sign(phi @ scipy_phi) * scipy_phi
        # the naive acos formula is off by 5.6e-4 at pi - 1e-6 (REFERENCES 6.1); R is
        # rounded once, and log is well conditioned, so a few ulp of pi is the target
        assert err(phi, expected) <= 8 * EPS, (delta, axis)
        assert err(phi, scipy_phi) <= 8 * EPS, (delta, axis)


@pytest.mark.parametrize("delta", [1e-6, 1e-9, 0.0])
def test_se3_log_near_and_at_pi(delta):
    rng = np.random.default_rng(5)
    for axis in rng.normal(size=(10, 3)):
        R, unit = mp_rotation(axis, mp.pi - delta)
        p = rng.normal(size=3)
        g = SE3._pose(R, p)
        x = SE3.log(g)
        assert err(SE3.exp(x), g) <= 8 * EPS
        assert err(x[3:], np.sign(x[3:] @ unit) * float(mp.pi - delta) * unit) <= 8 * EPS


@pytest.mark.parametrize("G", PLANAR, ids=[G.name for G in PLANAR])
def test_planar_log_at_pi(G):
    u = np.zeros(G.dim)
    u[ROTATION[G.name]] = np.pi
    u[: G.dim - 1] = [0.3, -0.2][: G.dim - 1]
    x = G.log(G.exp(u))
    assert abs(abs(x[ROTATION[G.name]][0]) - np.pi) <= 2 * EPS
    assert err(G.exp(x), G.exp(u)) <= 4 * EPS


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
           lambda w: np.linalg.norm(w) > 1e-6),
       st.sampled_from([0.0, 1e-9, 1e-3, 0.5, 1.0, 2.0, 3.0, np.pi, 1e3, 1e6]))
def test_so3_exp_is_orthogonal(w, angle):
    w = np.array(w) * angle / np.linalg.norm(w)
    defects = SO3.defects(SO3.exp(w))
    # nine entries of size <= 2, each a few ulp off. Over 60000 random rotations the
    # Frobenius defect measured <= 7.5e-16 for angles <= 1 and <= 2.8e-15 above (SciPy's
    # Rotation.from_rotvec: 2.0e-15 on the same set, expm: 8e-15 at angle 3)
    tol = 1e-15 if angle <= 1.0 else 4e-15
    assert defects["||R^T R - I||"] <= tol
    assert defects["|det R - 1|"] <= tol


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
           lambda w: np.linalg.norm(w) > 1e-6),
       st.floats(0.0, np.pi - 1e-9), st.sampled_from([SO3, SE3]))
def test_log_inverts_exp_for_any_direction(w, angle, G):
    # axis-aligned and nearly axis-aligned directions exercise each quaternion pivot
    u = np.concatenate([[0.5, -1.0, 2.0], np.array(w) * angle / np.linalg.norm(w)])[-G.dim:]
    assert err(G.log(G.exp(u)), u) <= 4 * EPS * (1 + np.abs(u).max())


# ---- dexp and dexpinv ------------------------------------------------------------------
@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_dexp_and_dexpinv_match_the_generic_series(G, side):
    generic = GENERIC[G.name]
    u = cases(G)
    v = algebra(G, np.random.default_rng(6), (len(u),))
    size = 1 + np.abs(u).max(axis=-1) * np.abs(v).max(axis=-1)
    # the series of 1/(k+1)! is summed to round-off: measured <= 2.8 ulp of 1 + |u| |v|
    assert np.all(np.abs(G.dexp(u, v, side) - generic.dexp(u, v, side)).max(axis=-1)
                  <= 8 * EPS * size)
    # The generic dexpinv takes B_k / k! from scipy.special.bernoulli, whose B_4 is
    # 1.7e-12 off (SciPy 1.17; B_6 6e-14, B_8 1e-14), which moves it by up to 1e-12 here:
    # allow exactly that, sum_k |c_k - B_k/k!| |ad_u^k v|. The tight check is against
    # mpmath below.
    ad, term = exact_ad(G, u), v[..., None]
    coefficient_error = 0.0
    for k, c in enumerate(bernoulli_coefficients(40)):
        exact = float(coef.bernoulli(k) / factorial(k))
        coefficient_error = coefficient_error + abs(c - exact) * np.abs(term[..., 0]).max(axis=-1)
        term = ad @ term
    generic_error = np.abs(G.dexpinv(u, v, side) - generic.dexpinv(u, v, side)).max(axis=-1)
    assert np.all(generic_error <= 8 * EPS * size + 2 * coefficient_error)


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_dexp_and_dexpinv_match_mpmath(G, side):
    u = cases(G, n_random=6)
    v = algebra(G, np.random.default_rng(7), (len(u),))
    sign = 1.0 if side == "right" else -1.0
    for ui, vi in zip(u, v):
        D = mp_dexp_matrix(exact_ad(G, ui), sign)
        expected = to_numpy(D * mp_matrix(vi[:, None]))[:, 0]
        expected_inv = to_numpy(mp.lu_solve(D, mp_matrix(vi)))[:, 0]
        scale = 1 + np.abs(ui).max()
        # coefficients good to 6e-16 relative and a handful of products: measured
        # <= 1 ulp of (1 + |u|)^2 (|v| is O(1))
        assert err(G.dexp(ui, vi, side), expected) <= 4 * EPS * scale ** 2, ui
        assert err(G.dexpinv(ui, vi, side), expected_inv) <= 4 * EPS * scale ** 2, ui


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_dexpinv_inverts_dexp(G, side):
    u = cases(G)
    v = algebra(G, np.random.default_rng(8), (len(u),))
    # dexp_u is well conditioned for angles < 3 (singular values >= 2 sin(3/2)/3 = 0.66
    # on the rotation part): measured <= 1.3e-15 for |v| <= 3
    assert err(G.dexpinv(u, G.dexp(u, v, side), side), v) <= 4e-15
    assert err(G.dexp(u, G.dexpinv(u, v, side), side), v) <= 4e-15


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_dexp_is_the_derivative_of_expm(G):
    # ERRATA 6: exp(u)^{-1} d/dt exp(u + t v) = hat(dexp_left(u, v)) and
    #           d/dt exp(u + t v) exp(u)^{-1} = hat(dexp_right(u, v)) at t = 0.
    u = cases(G, n_random=10)
    v = algebra(G, np.random.default_rng(9), (len(u),))
    for ui, vi in zip(u, v):
        U, V = G.hat_matrix(ui), G.hat_matrix(vi)
        g_inv = np.linalg.inv(scipy.linalg.expm(U))
        # central differences, h = 1e-5: truncation h^2 |d^3 exp| and round-off eps/h,
        # both ~1e-10 here
        h = 1e-5
        central = (scipy.linalg.expm(U + h * V) - scipy.linalg.expm(U - h * V)) / (2 * h)
        assert err(g_inv @ central, G.hat_matrix(G.dexp(ui, vi, "left"))) <= 1e-8
        assert err(central @ g_inv, G.hat_matrix(G.dexp(ui, vi, "right"))) <= 1e-8
        # complex step (expm is analytic): no cancellation, so this is limited by expm's
        # own error (2.8e-15 on exp itself): measured <= 8e-15
        derivative = scipy.linalg.expm(U + 1e-30j * V).imag / 1e-30
        assert err(g_inv @ derivative, G.hat_matrix(G.dexp(ui, vi, "left"))) <= 2e-14
        assert err(derivative @ g_inv, G.hat_matrix(G.dexp(ui, vi, "right"))) <= 2e-14


# ---- batching ----------------------------------------------------------------------------
def loop(f, *arrays):
    """Apply ``f`` to each (4, 5) entry of equally batched inputs and stack."""
    return np.array([[f(*(a[i, j] for a in arrays)) for j in range(5)] for i in range(4)])


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_a_batch_equals_the_loop(G):
    rng = np.random.default_rng(10)
    u, v = algebra(G, rng, (4, 5)), algebra(G, rng, (4, 5))
    g = G.exp(algebra(G, rng, (4, 5)))
    # bit-identical here (NumPy 2.4); one ulp allowed where a matmul may be vectorised
    # differently by another BLAS
    checks = {
        "hat": (G.hat, u), "vee": (G.vee, G.hat(u)), "exp": (G.exp, u), "log": (G.log, g),
        "ad": (G.ad, u), "Ad_matrix": (G.Ad_matrix, g), "inverse": (G.inverse, g),
        "bracket": (G.bracket, u, v), "Ad": (G.Ad, g, v),
        "dexp_left": (lambda a, b: G.dexp(a, b, "left"), u, v),
        "dexp_right": (lambda a, b: G.dexp(a, b, "right"), u, v),
        "dexpinv_left": (lambda a, b: G.dexpinv(a, b, "left"), u, v),
        "dexpinv_right": (lambda a, b: G.dexpinv(a, b, "right"), u, v),
    }
    for name, (f, *args) in checks.items():
        batched = f(*args)
        assert batched.shape == loop(f, *args).shape, name
        assert err(batched, loop(f, *args)) <= EPS * np.abs(batched).max(), name


@pytest.mark.parametrize("G", GROUPS, ids=IDS)
def test_leading_axes_broadcast(G):
    rng = np.random.default_rng(11)
    u, v = algebra(G, rng, (5,)), algebra(G, rng, (4, 5))
    full = np.broadcast_to(u, v.shape)
    # broadcasting is elementwise: bit-identical to the explicitly expanded input
    for side in ("left", "right"):
        assert err(G.dexp(u, v, side), G.dexp(full, v, side)) == 0.0
        assert err(G.dexpinv(u, v, side), G.dexpinv(full, v, side)) == 0.0
    assert err(G.bracket(u, v), G.bracket(full, v)) == 0.0
    g = G.exp(u)
    assert G.Ad(g, v).shape == v.shape


# ---- membership ----------------------------------------------------------------------------
# the block structure of matrix-stored elements (S^3's defect: tests/test_groups.py::test_check)
@pytest.mark.parametrize("G", MATRIX_STORED, ids=[G.name for G in MATRIX_STORED])
def test_check_accepts_exp_and_names_the_defect(G):
    rng = np.random.default_rng(12)
    g = G.exp(algebra(G, rng, (3,)))
    G.check(g)
    scaled = g.copy()
    rot = ROTATION[G.name]
    k = 2 if rot.stop - rot.start == 1 else 3  # size of the rotation block: SO(2) or SO(3)
    scaled[..., :k, :k] *= 1.001
    with pytest.raises(ValueError, match=r"R\^T R - I"):
        G.check(scaled)
    if has_translation(G):
        bad = g.copy()
        bad[..., -1, 0] = 0.1
        with pytest.raises(ValueError, match="row"):  # the homogeneous rows named
            G.check(bad)


# ---- the tangent bundles G x| g from G's closed forms --------------------------------------
# SemidirectProduct builds dexp = [[A, 0], [C, A]] and its block inverse from G's closed
# forms and G.dexp_right_derivative (the corner C); the same group over the generic
# MatrixGroup has no derivative and sums the series of its bracket instead: the reference.
from lieflow.groups.semidirect import SemidirectProduct  # noqa: E402

BUNDLE_BASES = [G for G in GROUPS if hasattr(G, "dexp_right_derivative")]
BUNDLE_IDS = [G.name for G in BUNDLE_BASES]
DERIVATIVE_COEFFICIENTS = {
    "se3_c_prime": lambda t: (5 * t * mp.sin(t) - t**2 * mp.cos(t) - 8 * (1 - mp.cos(t)))
    / (2 * t**6),
    "se3_d_prime": lambda t: (t**2 * mp.sin(t) + 7 * t * mp.cos(t) + 8 * t - 15 * mp.sin(t))
    / (2 * t**7),
    # d/d(t^2) of (1 - (t/2) cot(t/2)) / t^2, differentiated by mpmath itself
    "half_cot_prime": lambda t: mp.diff(lambda s: (1 - (s / 2) * mp.cot(s / 2)) / s**2, t)
    / (2 * t),
}


def test_bundle_bases_are_the_rotation_and_rigid_groups():
    # the closed forms cover what second-order systems use; a new one must be listed here
    assert sorted(BUNDLE_IDS) == ["S3", "SE(3)", "SO(3)"]


@pytest.mark.parametrize("name", sorted(DERIVATIVE_COEFFICIENTS))
def test_derivative_coefficients_against_mpmath(name):
    c = getattr(coef, name)
    theta = np.concatenate([np.logspace(-12, np.log10(0.999 * c.switch), 200),
                            c.switch * (1 + np.arange(-4, 5) * 2.0**-25),
                            np.linspace(1.001 * c.switch, 5.0, 100), [0.0]])
    theta2 = theta * theta
    worst = 0.0
    for t2, value, scalar in zip(theta2, c(theta2), [c(float(t2)) for t2 in theta2]):
        # the mpmath closed forms cancel like t**6 and t**7: digits to spare for small t
        with mp.workdps(40 + int(8 * max(0.0, -np.log10(max(t2, 1e-300)) / 2))):
            exact = (c.exact_series[0] if t2 == 0.0
                     else DERIVATIVE_COEFFICIENTS[name](mp.sqrt(mp.mpf(float(t2)))))
            worst = max(worst, float(abs((mp.mpf(float(value)) - exact) / exact)),
                        float(abs((mp.mpf(scalar) - exact) / exact)))
    # measured 6.5e-16, 7.5e-16 and 1e-15 (the closed forms just above their switches,
    # placed where each has lost no more than a few ulp; the series are good to 3e-16
    # below). Up to 5 only: half_cot_prime's closed form loses digits towards its pole at
    # 2 pi (1.9e-15 at 5.97), far beyond the angles of bundle steps.
    assert worst <= 1.5e-15


# central differences, h = 1e-5: truncation h^2 |d^3 f| ~ 1e-10 and round-off eps/h ~ 2e-11
# (|u| <= 3.1, |du|, |y| ~ 1): measured 2.2e-10 for dexp; dexpinv grows towards its pole
# at 2 pi, so its third derivative is larger near angle 3.1: measured 1.3e-9
DERIVATIVES = ([pytest.param(G, "dexp", 2e-9, id=f"{G.name}-dexp") for G in BUNDLE_BASES]
               + [pytest.param(G, "dexpinv", 1e-8, id=f"{G.name}-dexpinv") for G in GROUPS
                  if hasattr(G, "dexpinv_right_derivative")])


@pytest.mark.parametrize("G, kernel, tol", DERIVATIVES)
def test_base_point_derivative_against_central_differences(G, kernel, tol):
    f, derivative = getattr(G, kernel), getattr(G, f"{kernel}_right_derivative")
    u = cases(G, n_random=10)
    rng = np.random.default_rng(21)
    du, y = algebra(G, rng, (len(u),)), algebra(G, rng, (len(u),))
    h = 1e-5
    central = (f(u + h * du, y, "right") - f(u - h * du, y, "right")) / (2 * h)
    assert err(central, derivative(u, du, y)) <= tol


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", BUNDLE_BASES, ids=BUNDLE_IDS)
def test_bundle_dexp_and_dexpinv_match_the_series(G, side):
    closed = SemidirectProduct(G, side)
    series = SemidirectProduct(GENERIC[G.name], side)
    assert not hasattr(series.G, "dexp_right_derivative")
    rng = np.random.default_rng(22)
    v = cases(G)  # hostile and random angles in the G half
    x = np.concatenate([v, algebra(G, rng, (len(v),))], axis=-1)
    y = rng.normal(size=x.shape)
    size = (1 + np.abs(x).max(axis=-1)) ** 2 * np.abs(y).max(axis=-1)
    # both sum a handful of products of coefficients good to 1e-15: measured <= 1.3 ulp
    # of (1 + |x|)^2 |y| (the series side uses G's closed dexpinv for A^-1)
    assert np.all(np.abs(closed.dexp(x, y, side) - series.dexp(x, y, side)).max(axis=-1)
                  <= 8 * EPS * size)
    assert np.all(np.abs(closed.dexpinv(x, y, side) - series.dexpinv(x, y, side)).max(axis=-1)
                  <= 8 * EPS * size)
    # a batch equals the loop, bit for bit up to one ulp of a vectorised product
    for f in (closed.dexp, closed.dexpinv):
        one_by_one = np.array([f(xi, yi, side) for xi, yi in zip(x, y)])
        assert err(f(x, y, side), one_by_one) <= EPS * np.abs(one_by_one).max()


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", BUNDLE_BASES, ids=BUNDLE_IDS)
def test_bundle_dexp_is_the_derivative_of_its_exp(G, side):
    T = SemidirectProduct(G, side)
    rng = np.random.default_rng(23)
    v = cases(G, n_random=4)
    x = np.concatenate([v, algebra(G, rng, (len(v),))], axis=-1)
    y = rng.normal(size=x.shape)
    for xi, yi in zip(x, y):
        # the complex step through expm of the faithful block matrix: limited by expm's
        # own error (a few ulp of its entries, which are O(1 + |x|)^2 here)
        X, Y = T.hat_matrix(xi), T.hat_matrix(yi)
        g_inv = np.linalg.inv(scipy.linalg.expm(X))
        derivative = scipy.linalg.expm(X + 1e-30j * Y).imag / 1e-30
        expected = g_inv @ derivative if side == "left" else derivative @ g_inv
        tol = 64 * EPS * (1 + np.abs(xi).max()) ** 2
        assert err(expected, T.hat_matrix(T.dexp(xi, yi, side))) <= tol, xi
        assert err(T.dexpinv(xi, T.dexp(xi, yi, side), side), yi) <= tol, xi


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", BUNDLE_BASES, ids=BUNDLE_IDS)
def test_bundle_kernels_sum_no_series(G, side, monkeypatch):
    # the bundles of the group list (tests/group_list.py) run these kernels in the generic
    # suites: with a closed-form base they must not fall back to the Bernoulli series
    from lieflow.groups.base import LieGroup

    def refuse(*args):
        raise AssertionError("series summed")

    monkeypatch.setattr(LieGroup, "_series", refuse)
    T = SemidirectProduct(G, side)
    x = np.random.default_rng(25).normal(size=(3, T.dim))
    assert np.all(np.isfinite(T.dexp(x, x[::-1], side)))
    assert np.all(np.isfinite(T.dexpinv(x, x[::-1], side)))
    assert np.all(np.isfinite(T.log(T.exp(x))))


# The bundles compute their kernels on G's kernels on components (lieflow.groups.semidirect,
# "on components"): the same floating-point operations as composing G's array kernels,
# so the same numbers bit for bit, for one point (Python floats) and for a batch.
def bundle_definitions(G, x, y):
    """``dexp_{x,right}(y)`` and ``dexpinv_{x,right}(y)`` of ``G x| g`` composed from G's
    array kernels (the class docstring of SemidirectProduct)."""
    k = G.dim
    v, u, v2, u2 = x[..., :k], x[..., k:], y[..., :k], y[..., k:]
    dexp = np.concatenate([G.dexp(v, v2, "right"), G.dexp_right_derivative(v, u, v2)
                           + G.dexp(v, u2, "right")], axis=-1)
    a = G.dexpinv(v, v2, "right")
    if hasattr(G, "dexpinv_right_derivative"):
        lower = G.dexpinv_right_derivative(v, u, v2) + G.dexpinv(v, u2, "right")
    else:
        lower = G.dexpinv(v, u2 - G.dexp_right_derivative(v, u, a), "right")
    return dexp, np.concatenate([a, lower], axis=-1)


def bundle_cases(G, seed):
    """``(x, y)`` of ``G x| g``: the hostile and random angles of :func:`cases` in the G
    half of ``x``, the other halves random."""
    rng = np.random.default_rng(seed)
    v = cases(G, n_random=10)
    x = np.concatenate([v, algebra(G, rng, (len(v),))], axis=-1)
    return x, rng.normal(size=x.shape)


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", BUNDLE_BASES, ids=BUNDLE_IDS)
def test_bundle_kernels_on_components_equal_the_composition_of_G_kernels(G, side):
    T = SemidirectProduct(G, side)
    assert T._algebra_components  # the kernels on components are taken, not the series
    x, y = bundle_cases(G, 26)
    for dexpinv_side, sign in (("right", 1.0), ("left", -1.0)):  # dexp_{x,left} = dexp_{-x,right}
        dexp, dexpinv = bundle_definitions(G, sign * x, y)
        assert np.array_equal(T.dexp(x, y, dexpinv_side), dexp)  # a batch
        assert np.array_equal(T.dexpinv(x, y, dexpinv_side), dexpinv)
        for i in range(len(x)):  # one point: Python floats
            assert np.array_equal(T.dexp(x[i], y[i], dexpinv_side), dexp[i]), x[i]
            assert np.array_equal(T.dexpinv(x[i], y[i], dexpinv_side), dexpinv[i]), x[i]


@pytest.mark.parametrize("side", ["left", "right"])
def test_bundle_products_on_components_equal_the_general_product(side):
    # points stored as vectors (S^3's bundle): exp(x) M and M exp(x) on components (NumPy)
    # against Table I's product of G's array kernels (SemidirectProduct._product)
    T = SemidirectProduct(S3, side)
    assert T._point_components
    x, y = bundle_cases(S3, 27)
    M = T.exp(y)
    general = {"right_exp": T._product(*T.unpack(M), *T._exp_parts(x)),
               "left_exp": T._product(*T._exp_parts(x), *T.unpack(M))}
    assert np.array_equal(T.right_exp(M, x), general["right_exp"])  # a batch
    assert np.array_equal(T.left_exp(x, M), general["left_exp"])
    for i in range(len(x)):  # one point
        assert np.array_equal(T.right_exp(M[i], x[i]), general["right_exp"][i]), x[i]
        assert np.array_equal(T.left_exp(x[i], M[i]), general["left_exp"][i]), x[i]


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", [SO3, SE3], ids=["SO(3)", "SE(3)"])
def test_one_bundle_element_and_vee_on_floats_equal_the_batch(G, side):
    # the float paths of one element: the bundle's block (pack) and SE(3)'s vee
    T = SemidirectProduct(G, side)
    rng = np.random.default_rng(28)
    g, w = G.exp(algebra(G, rng, (5,))), rng.normal(size=(5, G.dim))
    X = rng.normal(size=(5,) + G.point_shape)  # not in the algebra: vee's least squares too
    for i in range(5):
        assert np.array_equal(T.pack(g[i], w[i]), T.pack(g[i:i + 1], w[i:i + 1])[0])
        assert np.array_equal(G.vee(X[i]), G.vee(X[i:i + 1])[0])
