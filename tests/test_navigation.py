"""lieflow.navigation: the strapdown generator, its interpolations, the exact ZOH step.

References: ``scipy.linalg.expm`` of the 5 x 5 factorisation of the exact flow, mpmath
for the new coefficient, SciPy DOP853 at rtol = atol = 1e-13 on the embedded system
``(R, v, p)`` (15 numbers) for the orders of the methods.
"""

from __future__ import annotations

import mpmath as mp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import lieflow as lf
from lieflow import navigation as nav

from convergence import allowance, assert_order, observed_order

G = np.array(nav.GRAVITY)
RNG = np.random.default_rng(13)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# --- the exact zero-order-hold step ------------------------------------------------------

def test_N_squared_against_mpmath_on_both_sides_of_the_switch():
    c = nav.N_SQUARED
    theta = np.concatenate([np.logspace(-12, np.log10(0.999 * c.switch), 300),
                            c.switch * (1 + np.arange(-4, 5) * 2.0**-25),
                            np.linspace(1.001 * c.switch, 3.2, 300)])
    worst = 0.0
    for t in theta:
        t2 = float(t) * float(t)
        with mp.workdps(60 + int(5 * max(0.0, -np.log10(t)))):
            s = mp.sqrt(mp.mpf(t2))  # the exact angle of the double t2
            ref = (mp.cos(s) - 1 + s**2 / 2) / s**4
            worst = max(worst, float(abs((mp.mpf(float(c(t2))) - ref) / ref)))
    # the same bound as the library's other coefficients (tests/test_coefficients.py):
    # measured 4e-16 at most here, the closed form's cancellation just above the switch
    assert worst < 1e-15, worst
    # the scalar path (math) agrees with the array path (numpy)
    t2 = theta**2
    assert np.allclose([c(float(x)) for x in t2], c(t2), rtol=4e-16, atol=0)


#: Hostile rotation angles |w dt| (ARCHITECTURE.md's list) on a few axes.
ANGLES = [0.0, 1e-12, 1e-8, 1e-4, 0.1, 1.0, 2.0, 2.1, np.pi - 1e-9, np.pi, 4.0]


def factorised_flow(y, w, a, dt, g):
    """``expm(G dt) y expm((U + E) dt)``: the exact flow of constant inputs (module
    docstring of lieflow.navigation), by SciPy's matrix exponential."""
    Gm = np.zeros((5, 5))
    Gm[:3, 3], Gm[3, 4] = g, -1.0
    E = np.zeros((5, 5))
    E[3, 4] = 1.0
    U = lf.SE23.hat(np.concatenate([a, np.zeros(3), w]))
    return expm(Gm * dt) @ y @ expm((U + E) * dt)


@pytest.mark.parametrize("angle", ANGLES)
def test_zoh_step_is_the_factorised_exact_flow(angle):
    dt = 0.5
    axes = [unit([1, 2, 3]), unit([-0.3, 0.1, 1.0]), np.array([1.0, 0, 0])]
    y0 = lf.SE23.exp(np.array([0.3, -1.0, 2.0, 5.0, -3.0, 1.0, 0.4, -0.7, 0.2]))
    a = np.array([1.5, -2.0, 9.0])
    for axis in axes:
        w = angle / dt * axis
        out = nav.compose_increments(y0, nav.zoh_increments(w[None], a[None], np.array([dt])),
                                     np.array([dt]), G)[-1]
        ref = factorised_flow(y0, w, a, dt, G)
        # entries up to ~10 (g dt, v dt); expm and the closed forms are each good to a
        # few ulp of that (measured: 9.6e-15 relative to the largest entry, at worst)
        assert np.max(np.abs(out - ref)) < 2e-14 * max(1.0, np.max(np.abs(ref))), angle
        assert np.max(np.abs(out[3:] - np.eye(5)[3:])) == 0.0  # exact last rows


