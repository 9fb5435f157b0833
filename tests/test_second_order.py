"""Second-order systems on TG = G x| g: the generator, orders, conservation, bad input.

References are SciPy DOP853 at rtol = atol = 1e-13 on the embedded first-order system
(``g`` as n*n numbers and ``w``), via :func:`lieflow.second_order.solve_embedded`,
itself checked against published values.
"""

import numpy as np
import pytest

import lieflow as lf
from lieflow.examples import free_rigid_body as frb
from lieflow.examples import heavy_top, pendulum2, rigid_body
from lieflow.methods import METHODS
from lieflow.second_order import (SecondOrderSolution, TangentBundle, solve_embedded,
                                  solve_second_order)

import convergence
from convergence import allowance, assert_order, log_slope

SO3, SE3 = lf.SO3, lf.SE3
#: Ralston's third-order tableau: not shipped, so it stands for "any lf.RKMK(tableau)".
RALSTON3 = lf.RKMK(lf.ButcherTableau(a=[[0, 0, 0], [1 / 2, 0, 0], [0, 3 / 4, 0]],
                                     b=[2 / 9, 1 / 3, 4 / 9], c=[0, 1 / 2, 3 / 4], order=3,
                                     name="ralston3"))
#: Every registered method, and one tableau that is not registered.
TOP_METHODS = sorted(METHODS) + [RALSTON3]
#: One method per family and order (tests/test_aircraft.py's order test runs over these).
ORDER_METHODS = ["lie_euler", "rkmk4", "rkmk4_opt", "rkmk6", RALSTON3, "cg3", "cf4", "rk4"]


def method_id(method):
    return method if isinstance(method, str) else method.name


def order_of(method):
    return METHODS[method].order if isinstance(method, str) else method.order


def state_error(sol, ref):
    """Distance of the final ``(g, w)`` from the reference's, in the embedding."""
    return np.linalg.norm(np.concatenate([(sol.g[-1] - ref.g[-1]).ravel(), sol.w[-1] - ref.w[-1]]))


def observed_order(run, ref, ns, floor=1e-11, ceiling=np.inf):
    """(order, errors) fitted over all of ``ns``; ``run(n)`` -> solution.

    Every error must lie in ``(floor, ceiling)``: above the reference's accuracy, and in
    the asymptotic range.
    """
    def error(n):
        sol = run(n)
        assert sol.success, sol.message
        return state_error(sol, ref)

    return convergence.observed_order(error, ns, (floor, ceiling), fit=len(ns))


# --- the generator is the product rule (ERRATA 10) ----------------------------------


@pytest.mark.parametrize("formulation", ["semidirect", "direct"])
@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("G", [SO3, SE3], ids=["SO3", "SE3"])
def test_generator_reproduces_the_second_order_ode(G, side, formulation):
    """d/dt pack(g(t), w(t)) along g' = g hat(w) (or hat(w) g), w' = a equals the action's
    velocity for the generator (w, a): the bundle ODE *is* the second-order ODE."""
    rng = np.random.default_rng(7)
    g, w, a = G.exp(rng.normal(size=G.dim)), rng.normal(size=G.dim), rng.normal(size=G.dim)
    bundle = TangentBundle(G, side, formulation)
    y = bundle.pack(g, w)
    g_dot = g @ G.hat(w) if side == "left" else G.hat(w) @ g
    eps = 1e-6  # central differences: error ~eps^2, round-off ~1e-16/eps
    fd = (bundle.pack(g + eps * g_dot, w + eps * a) - bundle.pack(g - eps * g_dot, w - eps * a)) / (2 * eps)
    xi = bundle.generator(lambda t, g_, w_: a)(0.0, y)
    np.testing.assert_allclose(xi, np.concatenate([w, a]), atol=1e-14)
    np.testing.assert_allclose(bundle.action.velocity(xi, y), fd, atol=1e-8)
    g2, w2 = bundle.unpack(y)
    np.testing.assert_allclose(g2, g, atol=1e-15)
    np.testing.assert_allclose(w2, w, atol=1e-13)


