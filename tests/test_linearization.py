"""lf.linearize and lf.propagate_covariance: state-transition matrices of the discrete flow,
the log-linear property of inertial navigation, and covariances against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

import lieflow as lf
from lieflow._backend import namespace
from lieflow.linearization import difference, perturb

from problems import PROBLEMS

GRAVITY = np.array([0.0, 0.0, -9.81])


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def navigation(omega, accel):
    """The strapdown generator on SE_2(3) (right action; algebra (nu, rho, omega)) with body
    rate ``omega(t)`` and specific force ``accel(t)`` plus the noise input ``w`` (gyro, accel):
    ``R' = R hat(w)``, ``v' = R a + g``, ``p' = v``. Batched over leading axes of ``y``."""

    def generator(t, y, w):
        xp = namespace(y)
        R, v = y[..., :3, :3], y[..., :3, 3]
        RT = xp.swapaxes(R, -1, -2)
        nu = accel(t, xp) + w[..., 3:] + xp.einsum("...ij,j->...i", RT, xp.asarray(GRAVITY))
        rho = xp.einsum("...ij,...j->...i", RT, v)
        return xp.concatenate([nu + 0.0 * rho, rho, omega(t, xp) + w[..., :3] + 0.0 * rho], -1)

    return generator


def _turn(t, xp):
    return xp.stack([0.3 * xp.sin(t), xp.asarray(0.2), 0.1 * xp.cos(2 * t)])


def _push(t, xp):
    return xp.stack([xp.asarray(0.5), 0.2 * xp.cos(t), xp.asarray(9.81)])


def _roll(t, xp):
    return xp.stack([0.8 * xp.cos(3 * t), -0.4 + 0.0 * t, 0.6 * xp.sin(t)])


def _climb(t, xp):
    return xp.stack([1.5 * xp.sin(t), xp.asarray(-0.7), 10.5 + 0.5 * xp.cos(2 * t)])


NAV = navigation(_turn, _push)
NAV_OTHER = navigation(_roll, _climb)
Y0 = lf.SE23.exp(np.array([1.0, 0.5, -0.2, 3.0, 2.0, 1.0, 0.3, -0.2, 0.5]))
Y0_OTHER = lf.SE23.exp(np.array([-2.0, 4.0, 0.7, -10.0, 5.0, 30.0, 2.5, 0.4, -1.0]))
RIGHT = lf.RightAction(lf.SE23)


def nominal(gen):
    return lambda t, y: gen(t, y, np.zeros(6))


def fd_transition(problem_gen, y0, t1, h, action, perturbation, eps=1e-5, **kw):
    """Central differences of the final state of lf.solve along each tangent direction."""
    G = action.group

    def final(y):
        return lf.solve(problem_gen, y, (0.0, t1), h=h, action=action, check=False, **kw).y[-1]

    yN = final(y0)
    J = np.zeros((G.dim, G.dim))
    for j in range(G.dim):
        e = np.zeros(G.dim)
        e[j] = eps
        J[:, j] = (difference(G, yN, final(perturb(G, y0, e, perturbation)), perturbation)
                   - difference(G, yN, final(perturb(G, y0, -e, perturbation)), perturbation)) / (2 * eps)
    return J


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max()


# -- Phi against finite differences of the solve ----------------------------------------------

@pytest.mark.parametrize("perturbation", ["right", "left"])
@pytest.mark.parametrize("name", ["so3_left", "se3_right", "s3_right"])
def test_phi_matches_finite_differences_of_the_solve(name, perturbation):
    prob = PROBLEMS[name]
    lin = lf.linearize(prob.generator, prob.y0, (0.0, prob.t1), h=0.05, action=prob.action,
                       perturbation=perturbation)
    assert lin.success and lin.Phi.shape == (21, prob.action.group.dim, prob.action.group.dim)
    np.testing.assert_array_equal(lin.Phi[0], np.eye(prob.action.group.dim))
    # the nominal states are lf.solve's, bit for bit
    sol = lf.solve(prob.generator, prob.y0, (0.0, prob.t1), h=0.05, action=prob.action)
    np.testing.assert_array_equal(lin.y, sol.y)
    J = fd_transition(prob.generator, prob.y0, prob.t1, 0.05, prob.action, perturbation)
    # central differences with eps = 1e-5 are good to ~1e-10; the bar is 1e-7
    assert rel(lin.Phi[-1], J) < 1e-8