def test_zoh_increments_batched_equal_one_by_one_and_small_angles_series():
    n = 50
    w = RNG.normal(size=(n, 3)) * np.logspace(-10, 0.5, n)[:, None]
    a = RNG.normal(size=(n, 3)) * 5
    dt = RNG.uniform(0.001, 1.0, n)
    batch = nav.zoh_increments(w, a, dt)
    for k in range(n):
        one = nav.zoh_increments(w[k], a[k], dt[k])
        for b, o in zip(batch, one):
            np.testing.assert_allclose(b[k], o, rtol=0, atol=4e-16 * max(1, np.abs(o).max()))
    # at |w dt| -> 0 the increments tend to (I, a dt, a dt^2 / 2) with first corrections
    # (hat(phi), phi x a dt / 2, phi x a dt^2 / 6): the error after those is O(|phi|^2)
    phi = 1e-6 * unit([1, -2, 0.5])
    dR, dV, dP = nav.zoh_increments(phi, a[0], 1.0)
    assert np.max(np.abs(dV - a[0] - np.cross(phi, a[0]) / 2)) < 1e-11
    assert np.max(np.abs(dP - a[0] / 2 - np.cross(phi, a[0]) / 6)) < 1e-11


def test_prefix_products_equal_the_sequential_products():
    M = lf.SO3.exp(RNG.normal(size=(37, 3)))
    P = nav.prefix_products(M)
    run = np.eye(3)
    for k in range(len(M)):
        run = run @ M[k]
        # 37 products of rotations: a few ulp each way of association
        np.testing.assert_allclose(P[k], run, rtol=0, atol=1e-14)


# --- the generator -------------------------------------------------------------------

def linear_inputs(t):
    """Inputs linear in time (so linear interpolation of their samples is exact), with
    strong rotation: the navigation equations are then curved, time- and state-dependent."""
    t = np.asarray(t, dtype=float)[..., None]
    gyro = np.array([0.8, -0.5, 1.2]) + np.array([0.6, 0.9, -0.7]) * t
    accel = np.array([1.0, -2.0, 9.5]) + np.array([1.5, 0.5, -1.0]) * t
    return gyro, accel


Y0 = lf.SE23.exp(np.array([1.0, 0.5, -0.2, 3.0, -1.0, 2.0, 0.3, -0.4, 0.6]))
T1 = 2.0


def embedded_reference(inputs, t1=T1, y0=Y0):
    """DOP853 at rtol = atol = 1e-13 on ``(R, v, p)``: ``R' = R hat(w)``, ``v' = R a + g``,
    ``p' = v``, with the continuous inputs."""
    def rhs(t, z):
        R, v = z[:9].reshape(3, 3), z[9:12]
        w, a = inputs(t)
        return np.concatenate([(R @ lf.SO3.hat(w)).ravel(), R @ a + G, v])

    R, v, p = lf.SE23.parts(y0)
    sol = solve_ivp(rhs, (0.0, t1), np.concatenate([R.ravel(), v, p]), method="DOP853",
                    rtol=1e-13, atol=1e-13)
    z = sol.y[:, -1]
    return lf.SE23.element(z[:9].reshape(3, 3), z[9:12], z[12:])


def samples(n, inputs=linear_inputs, t1=T1, **kw):
    t = np.linspace(0.0, t1, n + 1)
    return nav.Strapdown(t, *inputs(t), **kw)


def test_generator_is_the_navigation_equations():
    imu = samples(4)
    y = Y0
    R, v, _ = lf.SE23.parts(y)
    for t in (0.0, 0.3, 0.5, 1.99, 2.0):
        w, a = linear_inputs(t)
        y_dot = lf.SE23.right_velocity(y, imu.generator(t, y))
        np.testing.assert_allclose(y_dot[:3, :3], R @ lf.SO3.hat(w), atol=1e-14)
        np.testing.assert_allclose(y_dot[:3, 3], R @ a + G, atol=1e-14)
        np.testing.assert_allclose(y_dot[:3, 4], v, atol=1e-14)
        assert np.all(y_dot[3:] == 0)
    # the noisy form: zeros give the generator, w shifts the inputs
    w6 = np.array([0.01, -0.02, 0.03, 0.1, -0.2, 0.3])
    np.testing.assert_array_equal(imu.noisy_generator(0.7, y, np.zeros(6)), imu.generator(0.7, y))
    shifted = nav.Strapdown(imu.t, imu.gyro + w6[:3], imu.accel + w6[3:])
    np.testing.assert_allclose(imu.noisy_generator(0.7, y, w6), shifted.generator(0.7, y),
                               rtol=0, atol=1e-14)
    # batched points (the NumPy ensemble's call)
    ys = np.stack([Y0, lf.SE23.identity()])
    np.testing.assert_allclose(imu.generator(0.7, ys)[1], imu.generator(0.7, np.eye(5)), atol=0)