# --- references -------------------------------------------------------------------


TOP_T1 = 0.1
#: the fast top over [0, 0.1] and, for the methods whose allowance says ``long``, over
#: [0, 0.4] (the published interval)
TOP_LONG_T1 = 4 * TOP_T1


@pytest.fixture(scope="module")
def top_references():
    return {t1: heavy_top.reference_solution(t1) for t1 in (TOP_T1, TOP_LONG_T1)}


def test_embedded_reference_matches_the_published_heavy_top():
    ref = heavy_top.reference_solution()
    # the published R(0.4) has 12 decimals, omega(0.4) 9 significant digits
    np.testing.assert_allclose(ref.g[-1], heavy_top.R_REF, atol=2e-12)
    np.testing.assert_allclose(ref.w[-1], heavy_top.W_REF, rtol=0, atol=1e-9)
    assert ref.formulation == "embedded" and ref.method == "scipy:DOP853"


# --- order of every method --------------------------------------------------------

#: The fit's window on the top: above 1e-11 the DOP853 reference (1.5e-12 at t = 0.4,
#: 4e-13 at 0.1, measured as the finest errors' floor) moves a slope by < 0.05; below
#: 0.1 every method is in its asymptotic range at the step counts below (measured
#: successive slopes within 0.05 of the order, both formulations).
TOP_WINDOW = (1e-11, 0.1)
#: Step counts by stated order over [0, 0.1], and over [0, 0.4] for the methods whose
#: allowance says ``long``: there rkmk87 shows 9 at the steps of rkmk45 and reaches the
#: reference's floor within three halvings, so two points.
TOP_NS = {1: (256, 512, 1024, 2048), 2: (32, 64, 128, 256), 3: (16, 32, 64, 128),
          4: (32, 64, 128, 256), 6: (8, 16, 32, 64)}
TOP_LONG_NS = {5: (32, 64, 128), 8: (32, 64)}
#: cases over a second each (measured, 2 cores): in the full run only
SLOW_ON_THE_TOP = ("rkmk45", "rkmk87", "rkmk4", "rkmk_rk38", "cf43", "rkmk6", "rkmk23")
SLOW_ON_SE3 = ("rkmk45", "rkmk87")


def order_cases(methods, formulations, slow=()):
    """One param per (method, formulation), marked ``slow`` for the methods in ``slow``."""
    return [pytest.param(m, f, id=f"{method_id(m)}-{f}",
                         marks=[pytest.mark.slow] if method_id(m) in slow else [])
            for m in methods for f in formulations]


@pytest.mark.parametrize("method, formulation", order_cases(
    TOP_METHODS, ["semidirect", "direct"], slow=SLOW_ON_THE_TOP))
def test_order_on_the_heavy_top(method, formulation, top_references):
    p, allow = order_of(method), allowance(method_id(method))
    t1, ns = (TOP_LONG_T1, TOP_LONG_NS[p]) if allow.long else (TOP_T1, TOP_NS[p])
    slope, errors = observed_order(lambda n: heavy_top.run(method, t1 / n, t1, formulation),
                                   top_references[t1], ns, *TOP_WINDOW)
    assert_order(slope, p, f"{method_id(method)} ({formulation}) on the top", errors, allow)


def spatial_accel(t, g, w):
    """A curved, time-dependent field on SE(3) for ``g' = hat(w) g`` (spatial velocity)."""
    return np.array([np.sin(t) + g[0, 1], -0.3 * w[0] * w[4], 0.2 * g[2, 3],
                     0.5 * np.cos(2 * t) * w[1], -0.4 * g[1, 2] + 0.1 * w[5], 0.3 * w[3] * w[2]])