@pytest.mark.parametrize("method", ["rkmk4", "cg3", "cf4", "rkmk45"])
@pytest.mark.parametrize("perturbation", ["right", "left"])
def test_phi_on_se23_navigation_is_the_derivative_of_the_discrete_flow(method, perturbation):
    # a coarse step, so the discrete flow differs visibly from the exact one: Phi must be
    # the derivative of what the method computes, not of the exact flow
    lin = lf.linearize(NAV, Y0, (0.0, 2.0), h=0.1, action=RIGHT, method=method,
                       perturbation=perturbation, noise_dim=6, vectorized=True)
    J = fd_transition(nominal(NAV), Y0, 2.0, 0.1, RIGHT, perturbation, method=method)
    assert rel(lin.Phi[-1], J) < 1e-8


def test_vectorized_and_looped_stencils_agree():
    a = lf.linearize(NAV, Y0, (0.0, 0.5), h=0.05, action=RIGHT, noise_dim=6, vectorized=True)
    b = lf.linearize(NAV, Y0, (0.0, 0.5), h=0.05, action=RIGHT, noise_dim=6, vectorized=False)
    # the same arithmetic, batched or one by one: equal to a few ulps of the entries
    assert rel(a.Phi, b.Phi) < 1e-13 and rel(a.G, b.G) < 1e-13
    # evaluations at one point each, however they are batched: 10 steps of 4 stages, the
    # nominal point and the 4 (9 + 6) perturbed ones
    assert a.nfev == b.nfev == 10 * 4 * (1 + 60)


@pytest.mark.parametrize("save", ["all", "final"])
def test_an_empty_span_gives_the_initial_state(save):
    lin = lf.linearize(NAV, Y0, (1.0, 1.0), h=0.1, action=RIGHT, noise_dim=6, P0=np.eye(9),
                       save=save)
    assert lin.success and lin.t[-1] == 1.0 and len(lin.t) == (1 if save == "all" else 2)
    np.testing.assert_array_equal(lin.Phi[-1], np.eye(9))
    np.testing.assert_array_equal(lin.P[-1], np.eye(9))
    np.testing.assert_array_equal(lin.y[-1], Y0)


@pytest.mark.parametrize("method", ["rkmk4", "rkmk4_opt", "cf4", "rk4"])
def test_blocks_of_steps_give_the_step_by_step_derivatives(method, monkeypatch):
    # the perturbed steps of many steps run as one batch, each step's time rescaled to [0, 1];
    # a grid with a short last step (0.05 after ten of 0.1) has two step sizes in one block
    from lieflow import linearization

    def run():
        return lf.linearize(NAV, Y0, (0.0, 1.05), h=0.1, action=RIGHT, method=method,
                            noise_dim=6, vectorized=True)

    whole = run()
    monkeypatch.setattr(linearization, "BLOCK_POINTS", 60)  # one step per block
    single = run()
    monkeypatch.setattr(linearization, "BLOCK_POINTS", 180)  # blocks of 3: 3 + 3 + 3 + 2
    blocks = run()
    assert whole.success and len(whole.F) == 11 and whole.t[-1] == 1.05
    # the same arithmetic in batches of other sizes: equal to round-off of the entries
    for other in (single, blocks):
        assert rel(other.F, whole.F) < 1e-13 and rel(other.G, whole.G) < 1e-13
        np.testing.assert_array_equal(other.y, whole.y)
    # and the short last step's derivative is that step's own (central differences of one
    # step from the nominal state at t = 1.0, to their ~1e-10)
    def last_step(y):
        return lf.solve(nominal(NAV), y, (1.0, 1.05), h=0.05, action=RIGHT, method=method,
                        check=False).y[-1]

    eps, J = 1e-5, np.zeros((9, 9))
    for j in range(9):
        e = eps * np.eye(9)[j]
        J[:, j] = (difference(lf.SE23, whole.y[-1], last_step(perturb(lf.SE23, whole.y[-2], e, "right")), "right")
                   - difference(lf.SE23, whole.y[-1], last_step(perturb(lf.SE23, whole.y[-2], -e, "right")), "right")) / (2 * eps)
    assert rel(whole.F[-1], J) < 1e-8