def test_biases_are_subtracted():
    t = np.linspace(0, 1, 11)
    gyro, accel = linear_inputs(t)
    bg, ba = np.array([0.01, 0.02, -0.03]), np.array([0.1, -0.2, 0.05])
    biased = nav.Strapdown(t, gyro + bg, accel + ba, gyro_bias=bg, accel_bias=ba)
    clean = nav.Strapdown(t, gyro, accel)
    np.testing.assert_allclose(biased.gyro, clean.gyro, rtol=0, atol=1e-15)
    np.testing.assert_allclose(biased.accel, clean.accel, rtol=0, atol=1e-14)


def test_global_generator_equals_the_per_interval_solve():
    """Linear interpolation is continuous: one lf.solve over the span on the sample grid
    (substeps 3) takes the very steps of dead_reckon."""
    imu = samples(10)
    track = imu.dead_reckon(Y0, "rkmk4", substeps=3)
    sol = lf.solve(imu.generator, Y0, (0.0, T1), h=T1 / 30, method="rkmk4", action=imu.action)
    assert sol.success
    # equal up to the round-off of the local against the global time in each stage
    # (measured 1.1e-14 on entries ~10)
    np.testing.assert_allclose(sol.y[::3], track.y, rtol=0, atol=1e-13)
    # and an adaptive method through the same generator reaches the reference
    sol = lf.solve(imu.generator, Y0, (0.0, T1), method="rkmk45", rtol=1e-10, atol=1e-10,
                   action=imu.action)
    # tolerances 1e-10 per step; measured 2e-10 after the span
    assert np.max(np.abs(sol.y[-1] - embedded_reference(linear_inputs))) < 1e-8


# --- orders -----------------------------------------------------------------------

#: Fixed-step methods for the right action, with their orders.
ORDER_METHODS = {"lie_euler": 1, "cg3": 3, "rkmk4": 4, "rkmk4_opt": 4, "cf4": 4, "rkmk6": 6}


@pytest.mark.parametrize("method", ORDER_METHODS)
def test_order_in_the_sample_interval_with_linear_inputs(method):
    """Inputs linear in time: linear interpolation is exact, so with one step per sample
    interval each method's error falls at its order in the sample interval."""
    ref = embedded_reference(linear_inputs)

    def error(n):
        return float(np.max(np.abs(samples(n).dead_reckon(Y0, method).y[-1] - ref)))

    # window: above DOP853's accuracy at 1e-13 (entries ~10), below the pre-asymptotic
    # range at the coarsest sampling
    slope, errors = observed_order(error, [4, 8, 16, 32, 64, 128, 256, 512, 1024], (1e-10, 1.0))
    assert_order(slope, ORDER_METHODS[method], method, errors, allowance(method))


@pytest.mark.parametrize("method", ORDER_METHODS)
def test_zoh_inputs_agree_with_the_exact_step_to_the_method_order(method):
    """Held inputs: the exact ZOH step is the flow of each interval's (state-dependent,
    time-independent) generator, so RKMK approaches it at its order in the substep."""
    t = np.linspace(0.0, 2.0, 5)
    imu = nav.Strapdown(t, *linear_inputs(t))
    exact = imu.exact_zoh(Y0).y

    def error(m):
        return float(np.max(np.abs(imu.dead_reckon(Y0, method, m, "zoh").y - exact)))

    slope, errors = observed_order(error, [1, 2, 4, 8, 16, 32, 64, 128, 256, 512], (1e-11, 1.0))
    assert_order(slope, ORDER_METHODS[method], method, errors, allowance(method))