#: The fit's window on SE(3): the reference's floor is 1.2e-13 at t = 4 (rkmk87's finest
#: error), so 1e-12 moves a slope by < 0.05; below 0.1 the step counts below are
#: asymptotic (successive slopes within 0.05 of the order, lie_euler's within 0.02).
SPATIAL_WINDOW = (1e-12, 0.1)
#: Step counts by stated order over [0, 1], and over [0, 4] for ``long``.
SPATIAL_NS = {1: (32, 64, 128, 256), 2: (8, 16, 32, 64), 3: (4, 8, 16, 32),
              4: (8, 16, 32, 64), 6: (2, 4, 8, 16)}
SPATIAL_LONG_NS = {5: (16, 32, 64), 8: (8, 16, 32)}


@pytest.mark.parametrize("method, formulation", order_cases(
    sorted(METHODS), ["semidirect"], slow=SLOW_ON_SE3))
def test_order_with_spatial_velocity(method, formulation):
    p, allow = order_of(method), allowance(method)
    t1, ns = (4.0, SPATIAL_LONG_NS[p]) if allow.long else (1.0, SPATIAL_NS[p])
    g0, w0 = SE3.exp(np.array([0.2, -0.1, 0.4, 0.5, 0.3, -0.2])), np.array([1.0, 0.5, -0.3, 0.4, -0.6, 0.8])
    ref = solve_embedded(spatial_accel, g0, w0, (0.0, t1), SE3, side="right")
    slope, errors = observed_order(
        lambda n: solve_second_order(spatial_accel, g0, w0, (0.0, t1), h=t1 / n, group=SE3,
                                     method=method, side="right", formulation=formulation),
        ref, ns, *SPATIAL_WINDOW)
    assert_order(slope, p, f"{method} on SE(3), spatial velocity", errors, allow)