def test_a_perturbed_step_failing_mid_block_keeps_the_steps_before(monkeypatch):
    # the nominal solve runs through; the generator fails on perturbed noise inputs after
    # t = 0.42, so the derivative of the step from t = 0.4 (stage time 0.45) is missing
    from lieflow import linearization

    def gen(t, y, w):
        if t > 0.42 and np.any(w != 0.0):
            raise RuntimeError("saturated")
        return NAV(t, y, w)

    for points in (8192, 120):  # one block, and blocks of two steps (the failure in the third)
        monkeypatch.setattr(linearization, "BLOCK_POINTS", points)
        for vectorized in (True, False):
            lin = lf.linearize(gen, Y0, (0.0, 1.0), h=0.1, action=RIGHT, noise_dim=6,
                               vectorized=vectorized, P0=np.eye(9), save="final")
            assert not lin.success and "saturated" in lin.message and "0.45" in lin.message
            assert lin.t.tolist() == [0.0, 0.4]
            full = lf.linearize(NAV, Y0, (0.0, 0.4), h=0.1, action=RIGHT, noise_dim=6,
                                vectorized=vectorized, P0=np.eye(9))
            np.testing.assert_array_equal(lin.y[-1], full.y[-1])
            assert rel(lin.P[-1], full.P[-1]) < 1e-13


def test_a_generator_that_cannot_take_a_batch_is_named():
    with pytest.raises(ValueError, match=r"vectorized=True.*60 perturbed points.*\(60, 9\)"):
        lf.linearize(lambda t, y, w: NAV(t, y, w).reshape(-1)[:9], Y0, (0.0, 0.5), h=0.1, action=RIGHT,
                     noise_dim=6, vectorized=True)


def test_phi_is_the_product_of_the_steps_and_n_steps_matches_h():
    lin = lf.linearize(NAV, Y0, (0.0, 1.0), n_steps=10, action=RIGHT, noise_dim=6,
                       vectorized=True)
    assert lin.F.shape == (10, 9, 9) and lin.G.shape == (10, 9, 6)
    Phi = np.eye(9)
    for F in lin.F:
        Phi = F @ Phi
    np.testing.assert_allclose(lin.Phi[-1], Phi, rtol=0, atol=1e-13 * np.abs(Phi).max())
    final = lf.linearize(NAV, Y0, (0.0, 1.0), n_steps=10, action=RIGHT, noise_dim=6,
                         vectorized=True, save="final")
    assert final.t.tolist() == [0.0, 1.0] and final.F is None
    np.testing.assert_array_equal(final.Phi[-1], lin.Phi[-1])
    np.testing.assert_array_equal(final.y[-1], lin.y[-1])