def test_linear_interpolation_is_second_order_and_zoh_first_on_smooth_inputs():
    """Smooth (non-polynomial) inputs: rkmk4 on linearly interpolated samples is limited
    by the interpolation, O(dt^2); the exact ZOH step by the hold, O(dt)."""
    def inputs(t):
        t = np.asarray(t, dtype=float)[..., None]
        gyro = np.array([0.5, -0.3, 0.8]) * np.sin(np.array([1.3, 2.1, 0.7]) * t + 0.2)
        accel = np.array([1.0, 0.5, 9.8]) + np.array([2.0, -1.5, 1.0]) * np.cos(1.7 * t)
        return gyro, accel

    ref = embedded_reference(inputs)
    ns = [20, 40, 80, 160]
    linear = [np.max(np.abs(samples(n, inputs).dead_reckon(Y0).y[-1] - ref)) for n in ns]
    zoh = [np.max(np.abs(samples(n, inputs).exact_zoh(Y0).y[-1] - ref)) for n in ns]
    slope_linear, slope_zoh = (-np.polyfit(np.log(ns), np.log(e), 1)[0] for e in (linear, zoh))
    assert_order(slope_linear, 2, "rkmk4 on linear interpolation", linear)
    assert_order(slope_zoh, 1, "exact zoh", zoh)


# --- the backends ----------------------------------------------------------------------

@pytest.mark.parametrize("interpolation", nav.INTERPOLATIONS)
@pytest.mark.parametrize("method", ["rkmk4", "cf4", "rkmk45"])
def test_numpy_and_jax_agree_to_round_off(method, interpolation):
    jax = pytest.importorskip("jax")
    lf.jax_runtime.setup()
    imu = samples(25)
    a = imu.dead_reckon(Y0, method, 2, interpolation)
    b = imu.dead_reckon(Y0, method, 2, interpolation, backend="jax")
    assert isinstance(b.y, jax.Array) and b.y.shape == (26, 5, 5)
    # 50 steps of entries ~10: round-off, and nothing like the method's error (1e-7)
    np.testing.assert_allclose(np.asarray(b.y), a.y, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(np.asarray(b.t), a.t)
    if method == "rkmk4":
        e = imu.exact_zoh(Y0)
        np.testing.assert_allclose(np.asarray(imu.exact_zoh(Y0, backend="jax").y), e.y,
                                   rtol=0, atol=1e-13)
        # the global generator is traceable: the compiled lf.solve takes it
        sol = lf.solve(imu.generator, Y0, (0.0, T1), h=T1 / 25, action=imu.action,
                       backend="jax")
        np.testing.assert_allclose(np.asarray(sol.y), imu.dead_reckon(Y0).y, rtol=0, atol=1e-13)


def test_se23_block_products_under_jax_equal_numpy():
    pytest.importorskip("jax")
    lf.jax_runtime.setup()
    jnp = lf.jax_runtime.load().numpy
    a = lf.SE23.exp(RNG.normal(size=(4, 9)))
    b = lf.SE23.exp(RNG.normal(size=(4, 9)))
    u = RNG.normal(size=(4, 9))
    np.testing.assert_allclose(np.asarray(lf.SE23.compose(jnp.asarray(a), jnp.asarray(b))), a @ b,
                               rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(lf.SE23.right_exp(jnp.asarray(a), jnp.asarray(u))),
                               a @ lf.SE23.exp(u), rtol=0, atol=1e-14)


def test_se23_compiled_kernels_differentiate_like_finite_differences():
    # forward mode goes through the custom derivative of the shared angle coefficients
    # (their closed-form slopes in t^2), on both sides of every series switch
    jax = pytest.importorskip("jax")
    lf.jax_runtime.setup()
    jnp = lf.jax_runtime.load().numpy
    g = jnp.asarray(lf.SE23.exp(RNG.normal(size=9)))
    y, dx = jnp.asarray(RNG.normal(size=9)), jnp.asarray(RNG.normal(size=9))
    kernels = (lambda x: lf.SE23.dexpinv(x, y, "left"), lambda x: lf.SE23.dexpinv(x, y, "right"),
               lambda x: lf.SE23.right_exp(g, x), lambda x: lf.SE23.dexp(x, y, "left"))
    for angle in (1e-6, 0.05, 0.5, 1.5, 2.4, 3.0):
        x = jnp.asarray(RNG.normal(size=9))
        x = x.at[6:].set(angle * x[6:] / jnp.linalg.norm(x[6:]))
        for f in kernels:
            tangent = jax.jvp(f, (x,), (dx,))[1]
            e = 1e-6
            central = (f(x + e * dx) - f(x - e * dx)) / (2 * e)
            # central differences at e = 1e-6 are good to ~1e-10 relative here
            assert float(jnp.abs(tangent - central).max() / jnp.abs(tangent).max()) < 1e-8


# --- bad input ----------------------------------------------------------------------

def test_bad_samples_say_what_is_wrong():
    t = np.linspace(0, 1, 5)
    g, a = linear_inputs(t)
    with pytest.raises(ValueError, match=r"strictly increasing: t\[2\]"):
        nav.Strapdown(t[[0, 1, 3, 2, 4]], g, a)
    with pytest.raises(ValueError, match="strictly increasing"):
        nav.Strapdown(t[[0, 1, 1, 2, 3]], g, a)
    with pytest.raises(ValueError, match=r"gyro must have shape \(n, 3\) = \(5, 3\)"):
        nav.Strapdown(t, g[:, :2], a)
    with pytest.raises(ValueError, match=r"accel must have shape .* got shape \(4, 3\)"):
        nav.Strapdown(t, g, a[:4])
    bad = a.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="accel contains NaN or inf"):
        nav.Strapdown(t, g, bad)
    with pytest.raises(ValueError, match="t contains NaN"):
        nav.Strapdown(np.array([0, np.nan, 1, 2, 3.0]), g, a)
    with pytest.raises(ValueError, match="at least two sample times"):
        nav.Strapdown(t[:1], g[:1], a[:1])
    with pytest.raises(ValueError, match=r"gyro_bias must have shape \(3,\)"):
        nav.Strapdown(t, g, a, gyro_bias=[0.1, 0.2])
    with pytest.raises(ValueError, match=r"gravity must have shape \(3,\)"):
        nav.Strapdown(t, g, a, gravity=9.81)


