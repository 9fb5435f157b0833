"""S^3 as the double cover of SO(3), its full-range log, SciPy interop, and RKMK on it.

The generic group suite (tests/test_groups.py, tests/test_closed_forms.py,
tests/test_groups_jax.py) checks S^3 as a Lie group in its own right; this file checks
what ties it to SO(3): the covering map ``R = S3.to_matrix(q)`` is a homomorphism that
takes S^3's exp, inverse, Ad, velocities and algebra maps to SO(3)'s; ``log`` is right
on the whole group (angles up to 2 pi, the cut locus ``q = -1``, against mpmath); the
conversions (``from_matrix``, scalar order, ``continuous``, SciPy ``Rotation``) say what
they do; and every method gives on S^3 the trajectory it gives on SO(3), to round-off,
with the order it has there (tests/test_order.py runs the S^3 problems of
tests/problems.py), and ``| |q| - 1 |`` stays at round-off over 10^6 steps.

Errors are absolute in the max norm: every quantity here is O(1) (unit quaternions,
rotation matrices, angles below 2 pi).
"""

from __future__ import annotations

import inspect

import mpmath as mp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lieflow as lf
from lieflow.methods import METHODS, ExtrinsicRK
from problems import PROBLEMS, SO3_TWINS

S3, SO3 = lf.S3, lf.SO3
EPS = np.finfo(float).eps
TWO_PI = 2.0 * np.pi
SIDES = ("left", "right")


def err(a, b):
    return float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))))


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def jax_or_skip(why):
    """The ``jax`` module in float64 (as lieflow's JAX path runs), or a skip saying ``why``."""
    pytest.importorskip("jax", reason=why)
    from lieflow import jax_runtime

    return jax_runtime.setup()


def derivative(f, h):
    """``f'(0)`` by the 5-point central difference: truncation ``h^4 |f^(5)| / 30``,
    round-off ``~1.5 eps |f| / h``."""
    return (f(-2 * h) - 8 * f(-h) + 8 * f(h) - f(2 * h)) / (12 * h)


def rotation_vectors(n=40, seed=0):
    """``(n + 11, 3)``: random axes at angles uniform in [0, 4 pi) (beyond S^3's period
    2 pi of the half angle, so both hemispheres), then hostile angles: 0, 1e-12, 1e-8,
    pi - 1e-9, pi, pi + 1e-9, 2 pi - 1e-6, 2 pi - 1e-9, 2 pi, 3 pi, 10."""
    rng = np.random.default_rng(seed)
    angles = np.concatenate([rng.uniform(0.0, 2.0 * TWO_PI, n),
                             [0.0, 1e-12, 1e-8, np.pi - 1e-9, np.pi, np.pi + 1e-9,
                              TWO_PI - 1e-6, TWO_PI - 1e-9, TWO_PI, 3 * np.pi, 10.0]])
    return unit(rng.normal(size=(len(angles), 3))) * angles[:, None]


def quaternions(n=40, seed=1):
    """Unit quaternions of both signs (``exp`` of :func:`rotation_vectors`)."""
    return S3.exp(rotation_vectors(n, seed))


# ---- the covering map S^3 -> SO(3) --------------------------------------------------------
def test_exp_covers_so3_exp():
    w = rotation_vectors()
    # both sides are a few products of coefficients accurate to ~1 ulp: measured 3 ulp
    assert err(S3.to_matrix(S3.exp(w)), SO3.exp(w)) <= 8 * EPS
    # one batch equals the loop (shape and values)
    looped = np.stack([S3.to_matrix(S3.exp(x)) for x in w])
    assert S3.to_matrix(S3.exp(w)).shape == (len(w), 3, 3)
    assert err(S3.to_matrix(S3.exp(w)), looped) <= EPS


def test_covering_map_is_a_homomorphism():
    q, p = quaternions(seed=2), quaternions(seed=3)
    R, P = S3.to_matrix(q), S3.to_matrix(p)
    # quadratic forms in unit quaternions and one 3x3 product: measured 2.3e-15 (10 ulp)
    assert err(S3.to_matrix(S3.compose(q, p)), R @ P) <= 16 * EPS
    # the conjugate maps to the transpose exactly: each entry is the transposed entry's
    # formula with q_v negated, and the products x y, x w, ... only change sign
    assert err(S3.to_matrix(S3.inverse(q)), np.swapaxes(R, -1, -2)) == 0.0
    assert err(S3.to_matrix(S3.identity()), np.eye(3)) == 0.0
    # q and -q cover the same rotation, exactly (every entry is even in q)
    assert err(S3.to_matrix(-q), R) == 0.0


