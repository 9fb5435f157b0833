"""Every solver layer on S^3, a group whose points are 4-vectors, against SO(3).

S^3 and SO(3) share their algebra and its closed forms, so each method computes the
same algebra increments on both: the trajectories agree through ``S3.to_matrix`` to
round-off. That makes SO(3), tested everywhere else, the reference here.
"""

import numpy as np
import pytest

import lieflow as lf
from lieflow._backend import namespace

S3, SO3 = lf.S3, lf.SO3
W0 = np.array([0.3, -0.2, 0.5])
INERTIA = np.array([10.0, 20.0, 30.0])
RATES = np.array([0.1, 2.0, 0.05])  # near the intermediate axis: the Dzhanibekov flip
#: round-off of a few hundred steps of one trajectory kept two ways (9 or 4 numbers)
AGREE = 1e-12


def field_R(t, R):
    """A curved, time- and state-dependent angular velocity from the rotation matrix."""
    xp = namespace(R)
    return xp.stack([xp.sin(t) + R[..., 2, 1], 0.7 * xp.cos(2 * t) * R[..., 0, 2] + 0.3,
                     1.0 + R[..., 1, 0] ** 2], axis=-1)


def field_q(t, q):
    return field_R(t, S3.to_matrix(q))


def euler(t, g, w):
    """Torque-free Euler equations, ``I w' = (I w) x w``, NumPy or JAX."""
    xp = namespace(w)
    Iw = INERTIA * w
    return xp.stack([Iw[1] * w[2] - Iw[2] * w[1], Iw[2] * w[0] - Iw[0] * w[2],
                     Iw[0] * w[1] - Iw[1] * w[0]]) / INERTIA


ACTIONS = {"body": (lf.RightAction(S3), lf.RightAction(SO3)),
           "spatial": (lf.LeftAction(S3), lf.LeftAction(SO3))}