def test_rk4_on_the_direct_product_is_classical_rk4():
    """``rk4`` with formulation="direct" is textbook RK4 on (R as 9 numbers, omega)."""
    h, z = 1e-3, np.concatenate([heavy_top.R0.ravel(), heavy_top.W0])

    def f(z):
        R, w = z[:9].reshape(3, 3), z[9:]
        return np.concatenate([(R @ SO3.hat(w)).ravel(), heavy_top.accel(0.0, R, w)])

    for _ in range(20):
        k1 = f(z)
        k2 = f(z + h / 2 * k1)
        k3 = f(z + h / 2 * k2)
        k4 = f(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    sol = heavy_top.run("rk4", h, 20 * h, "direct")
    np.testing.assert_allclose(sol.g[-1], z[:9].reshape(3, 3), atol=1e-13)  # round-off of 20 steps
    np.testing.assert_allclose(sol.w[-1], z[9:], atol=1e-11)  # |omega| = 100


def test_adaptive_steps_and_t_eval_pass_through():
    sol = solve_second_order(heavy_top.accel, heavy_top.R0, heavy_top.W0, (0.0, heavy_top.T1),
                             group=SO3, method="rkmk87", rtol=1e-10, atol=1e-10, t_eval=[0.1, 0.2, 0.4])
    assert sol.success and sol.t.tolist() == [0.1, 0.2, 0.4] and sol.g.shape == (3, 3, 3)
    # tolerance 1e-10 per step; the published values carry 12 and 9 digits
    np.testing.assert_allclose(sol.g[-1], heavy_top.R_REF, atol=1e-9)
    np.testing.assert_allclose(sol.w[-1], heavy_top.W_REF, atol=5e-9)
    with pytest.raises(TypeError, match="unexpected options \\['vectorized'\\]"):
        solve_second_order(spin_down, np.eye(3), np.zeros(3), (0, 1), group=SO3, vectorized=True)


# --- conservation -----------------------------------------------------------------


@pytest.mark.parametrize("formulation", ["semidirect", "direct"])
@pytest.mark.parametrize("method", ["rkmk4", "rkmk4_opt", "cf4", "cg3"])
def test_free_body_energy_error_at_the_method_order(method, formulation):
    """max |H - H0| over [0, 10] falls at the method's order. On the direct product omega
    is advanced by the classical tableau (omega' does not depend on R), so exactly at it;
    on G x| g the coupled update can do better (rkmk4_opt and cf4 measure 5 here)."""
    dH = [np.max(np.abs(frb.invariants(frb.run(method, h, 10.0, formulation))["H"] - frb.H_EXACT))
          for h in (0.05, 0.025)]
    slope, p = log_slope([0.05, 0.025], dH), METHODS[method].order
    assert slope > p - 0.3, dH
    if formulation == "direct":
        assert slope < p + 0.3, dH


def test_free_body_matches_the_exact_solution():
    sol = frb.run("rkmk6", 0.05, 10.0)
    # rkmk6 at h = 0.05: global error ~1e-10; the elliptic solution is exact to ~1e-15
    np.testing.assert_allclose(frb.INERTIA * sol.w[-1], frb.exact_momentum(10.0), atol=1e-9)
    np.testing.assert_allclose(frb.exact_momentum(10.0), rigid_body.M_AT_10, atol=2e-15)


@pytest.mark.slow
def test_rotation_stays_on_so3_for_1e5_steps():
    sol = frb.run("lie_euler", 1e-3, 100.0, "direct")
    assert len(sol.t) == 100_001
    # intrinsic: each step multiplies by an SO(3) exponential; round-off grows ~sqrt(steps) eps
    assert frb.orthogonality(sol) <= 1e-12


@pytest.mark.slow
def test_heavy_top_invariants_converge():
    """H, L_z and I3 omega3 (REFERENCES 7.2 values) are kept to the method's accuracy."""
    inv = heavy_top.invariants(heavy_top.run("rkmk6", 2e-3, heavy_top.T1))
    np.testing.assert_allclose(inv["H"], heavy_top.H_EXACT, rtol=1e-11)
    np.testing.assert_allclose(inv["L_z"], heavy_top.LZ_EXACT, rtol=1e-9)
    np.testing.assert_allclose(inv["I3 omega3"], heavy_top.SPIN_EXACT, rtol=1e-12)


@pytest.mark.slow
def test_pendulum_period_against_the_elliptic_integral():
    sol = pendulum2.run("rkmk6", 0.02, 12.0)
    # K(m) with m = sin^2(theta0/2); passing the modulus k instead is off by 3%
    assert abs(pendulum2.period(sol) - pendulum2.exact_period()) < 1e-9
    E = pendulum2.energy(sol)
    assert np.max(np.abs(E - E[0])) < 1e-8


# --- results and bad input --------------------------------------------------------


def spin_down(t, g, w):
    return -0.5 * w


def test_solution_fields_are_time_first():
    sol = solve_second_order(spin_down, np.eye(3), [0.0, 0.0, 1.0], (0.0, 1.0), h=0.1, group=SO3)
    assert isinstance(sol, SecondOrderSolution) and sol.success and sol.status == 0
    assert sol.t.shape == (11,) and sol.g.shape == (11, 3, 3) and sol.w.shape == (11, 3)
    # the default is the direct product SO(3) x R^3, stored as diag(R, [[I, w], [0, 1]])
    assert sol.y.shape == (11, 7, 7) and sol.nfev == 40 and sol.formulation == "direct"
    # w' = -w/2 about a fixed axis: w = e^{-t/2} e3, angle 2 (1 - e^{-t/2}); rkmk4 error ~h^4
    np.testing.assert_allclose(sol.w[-1], [0, 0, np.exp(-0.5)], atol=1e-6)
    np.testing.assert_allclose(sol.g[-1], SO3.exp(np.array([0, 0, 2 * (1 - np.exp(-0.5))])), atol=1e-6)
    assert "SecondOrderSolution(direct" in repr(sol)
    semidirect = solve_second_order(spin_down, np.eye(3), [0.0, 0.0, 1.0], (0.0, 1.0), h=0.1,
                                    group=SO3, formulation="semidirect")
    assert semidirect.y.shape == (11, 6, 6) and "SecondOrderSolution(semidirect" in repr(semidirect)


def test_zero_span_and_backward():
    sol = solve_second_order(spin_down, np.eye(3), [0, 0, 1.0], (1.0, 1.0), h=0.1, group=SO3)
    assert sol.success and sol.g.shape == (1, 3, 3)
    fwd = solve_second_order(spin_down, np.eye(3), [0, 0.3, 1.0], (0.0, 1.0), h=0.01, group=SO3)
    back = solve_second_order(spin_down, fwd.g[-1], fwd.w[-1], (1.0, 0.0), h=0.01, group=SO3)
    np.testing.assert_allclose(back.w[-1], [0, 0.3, 1.0], atol=1e-9)  # O(h^4) both ways


@pytest.mark.parametrize("g0,w0,match", [
    (np.eye(4), np.zeros(3), r"g0 must be a SO\(3\) element of shape \(3, 3\)"),
    (np.eye(3), np.zeros(4), r"w0 must be a SO\(3\) algebra vector of shape \(3,\)"),
    (np.eye(3), np.zeros((3, 1, 1)), "w0 must be"),
    (np.full((3, 3), np.nan), np.zeros(3), "NaN or inf"),
    (np.eye(3), [0, np.inf, 0], "NaN or inf"),
])
def test_bad_initial_state(g0, w0, match):
    with pytest.raises(ValueError, match=match):
        solve_second_order(spin_down, g0, w0, (0, 1), h=0.1, group=SO3)


def test_g0_off_the_group_names_the_defect():
    R = np.eye(3)
    R[0, 0] = 1.05
    with pytest.raises(ValueError, match=r"not an element of SO\(3\): \|\|R\^T R - I\|\| = 0\.1"):
        solve_second_order(spin_down, R, np.zeros(3), (0, 1), h=0.1, group=SO3)
    assert solve_second_order(spin_down, R, np.zeros(3), (0, 1), h=0.1, group=SO3, check=False).success


@pytest.mark.parametrize("kwargs,error,match", [
    ({"group": None}, ValueError, "configuration group"),
    ({"group": "SO3"}, TypeError, "LieGroup"),
    ({"side": "up"}, ValueError, "side"),
    ({"formulation": "polar"}, ValueError, "formulation"),
    ({"h": -0.1}, ValueError, "step h"),
    ({"h": np.nan}, ValueError, "step h"),
    ({"h": None}, ValueError, "step size h"),
    ({"method": "rkmk5"}, ValueError, "unknown method"),
    ({"t_span": (0, np.inf)}, ValueError, "t_span"),
])
def test_bad_arguments(kwargs, error, match):
    args = dict(accel=spin_down, g0=np.eye(3), w0=np.zeros(3), t_span=(0, 1), h=0.1, group=SO3)
    with pytest.raises(error, match=match):
        solve_second_order(**{**args, **kwargs})
    with pytest.raises(TypeError, match="accel must be callable"):
        solve_second_order(None, np.eye(3), np.zeros(3), (0, 1), h=0.1, group=SO3)


def nan_after(t_bad):
    def accel(t, g, w):
        return np.full(3, np.nan) if t >= t_bad else -w
    return accel


@pytest.mark.parametrize("formulation", ["semidirect", "direct"])
def test_nan_accel_stops_with_time_and_keeps_steps(formulation):
    sol = solve_second_order(nan_after(0.55), np.eye(3), [0, 0, 1.0], (0, 1), h=0.1, group=SO3,
                             formulation=formulation)
    assert not sol.success and sol.status == -1
    assert "accel returned NaN or inf at t = 0.55" in sol.message  # rkmk4 stage at 0.5 + 0.05
    assert len(sol.t) == 6 and sol.g.shape == (6, 3, 3) and sol.w.shape == (6, 3)
    np.testing.assert_allclose(sol.w[-1], [0, 0, np.exp(-0.5)], atol=1e-6)


def test_raising_accel_stops_with_time():
    def accel(t, g, w):
        if t > 0.31:
            raise ZeroDivisionError("boom")
        return -w

    sol = solve_second_order(accel, np.eye(3), [0, 0, 1.0], (0, 1), h=0.1, group=SO3, method="lie_euler")
    assert not sol.success and "accel raised ZeroDivisionError: boom at t = 0.4" in sol.message
    assert len(sol.t) == 5 and sol.t[-1] == pytest.approx(0.4)


def test_accel_of_the_wrong_shape():
    # its first call: a mistake in accel, raised with how lieflow calls it
    with pytest.raises(ValueError, match=r"accel returned shape \(6,\).*accel\(t, g, w\)"):
        solve_second_order(lambda t, g, w: np.zeros(6), np.eye(3), np.zeros(3), (0, 1), h=0.1,
                           group=SO3)
    # later: the solve ends with success=False and the steps before
    sol = solve_second_order(lambda t, g, w: np.zeros(6 if t > 0.5 else 3), np.eye(3),
                             np.zeros(3), (0, 1), h=0.1, group=SO3)
    assert not sol.success and "accel returned shape (6,)" in sol.message and "(3,)" in sol.message


def test_state_overflow_stops_cleanly():
    """A finite accel whose state overflows (|h w|^2 > 1e308 in the second step's exp)."""
    with np.errstate(all="ignore"):
        sol = solve_second_order(lambda t, g, w: np.full(3, 1e306), np.eye(3), np.zeros(3), (0, 1),
                                 h=0.1, group=SO3, method="lie_euler")
    assert not sol.success and sol.message.startswith("step failed: the state became NaN or inf")
    assert "from t = 0.1 to 0.2" in sol.message
    assert len(sol.t) == 2 and np.isfinite(sol.g).all() and np.isfinite(sol.w).all()


# --- examples run -----------------------------------------------------------------


@pytest.mark.parametrize("module,argv", [
    (pendulum2, ["--method", "rkmk4", "--h", "0.05", "--t1", "6"]),
    (heavy_top, ["--method", "rkmk4_opt", "--h", "0.004"]),
    (frb, ["--method", "cf4", "--t1", "20", "--h", "0.2"]),
])
@pytest.mark.slow
def test_example_main_prints_and_plots(module, argv, tmp_path, capsys):
    png = tmp_path / "out.png"
    module.main(argv + ["--plot", str(png)])
    out = capsys.readouterr().out
    assert "wrote" in out and png.stat().st_size > 10_000


@pytest.mark.parametrize("backend", ["numpy", "jax"])
def test_args_reach_accel(backend):
    # a pendulum whose gravity is a parameter: the same solve as the gravity written in
    if backend == "jax":
        pytest.importorskip("jax")
        from lieflow import jax_runtime
        jax_runtime.setup()

    def accel(t, R, w, g):
        return g * R[..., 1, 0][None]

    def fixed(t, R, w):
        return -9.81 * R[..., 1, 0][None]

    kw = dict(h=0.01, group=lf.SO2, method="rkmk4", backend=backend)
    R0 = lf.SO2.exp(np.array([1.0]))
    with_args = lf.solve_second_order(accel, R0, np.zeros(1), (0.0, 1.0), args=-9.81, **kw)
    written = lf.solve_second_order(fixed, R0, np.zeros(1), (0.0, 1.0), **kw)
    np.testing.assert_array_equal(np.asarray(with_args.g), np.asarray(written.g))


# -- what a new user gets wrong (a review as one) ---------------------------------------------

def test_an_ensemble_accel_in_the_wrong_layout_is_refused():
    # (dim, N) has the size of (N, dim): reshaped, it scrambled the trajectories silently
    g0s = np.stack([np.eye(3)] * 5)
    w0s = np.random.default_rng(0).normal(size=(5, 3))
    with pytest.raises(ValueError, match=r"accel returned shape \(3, 5\).*velocity w of shape \(5, 3\)"):
        lf.solve_second_order_ensemble(lambda t, g, w: np.stack([-w[..., 0], -w[..., 1], -w[..., 2]]),
                                       g0s, w0s, (0, 1), h=0.1, group=lf.SO3)
    ok = lf.solve_second_order_ensemble(lambda t, g, w: -w, g0s, w0s, (0, 1), h=0.1, group=lf.SO3)
    one = lf.solve_second_order(lambda t, g, w: -w, g0s[2], w0s[2], (0, 1), h=0.1, group=lf.SO3)
    np.testing.assert_array_equal(ok.w[:, 2], one.w)


def test_the_ensemble_passes_on_every_option_of_solve_ensemble(tmp_path):
    from lieflow.reducers import Moments
    g0s = np.stack([lf.SO3.exp(np.array([0.1 * k, 0.2, -0.1])) for k in range(6)])
    w0s = np.random.default_rng(1).normal(size=(6, 3))

    def accel(t, g, w):
        return -0.1 * w + 0.01 * g[..., 0, :]

    kw = dict(h=0.1, group=lf.SO3)
    base = lf.solve_second_order_ensemble(accel, g0s, w0s, (0, 1), **kw)
    for opts in ({"workers": 1}, {"chunk_size": 2}, {"store": str(tmp_path)}, {"progress": False}):
        other = lf.solve_second_order_ensemble(accel, g0s, w0s, (0, 1), **kw, **opts)
        np.testing.assert_array_equal(other.g, base.g)  # bit for bit: chunks change nothing
        np.testing.assert_array_equal(other.w, base.w)
    # a reducer sees the states on TG; the bundle unpacks them
    bundle = lf.TangentBundle(lf.SO3, "left", lf.second_order.DEFAULT_FORMULATION)
    red = lf.solve_second_order_ensemble(
        accel, g0s, w0s, (0, 1), **kw, chunk_size=4,
        reduce=Moments(lambda t, y: bundle.unpack(y[-1])[1]))
    assert red.g is None and red.w is None
    np.testing.assert_allclose(red.reduced["mean"], base.w[-1].mean(axis=0), rtol=1e-14)


def test_failures_name_accel_and_events_on_both_backends():
    def accel(t, g, w):
        return -w * (np.nan if t >= 0.55 else 1.0)

    sol = lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), h=0.1, group=lf.SO3)
    assert not sol.success and sol.message.startswith("step failed: accel returned NaN")
    # a mistake at the first call names accel's own arguments, not the packed state on TG
    with pytest.raises(TypeError, match=r"configuration g of shape \(3, 3\) and the velocity w"):
        lf.solve_second_order(lambda t, g: g, np.eye(3), np.ones(3), (0, 1), h=0.1, group=lf.SO3)
    jax = pytest.importorskip("jax")
    from lieflow import jax_runtime
    jax_runtime.setup()
    jnp = jax.numpy
    sol_jax = lf.solve_second_order(lambda t, g, w: -w * jnp.where(t >= 0.55, jnp.nan, 1.0),
                                    np.eye(3), np.ones(3), (0, 1), h=0.1, group=lf.SO3,
                                    backend="jax")
    assert sol_jax.message == sol.message and len(sol_jax.t) == len(sol.t) == 6
    with pytest.raises(ValueError, match=r"accel returned shape \(3, 1\)"):
        lf.solve_second_order(lambda t, g, w: -w[:, None], np.eye(3), np.ones(3), (0, 1), h=0.1,
                              group=lf.SO3, backend="jax")


def test_an_event_that_fails_mid_run_ends_the_solve_and_a_wrong_one_is_named():
    def accel(t, g, w):
        return -w

    def late(t, g, w):
        if t > 0.5:
            raise RuntimeError("boom")
        return w[0] - 5.0

    kw = dict(h=0.1, group=lf.SO3)
    sol = lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), events=late, **kw)
    assert not sol.success and sol.status == -1 and len(sol.t) == 6
    assert "event 0 (late) raised RuntimeError: boom at t = 0.6" in sol.message
    with pytest.raises(TypeError, match=r"event\(t, g, w\) -> float"):
        lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), events=lambda t, y: 1.0, **kw)
    with pytest.raises(ValueError, match=r"returned shape \(3,\), not one number"):
        lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), events=lambda t, g, w: w, **kw)
    with pytest.raises(TypeError, match=r"event\(t, g, w\) -> float; got 3"):
        lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), events=[3], **kw)