def test_Ad_and_act_are_the_rotation():
    q, (w, v) = quaternions(seed=4), np.random.default_rng(5).normal(size=(2, 51, 3))
    R = S3.to_matrix(q)
    # R(q) v by two cross products against by the 3x3 matrix: a few ulp of |v| ~ 2
    assert err(S3.Ad(q, w), SO3.Ad(R, w)) <= 16 * EPS
    assert err(S3.act_on_vector(q, v), (R @ v[..., None])[..., 0]) <= 16 * EPS
    assert err(S3.Ad_matrix(q), SO3.Ad_matrix(R)) == 0.0  # both are R(q)
    assert err(S3.vector_velocity(w, v), SO3.vector_velocity(w, v)) <= 2 * EPS  # w x v


@pytest.mark.parametrize("side", SIDES)
def test_algebra_maps_are_so3s(side):
    """The algebra su(2) is so(3) in the rotation-vector basis: dexp, dexpinv, ad and
    the bracket are SO(3)'s, bit for bit (one shared implementation, RotationAlgebra)."""
    rng = np.random.default_rng(6)
    u = unit(rng.normal(size=(30, 3))) * rng.uniform(0.0, 6.0, (30, 1))  # angles below 2 pi
    v = rng.normal(size=(30, 3))
    for name in ("dexp", "dexpinv"):
        np.testing.assert_array_equal(getattr(S3, name)(u, v, side), getattr(SO3, name)(u, v, side))
    np.testing.assert_array_equal(S3.ad(u), SO3.ad(u))
    np.testing.assert_array_equal(S3.bracket(u, v), SO3.bracket(u, v))


def test_from_matrix_lifts_to_the_positive_hemisphere():
    q = quaternions(seed=7)
    q = q[np.abs(q[:, 3]) > 1e-12]  # at angle pi (w = 0 to round-off) both lifts are right
    lifted = S3.from_matrix(S3.to_matrix(q))
    # w >= 0 picks the sign (pi +- 1e-9 included); SO3.log is accurate to a few ulp up
    # to angle pi, and exp is 1/2-Lipschitz
    assert np.all(lifted[:, 3] >= 0.0)
    assert err(lifted, np.sign(q[:, 3:]) * q) <= 16 * EPS
    R = SO3.exp(rotation_vectors(seed=8))
    assert err(S3.to_matrix(S3.from_matrix(R)), R) <= 16 * EPS


def test_velocities_are_the_derivatives_of_products():
    rng = np.random.default_rng(9)
    q, w = quaternions(10, seed=10), unit(rng.normal(size=(21, 3)))
    # h = 1e-3: truncation <= 3e-14 (|w| = 1, so every derivative of these products is at
    # most 1), round-off ~3e-13
    body = derivative(lambda e: S3.compose(q, S3.exp(e * w)), 1e-3)
    spatial = derivative(lambda e: S3.compose(S3.exp(e * w), q), 1e-3)
    assert err(S3.right_velocity(q, w), body) <= 1e-12
    assert err(S3.left_velocity(w, q), spatial) <= 1e-12
    # and through the covering map they are SO(3)'s R hat(w) and hat(w) R
    R = S3.to_matrix(q)
    assert err(derivative(lambda e: S3.to_matrix(S3.compose(q, S3.exp(e * w))), 1e-3),
               SO3.right_velocity(R, w)) <= 1e-12


def test_continuous_removes_the_sign_jumps():
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 6.0, 200)
    smooth = S3.exp(np.stack([np.sin(t), 0.5 * t, np.cos(2 * t)], axis=-1))  # (200, 4)
    batch = np.stack([smooth, S3.inverse(smooth)], axis=1)  # (200, 2, 4): batches too
    signs = rng.choice([-1.0, 1.0], size=batch.shape[:-1] + (1,))
    signs[0] = 1.0  # the first element is kept as given
    out = S3.continuous(signs * batch)
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) >= 0.0)
    # each element is +- its input, exactly: here the input before the flips
    np.testing.assert_array_equal(out, batch)
    with pytest.raises(ValueError, match=r"got shape \(4,\)"):
        S3.continuous(smooth[0])