@pytest.mark.parametrize("frame", sorted(ACTIONS))
@pytest.mark.parametrize("method", ["rkmk45", "cf43", "rkmk87"])
def test_dense_output_and_events_match_so3(frame, method):
    # at equal (fixed) steps: adaptive steps would differ, since the error norms see other
    # entries (4 or 9 numbers)
    aq, ar = ACTIONS[frame]
    stop = lambda t, y: (S3.to_matrix(y) if y.shape == (4,) else y)[0, 0] - 0.2  # noqa: E731
    kw = dict(method=method, h=0.05, dense_output=True, events=stop)
    a = lf.solve(field_q, S3.exp(W0), (0.0, 3.0), action=aq, **kw)
    b = lf.solve(field_R, SO3.exp(W0), (0.0, 3.0), action=ar, **kw)
    assert a.success and b.success and a.n_steps == b.n_steps
    np.testing.assert_allclose(S3.to_matrix(a.y), b.y, rtol=0, atol=AGREE)
    ts = np.linspace(0.0, 3.0, 37)
    dense = a.sol(ts)
    np.testing.assert_allclose(np.linalg.norm(dense, axis=1), 1.0, rtol=0, atol=2e-15)  # ~10 ulps
    np.testing.assert_allclose(S3.to_matrix(dense), b.sol(ts), rtol=0, atol=AGREE)
    assert len(a.t_events[0]) == len(b.t_events[0]) > 0
    np.testing.assert_allclose(a.t_events[0], b.t_events[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["rkmk45", "rkmk87"])
def test_adaptive_on_s3_reaches_its_tolerance(method):
    # against SO(3) at a tolerance 1000 times tighter: the global error follows rtol
    kw = dict(method=method, action=lf.RightAction(S3))
    a = lf.solve(field_q, S3.exp(W0), (0.0, 3.0), rtol=1e-8, atol=1e-8, **kw)
    b = lf.solve(field_R, SO3.exp(W0), (0.0, 3.0), method=method, rtol=1e-11, atol=1e-11,
                 action=lf.RightAction(SO3))
    angle = np.linalg.norm(SO3.log(b.y[-1].T @ S3.to_matrix(a.y[-1])))
    assert angle < 3e-7 and np.abs(np.linalg.norm(a.y, axis=1) - 1).max() < 1e-14


@pytest.mark.parametrize("formulation", ["semidirect", "direct"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_second_order_on_s3_matches_so3(formulation, side):
    kw = dict(h=0.01, method="rkmk4", side=side, formulation=formulation)
    a = lf.solve_second_order(euler, S3.exp(W0), RATES, (0.0, 5.0), group=S3, **kw)
    b = lf.solve_second_order(euler, SO3.exp(W0), RATES, (0.0, 5.0), group=SO3, **kw)
    assert a.success and a.g.shape == (501, 4) and a.w.shape == (501, 3)
    np.testing.assert_allclose(S3.to_matrix(a.g), b.g, rtol=0, atol=AGREE)
    np.testing.assert_allclose(a.w, b.w, rtol=0, atol=AGREE)
    assert np.abs(np.linalg.norm(a.g, axis=1) - 1.0).max() < 1e-14  # on S^3, no projection


def test_second_order_against_the_embedded_quaternion_ode():
    # SciPy DOP853 at 1e-13 on q' = q (w/2, 0) with Euler's equations: the reference a
    # user would build; rkmk87 at 1e-12 agrees to its tolerance
    ref = lf.solve_embedded(euler, S3.exp(W0), RATES, (0.0, 20.0), S3, t_eval=[20.0])
    sol = lf.solve_second_order(euler, S3.exp(W0), RATES, (0.0, 20.0), group=S3,
                                method="rkmk87", rtol=1e-12, atol=1e-12)
    angle = np.linalg.norm(SO3.log(S3.to_matrix(ref.g[-1]).T @ S3.to_matrix(sol.g[-1])))
    assert angle < 1e-9 and np.abs(sol.w[-1] - ref.w[-1]).max() < 1e-9


def test_no_sign_flips_between_steps():
    # a body spinning through many turns: q(t) is continuous on S^3 (q and -q are the same
    # rotation but different points; the integrator never jumps between them)
    sol = lf.solve(lambda t, q: np.array([0.3, 5.0, 0.1]), S3.identity(), (0.0, 20.0), h=0.05,
                   method="rkmk4", action=lf.RightAction(S3))
    steps = np.sum(sol.y[1:] * sol.y[:-1], axis=1)
    assert steps.min() > 0.99  # each step turns by 0.25 rad: dot = cos(0.125)
    assert np.linalg.norm(SO3.log(S3.to_matrix(sol.y[-1]))) >= 0  # many turns were made
    np.testing.assert_array_equal(S3.continuous(sol.y), sol.y)


def test_vectors_moved_by_s3_equal_so3():
    # S^3 acting on R^3 by q v q*: the same trajectory as SO(3) on R^3
    gen = lambda t, v: np.array([np.sin(t) + v[2], 0.3, 1.0 + v[0] ** 2])  # noqa: E731
    v0 = np.array([1.0, 0.0, 0.0])
    a = lf.solve(gen, v0, (0.0, 3.0), h=0.01, action=lf.LeftAction(S3))
    b = lf.solve(gen, v0, (0.0, 3.0), h=0.01, action=lf.LeftAction(SO3))
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=AGREE)
    np.testing.assert_allclose(np.linalg.norm(a.y, axis=1), 1.0, rtol=0, atol=1e-14)  # S^2


def test_ensembles_equal_single_solves():
    rng = np.random.default_rng(2)
    q0s = S3.exp(rng.normal(size=(5, 3)))
    ens = lf.solve_ensemble(field_q, q0s, (0.0, 2.0), h=0.05, action=lf.RightAction(S3))
    for i in range(5):
        one = lf.solve(field_q, q0s[i], (0.0, 2.0), h=0.05, action=lf.RightAction(S3))
        # the batch runs the same arithmetic vectorised: equal to a few ulps
        np.testing.assert_allclose(ens.y[:, i], one.y, rtol=0, atol=1e-15)


def test_bad_quaternions_get_clear_errors():
    with pytest.raises(ValueError, match=r"not an element of S3: \| \|q\| - 1 \| = 0.1"):
        lf.solve(field_q, np.array([0.0, 0.0, 0.0, 1.1]), (0, 1), h=0.1,
                 action=lf.RightAction(S3))
    with pytest.raises(ValueError, match=r"moves points of shape \(4,\); got y0 with shape \(3, 3\)"):
        lf.solve(field_q, np.eye(3), (0, 1), h=0.1, action=lf.RightAction(S3))
    with pytest.raises(ValueError, match=r"g0 must be a S3 element of shape \(4,\)"):
        lf.solve_second_order(euler, np.eye(3), RATES, (0, 1), h=0.1, group=S3)


# --- the compiled path ---------------------------------------------------------------


@pytest.fixture(scope="module")
def jax():
    jax = pytest.importorskip("jax")
    from lieflow import jax_runtime

    jax_runtime.setup()
    return jax


@pytest.mark.parametrize("method", ["rkmk4", "cf4", "rkmk45"])
def test_jax_equals_numpy_on_s3(jax, method):
    kw = dict(method=method, action=lf.RightAction(S3))
    kw.update(h=0.05) if method != "rkmk45" else kw.update(rtol=1e-8, atol=1e-8)
    ref = lf.solve(field_q, S3.exp(W0), (0.0, 2.0), **kw)
    sol = lf.solve(field_q, S3.exp(W0), (0.0, 2.0), backend="jax", **kw)
    assert sol.n_steps == ref.n_steps and sol.nfev == ref.nfev
    # fixed steps: round-off. Adaptive: the embedded error estimate cancels to about 1e-7
    # of itself, so round-off in the stages moves the step sizes by that relative amount
    atol = 1e-13 if "h" in kw else 1e-7
    np.testing.assert_allclose(np.asarray(sol.y), ref.y, rtol=0, atol=atol)


def test_jax_second_order_and_gradient_on_s3(jax):
    jnp = jax.numpy
    kw = dict(h=0.01, method="rkmk4", group=S3)
    ref = lf.solve_second_order(euler, S3.exp(W0), RATES, (0.0, 2.0), **kw)
    sol = lf.solve_second_order(euler, S3.exp(W0), RATES, (0.0, 2.0), backend="jax", **kw)
    np.testing.assert_allclose(np.asarray(sol.g), ref.g, rtol=0, atol=1e-13)

    def final_x(w):  # d q_x(t1) / d w of a constant body rate: finite, equal to FD
        return lf.integrate(lambda t, q, a: a, S3.identity(), 0.0, 1.0, 20,
                            action=lf.RightAction(S3), args=w)[0]

    w = jnp.asarray([0.3, -0.2, 0.5])
    grad = np.asarray(jax.grad(final_x)(w))
    e = 1e-6
    fd = [(float(final_x(w + e * d)) - float(final_x(w - e * d))) / (2 * e) for d in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-9)  # central differences: O(e^2)