def test_noise_jacobian_matches_finite_differences():
    # G_k = d y_{k+1} / d w_k: perturb the noise held over one step
    lin = lf.linearize(NAV, Y0, (0.0, 0.1), h=0.1, action=RIGHT, noise_dim=6)
    sys_at = lambda w: lf.solve(lambda t, y: NAV(t, y, w), Y0, (0.0, 0.1), h=0.1, action=RIGHT).y[-1]
    yN = sys_at(np.zeros(6))
    G = np.zeros((9, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = 1e-5
        G[:, j] = (difference(lf.SE23, yN, sys_at(e), "right")
                   - difference(lf.SE23, yN, sys_at(-e), "right")) / 2e-5
    assert rel(lin.G[0], G) < 1e-8


# -- the log-linear property (Barrau & Bonnabel 2017) -----------------------------------------

def _right_invariant_A():
    # xi' = A xi for the right-invariant error exp(xi) = y_perturbed y^{-1} of the bias-free
    # strapdown equations, in SE_2(3)'s ordering (nu, rho, omega): nu' = hat(g) omega, rho' = nu
    A = np.zeros((9, 9))
    A[0:3, 6:9] = skew(GRAVITY)
    A[3:6, 0:3] = np.eye(3)
    return A


def test_right_invariant_error_is_log_linear_and_trajectory_free():
    T = 3.0
    a = lf.linearize(NAV, Y0, (0.0, T), h=0.02, action=RIGHT, perturbation="left", noise_dim=6,
                     vectorized=True)
    b = lf.linearize(NAV_OTHER, Y0_OTHER, (0.0, T), h=0.02, action=RIGHT, perturbation="left",
                     noise_dim=6, vectorized=True)
    exact = np.array([expm(_right_invariant_A() * t) for t in a.t])
    # the same Phi on two unrelated trajectories, and it is exp(A t): the discrete flow keeps
    # the property to the stencil's accuracy (~1e-11 relative), far inside 1e-8
    assert rel(a.Phi, exact) < 1e-8 and rel(b.Phi, exact) < 1e-8
    # the left-invariant (body-frame) error has no such property: Phi depends on the inputs
    c = lf.linearize(NAV, Y0, (0.0, T), h=0.02, action=RIGHT, perturbation="right", noise_dim=6,
                     vectorized=True)
    d = lf.linearize(NAV_OTHER, Y0_OTHER, (0.0, T), h=0.02, action=RIGHT, perturbation="right",
                     noise_dim=6, vectorized=True)
    assert rel(c.Phi[-1], d.Phi[-1]) > 0.1


# -- covariance against Monte Carlo ------------------------------------------------------------

N_MC = 10_000
#: Each entry of a sample covariance of N Gaussian draws has standard deviation
#: sqrt((P_ij^2 + P_ii P_jj) / N); with 45 distinct entries, |z| < 4.5 per entry keeps the
#: family-wise false-alarm rate below 45 * 7e-6 = 3e-4 (a fixed seed makes it reproducible).
Z = 4.5


def _sample_covariance(D):
    D = D - D.mean(axis=0)
    return D.T @ D / (len(D) - 1)


def _assert_within_sampling_error(C, P, n):
    sd = np.sqrt((P ** 2 + np.outer(np.diag(P), np.diag(P))) / n)
    z = np.abs(C - P) / sd
    assert z.max() < Z, f"largest z-score {z.max():.2f} at {np.unravel_index(z.argmax(), z.shape)}"


@pytest.mark.parametrize("perturbation", ["right", "left"])
def test_covariance_of_initial_errors_against_monte_carlo(perturbation):
    rng = np.random.default_rng(7)
    T, h = 2.0, 0.05
    # small errors, so the neglected O(|d|^2) terms (~1e-3 relative) stay far below the
    # sampling error (1 / sqrt(N) = 1e-2)
    L = np.diag([1e-3, 2e-3, 1e-3, 5e-3, 5e-3, 1e-2, 1e-3, 2e-3, 1.5e-3])
    L[6, 0] = L[7, 3] = 5e-4
    P0 = L @ L.T
    lin = lf.linearize(NAV, Y0, (0.0, T), h=h, action=RIGHT, perturbation=perturbation,
                       noise_dim=6, P0=P0, vectorized=True)
    d0 = rng.standard_normal((N_MC, 9)) @ L.T
    starts = perturb(lf.SE23, np.broadcast_to(Y0, (N_MC, 5, 5)), d0, perturbation)
    ens = lf.solve_ensemble(nominal(NAV), starts, (0.0, T), h=h, action=RIGHT, save="final",
                            check=False)
    D = difference(lf.SE23, np.broadcast_to(lin.y[-1], (N_MC, 5, 5)), ens.y[-1], perturbation)
    _assert_within_sampling_error(_sample_covariance(D), lin.P[-1], N_MC)


def test_covariance_with_input_noise_against_monte_carlo():
    # white noise on gyro and accelerometer, one draw per step (held over it), covariance
    # Sigma per draw: the density is S = Sigma h (module docstring of lieflow.linearization)
    rng = np.random.default_rng(11)
    T, h = 1.0, 0.05
    sigma = np.array([2e-3, 2e-3, 3e-3, 2e-2, 2e-2, 3e-2])
    P0 = np.diag(np.r_[np.full(3, 1e-3), np.full(3, 2e-3), np.full(3, 1e-3)] ** 2)
    lin = lf.linearize(NAV, Y0, (0.0, T), h=h, action=RIGHT, perturbation="left", noise_dim=6,
                       P0=P0, noise_density=np.diag(sigma ** 2) * h, vectorized=True)
    y = perturb(lf.SE23, np.broadcast_to(Y0, (N_MC, 5, 5)),
                rng.standard_normal((N_MC, 9)) * np.sqrt(np.diag(P0)), "left")
    for k in range(len(lin.t) - 1):
        w = rng.standard_normal((N_MC, 6)) * sigma
        step = lf.solve_ensemble(NAV, y, (lin.t[k], lin.t[k + 1]), n_steps=1, action=RIGHT,
                                 args=w, save="final", check=False)
        y = step.y[-1]
    D = difference(lf.SE23, np.broadcast_to(lin.y[-1], (N_MC, 5, 5)), y, "left")
    _assert_within_sampling_error(_sample_covariance(D), lin.P[-1], N_MC)
    # and propagate_covariance gives the same P afterwards
    np.testing.assert_allclose(lf.propagate_covariance(lin, P0, np.diag(sigma ** 2) * h),
                               lin.P, rtol=1e-12, atol=0)


# -- failures and bad input --------------------------------------------------------------------

def test_a_generator_failing_mid_run_keeps_the_steps_before():
    def gen(t, y, w):
        if t > 0.42:
            raise RuntimeError("sensor dropout")
        return NAV(t, y, w)

    lin = lf.linearize(gen, Y0, (0.0, 1.0), h=0.1, action=RIGHT, noise_dim=6)
    assert not lin.success and lin.status == -1
    assert "sensor dropout" in lin.message and "0.45" in lin.message
    assert lin.t[-1] == pytest.approx(0.4) and len(lin.Phi) == len(lin.t) == len(lin.y) == 5

    def nan_gen(t, y, w):
        return NAV(t, y, w) * (np.nan if t > 0.42 else 1.0)

    lin = lf.linearize(nan_gen, Y0, (0.0, 1.0), h=0.1, action=RIGHT, noise_dim=6)
    assert not lin.success and "NaN" in lin.message and "0.45" in lin.message


@pytest.mark.parametrize("kwargs, match", [
    ({"perturbation": "body"}, "perturbation must be one of"),
    ({"save": "some"}, "save must be one of"),
    ({"noise_dim": -1}, "noise_dim"),
    ({"noise_density": np.eye(6)}, "needs P0"),
    ({"P0": np.eye(3)}, r"P0 must be a finite \(9, 9\)"),
    ({"P0": np.triu(np.ones((9, 9)))}, "symmetric"),
    ({"P0": -np.eye(9)}, "positive semidefinite"),
    ({"P0": np.eye(9), "noise_density": np.diag([1.0, 1, 1, 1, 1, -1e-3])}, "positive semidefinite"),
    ({"fd_step": 0.0}, "fd_step"),
    ({"h": None}, "exactly one of h"),
])
def test_bad_input_is_named(kwargs, match):
    base = dict(h=0.1, action=RIGHT, noise_dim=6)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        lf.linearize(NAV, Y0, (0.0, 1.0), **base)


def test_a_generator_without_the_noise_input_is_named():
    with pytest.raises(TypeError, match=r"linearize calls generator\(t, y, w\).*noise_dim=6"):
        lf.linearize(nominal(NAV), Y0, (0.0, 1.0), h=0.1, action=RIGHT, noise_dim=6)
    with pytest.raises(TypeError, match=r"generator\(t, y\).*needs noise_dim"):
        lf.linearize(NAV, Y0, (0.0, 1.0), h=0.1, action=RIGHT)


def test_points_must_be_group_elements():
    prob = PROBLEMS["sphere"]
    with pytest.raises(ValueError, match="group elements"):
        lf.linearize(prob.generator, prob.y0, (0.0, 1.0), h=0.1, action=prob.action)


# -- the compiled path ------------------------------------------------------------------------

@pytest.mark.slow  # two compiles of a forward-mode-differentiated SE_2(3) step
def test_jax_phi_is_exact_and_agrees_with_numpy():
    pytest.importorskip("jax")
    from lieflow import jax_runtime
    jax_runtime.setup()
    kw = dict(h=0.05, action=RIGHT, perturbation="left", noise_dim=6, P0=np.eye(9) * 1e-6,
              noise_density=np.eye(6) * 1e-6)
    a = lf.linearize(NAV, Y0, (0.0, 1.0), **kw, vectorized=True)
    b = lf.linearize(NAV, Y0, (0.0, 1.0), **kw, backend="jax")
    assert b.success and b.Phi.shape == a.Phi.shape
    # forward-mode derivatives against the stencil's ~1e-12: agreement to 1e-10
    assert rel(b.Phi, a.Phi) < 1e-10 and rel(b.G, a.G) < 1e-10 and rel(b.P, a.P) < 1e-10
    np.testing.assert_allclose(np.asarray(b.y), a.y, rtol=0, atol=1e-13)
    c = lf.linearize(NAV, Y0, (0.0, 1.0), **kw, backend="jax", save="final")
    np.testing.assert_allclose(np.asarray(c.P[-1]), np.asarray(b.P[-1]), rtol=1e-13, atol=0)


@pytest.mark.slow  # compiles a forward-mode-differentiated step per case
@pytest.mark.parametrize("perturbation", ["right", "left"])
@pytest.mark.parametrize("name", ["so3_left", "s3_right"])
def test_jax_phi_agrees_with_numpy_on_matrix_and_quaternion_points(name, perturbation):
    # SO(3) reads the new point's tangent as vee(ybar^-1 dY); S^3 (4-vector points)
    # differentiates lieflow.linearization.difference itself
    pytest.importorskip("jax")
    from lieflow import jax_runtime
    jax_runtime.setup()
    prob = PROBLEMS[name]
    kw = dict(h=0.05, action=prob.action, perturbation=perturbation)
    a = lf.linearize(prob.generator, prob.y0, (0.0, prob.t1), **kw)
    b = lf.linearize(prob.generator, prob.y0, (0.0, prob.t1), **kw, backend="jax")
    # forward-mode derivatives against the stencil's ~1e-12
    assert b.success and rel(b.Phi, a.Phi) < 1e-10