def test_bad_dead_reckoning_options_say_what_is_wrong():
    imu = samples(4)
    with pytest.raises(ValueError, match="interpolation must be one of"):
        imu.dead_reckon(Y0, interpolation="cubic")
    with pytest.raises(ValueError, match=r"y0 must be one extended pose of shape \(5, 5\)"):
        imu.dead_reckon(np.eye(4))
    with pytest.raises(ValueError, match="not an element of SE_2"):
        imu.dead_reckon(np.eye(5) + 0.1)
    with pytest.raises(ValueError, match="substeps must be a positive int"):
        imu.dead_reckon(Y0, substeps=0)
    with pytest.raises(ValueError, match="unknown method"):
        imu.dead_reckon(Y0, method="rk99")
    with pytest.raises(ValueError, match="backend must be one of"):
        imu.exact_zoh(Y0, backend="torch")
    # a solve beyond the samples ends with success=False at that time
    sol = lf.solve(imu.generator, Y0, (0.0, 3.0), h=0.25, action=imu.action)
    assert not sol.success and "lies outside the samples' times" in sol.message
    assert sol.t[-1] == pytest.approx(2.0)


def test_element_broadcasts_its_parts_and_names_wrong_shapes():
    R = lf.SO3.exp(np.array([0.1, -0.2, 0.3]))
    v = np.arange(12.0).reshape(4, 3)
    g = lf.SE23.element(R, v, np.ones(3))
    assert g.shape == (4, 5, 5)
    np.testing.assert_array_equal(g[2, :3, :3], R)
    np.testing.assert_array_equal(g[2, :3, 3], v[2])
    np.testing.assert_array_equal(g[:, :3, 4], np.ones((4, 3)))
    with pytest.raises(ValueError, match=r"takes R \(\.\.\., 3, 3\), v \(\.\.\., 3\)"):
        lf.SE23.element(R, np.zeros(4), np.zeros(3))