def test_scalar_first_order():
    q = np.array([1.0, 2.0, 3.0, 4.0])  # x, y, z, w
    np.testing.assert_array_equal(S3.to_wxyz(q), [4.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(S3.from_wxyz([4.0, 1.0, 2.0, 3.0]), q)
    batch = quaternions(seed=12).reshape(17, 3, 4)
    np.testing.assert_array_equal(S3.from_wxyz(S3.to_wxyz(batch)), batch)
    np.testing.assert_array_equal(S3.to_wxyz(batch)[..., 0], batch[..., 3])


# ---- log on the whole group: near 2 pi and at the cut locus ------------------------------
def mp_log(q):
    """The rotation vector ``2 atan2(|q_v|, w) q_v / |q_v|`` of the double ``q``, at 50
    digits, rounded once."""
    with mp.workdps(50):
        v = [mp.mpf(float(c)) for c in q[:3]]
        s = mp.sqrt(sum(c * c for c in v))
        angle = 2 * mp.atan2(s, mp.mpf(float(q[3])))
        return np.array([float(angle * c / s) for c in v])


@pytest.mark.parametrize("angle", [1e-8, 1.0, np.pi - 1e-9, np.pi, np.pi + 1e-9, 4.0,
                                   TWO_PI - 1e-3, TWO_PI - 1e-6, TWO_PI - 1e-9])
def test_log_matches_mpmath(angle):
    rng = np.random.default_rng(13)
    for axis in unit(rng.normal(size=(10, 3))):
        q = S3.exp(angle * axis)
        x = S3.log(q)
        # log of the double q: |q_v| and atan2 to an ulp each, and near 2 pi |q_v| is read
        # from q_v itself (not sin(half)): a few ulp of 2 pi
        assert err(x, mp_log(q)) <= 4 * EPS * TWO_PI, (angle, axis)
        # exp is 1/2-Lipschitz, so exp(log(q)) == q to round-off even where log is ill
        # conditioned (its condition number ~ 1 / (2 pi - angle) at the cut locus)
        assert err(S3.exp(x), q) <= 4 * EPS, (angle, axis)


def test_log_of_minus_q_is_the_other_way_round():
    """``-exp(t a) = exp(-(2 pi - t) a)``: the other lift of the same rotation."""
    rng = np.random.default_rng(14)
    a = unit(rng.normal(size=(50, 3)))
    t = rng.uniform(0.01, np.pi, (50, 1))
    # log well conditioned at angles 2 pi - t >= pi: a few ulp of 2 pi
    assert err(S3.log(-S3.exp(t * a)), -(TWO_PI - t) * a) <= 8 * EPS * TWO_PI


def test_log_gradient_under_jax():
    """The gradient of log in q: finite at the identity (``2 [I 0]``: log(q) = 2 q_v to
    first order, through the where that keeps sqrt'(0) out), and equal to central
    differences at generic angles and near 2 pi."""
    jax = jax_or_skip("the gradient test needs jax")
    jacobian = jax.jit(jax.jacrev(S3.log))
    at_identity = np.asarray(jacobian(jax.numpy.asarray(S3.identity())))
    np.testing.assert_array_equal(at_identity, np.hstack([2.0 * np.eye(3), np.zeros((3, 1))]))
    for angle in (1.0, 3.0, TWO_PI - 1e-2):
        q = S3.exp(angle * unit(np.array([1.0, 2.0, 2.0])))
        fd = np.stack([derivative(lambda t: S3.log(q + t * e), 1e-5) for e in np.eye(4)], axis=-1)
        # the k-th derivative of log grows like 2 pi / |q_v|^k (|q_v| = 5e-3 at 2 pi - 1e-2,
        # where |fd| ~ 1e3): truncation ~1e-11 and round-off ~1e-13 relative to |fd|
        assert err(np.asarray(jacobian(jax.numpy.asarray(q))), fd) <= 1e-10 * max(
            1.0, np.abs(fd).max()), angle


def test_cut_locus():
    minus_one = np.array([0.0, 0.0, 0.0, -1.0])
    np.testing.assert_array_equal(S3.log(minus_one), [TWO_PI, 0.0, 0.0])
    np.testing.assert_array_equal(S3.log(np.stack([minus_one, S3.identity()])),
                                  [[TWO_PI, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # exp(2 pi e_x) = (sin(pi) e_x, cos(pi)): sin(fl(pi)) = 1.2e-16, and cos(pi) as
    # 1 - (t/2)^2 (1 - cos(t/2)) / (t/2)^2 is 2 ulp from -1 (measured 4.4e-16)
    assert err(S3.exp(S3.log(minus_one)), minus_one) <= 4 * EPS
    # every axis at angle 2 pi is -1
    axes = unit(np.random.default_rng(15).normal(size=(20, 3)))
    assert err(S3.exp(TWO_PI * axes), minus_one) <= 4 * EPS


# ---- SciPy interop -------------------------------------------------------------------------
def up_to_sign(q, reference):
    """``q`` with each element's sign chosen to match ``reference`` (the same rotation)."""
    return q * np.where(np.sum(q * reference, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)


def test_from_scipy_is_exp_of_the_rotation_vector():
    w = rotation_vectors(seed=16)
    q = S3.from_scipy(Rotation.from_rotvec(w))
    assert q.shape == (len(w), 4)  # a Rotation of N gives N points
    # two implementations of the half-angle formula: measured 5.0e-16
    assert err(up_to_sign(q, S3.exp(w)), S3.exp(w)) <= 4 * EPS
    one = S3.from_scipy(Rotation.from_rotvec(w[0]))
    assert one.shape == (4,)
    assert err(up_to_sign(one, S3.exp(w[0])), S3.exp(w[0])) <= 4 * EPS
    R = SO3.from_scipy(Rotation.from_rotvec(w))
    assert R.shape == (len(w), 3, 3)
    assert SO3.from_scipy(Rotation.from_rotvec(w[0])).shape == (3, 3)
    assert err(R, SO3.exp(w)) <= 8 * EPS  # through SciPy's quaternion: measured 5.3e-16


def test_scipy_round_trips():
    """SciPy's ``from_quat`` divides by the norm and keeps the sign (no canonical form):
    the round trip is bit for bit exactly where ``sqrt(x^2 + y^2 + z^2 + w^2)`` rounds to
    1.0 (49% of exp's outputs here, 56% of 10^5), and within the norm's rounding (an ulp
    or two) elsewhere; lieflow adds nothing to SciPy's own ``from_quat(q).as_quat()``."""
    q = quaternions(500, seed=17)
    back = S3.from_scipy(S3.to_scipy(q))
    np.testing.assert_array_equal(back, Rotation.from_quat(q).as_quat())
    exact = np.sqrt(np.sum(q * q, axis=-1)) == 1.0
    assert 0.2 < exact.mean() < 0.9  # both kinds are present
    np.testing.assert_array_equal(back[exact], q[exact])
    assert err(back, q) <= 4 * EPS  # 1 / (1 + 2 ulp), rounded: measured 3 ulp
    for simple in ([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0], [0.6, 0.0, 0.0, 0.8],
                   [0.5, -0.5, 0.5, -0.5]):  # norm exactly 1 in floating point
        np.testing.assert_array_equal(S3.from_scipy(S3.to_scipy(simple)), simple)
    # two codings of R(q), one after SciPy's normalisation: measured 7 ulp
    assert err(S3.to_scipy(q).as_matrix(), S3.to_matrix(q)) <= 16 * EPS
    R = SO3.exp(rotation_vectors(seed=18))
    # through SciPy's quaternion and back: measured 3 ulp
    assert err(SO3.from_scipy(SO3.to_scipy(R)), R) <= 8 * EPS
    # matrix -> SciPy -> quaternion inverts the covering map, up to sign: measured 6.5 ulp
    assert err(up_to_sign(S3.from_scipy(SO3.to_scipy(S3.to_matrix(q))), q), q) <= 16 * EPS


@pytest.mark.skipif("scalar_first" not in inspect.signature(Rotation.as_quat).parameters,
                    reason="this SciPy's Rotation has no scalar_first (SciPy >= 1.14)")
def test_scalar_first_matches_scipy():
    q = quaternions(seed=19)
    np.testing.assert_array_equal(S3.to_scipy(q).as_quat(scalar_first=True),
                                  S3.to_wxyz(Rotation.from_quat(q).as_quat()))
    wxyz = S3.to_wxyz(q)
    np.testing.assert_array_equal(
        S3.from_scipy(Rotation.from_quat(wxyz, scalar_first=True)), Rotation.from_quat(q).as_quat())


def test_scipy_errors():
    with pytest.raises(ValueError, match=r"\| \|q\| - 1 \| = 0\.1"):
        S3.to_scipy(1.1 * S3.exp(np.array([0.3, 0.2, -0.1])))
    with pytest.raises(ValueError, match=r"got shape \(2, 3, 4\)"):
        S3.to_scipy(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"got shape \(3,\)"):
        S3.to_scipy(np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"R\^T R - I"):
        SO3.to_scipy(1.1 * np.eye(3))
    with pytest.raises(ValueError, match=r"got shape \(3,\)"):
        SO3.to_scipy(np.ones(3))
    for G in (S3, SO3):
        with pytest.raises(TypeError, match=r"scipy\.spatial\.transform\.Rotation.*got ndarray"):
            G.from_scipy(np.eye(3))


# ---- integrating on S^3 ----------------------------------------------------------------------
#: every method but the extrinsic ones, which step in the embedding (R^4 against R^3x3) and
#: so differ at their order: those are compared by order only (tests/test_order.py)
INTRINSIC = sorted(name for name, m in METHODS.items() if not isinstance(m, ExtrinsicRK))


@pytest.mark.parametrize("problem", sorted(SO3_TWINS))
def test_references_agree_through_the_covering_map(problem):
    s3, so3 = PROBLEMS[problem], SO3_TWINS[problem]
    assert err(S3.to_matrix(s3.y0), so3.y0) <= 4 * EPS
    # two DOP853 runs at rtol = atol = 1e-13 on different embeddings: measured 1.8e-14
    assert err(S3.to_matrix(s3.reference), so3.reference) <= 1e-12
    assert S3.defects(s3.reference)["| |q| - 1 |"] <= 1e-12


@pytest.mark.parametrize("problem", sorted(SO3_TWINS))
@pytest.mark.parametrize("method", INTRINSIC)
def test_trajectory_equals_so3s(method, problem):
    """The same algebra increments (SO(3)'s dexpinv, the same field through R = R(q)),
    exponentiated on S^3 and on SO(3): the trajectories agree through the covering map."""
    s3, so3 = PROBLEMS[problem], SO3_TWINS[problem]
    a, b = (lf.solve(p.generator, p.y0, (0.0, p.t1), h=p.t1 / 40, method=method, action=p.action)
            for p in (s3, so3))
    assert a.success and b.success
    assert a.y.shape == (41, 4) and b.y.shape == (41, 3, 3)
    # 40 steps of a few ulp each on O(1) states, propagated by a flow that neither
    # grows nor shrinks rotations: measured <= 7.3e-15 over all methods, both actions
    assert err(S3.to_matrix(a.y), b.y) <= 3e-14
    assert np.max(S3.defects(a.y)["| |q| - 1 |"]) <= 40 * EPS


@pytest.mark.slow
@pytest.mark.parametrize("action", [lf.LeftAction(S3), lf.RightAction(S3)], ids=repr)
def test_unit_norm_over_a_million_steps(action):
    """RKMK4 never leaves S^3 but by round-off: no step moves |q| by more than an ulp or
    two, with no bias, so the defect is a random walk."""
    jnp = jax_or_skip("10^6 steps are quick on the compiled path only").numpy

    def field(t, q):  # constant plus time: cheap, and turning about every axis
        return jnp.stack([1.0 + 0.0 * t, 0.5 * jnp.sin(t), 0.3 * t])

    sol = lf.solve(field, jnp.asarray(S3.exp(np.array([0.3, -0.5, 0.9]))), (0.0, 100.0),
                   h=1e-4, method="rkmk4", action=action)
    assert sol.success and sol.y.shape == (10 ** 6 + 1, 4)
    defect = S3.defects(np.asarray(sol.y))["| |q| - 1 |"]
    # a random walk of 10^6 one-ulp steps reaches ~sqrt(10^6) eps = 2.2e-13; a bias of
    # one ulp per step would reach 2.2e-10. Measured: 1.19e-13 (left), 7.0e-14 (right)
    assert np.max(defect) <= 4e-13
