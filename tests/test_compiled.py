"""The compiled path (extra lieflow[jax]): agreement with NumPy, jit, vmap, grad.

Skipped where JAX is not installed. The shipped problems' generators
(tests/problems.py, lieflow.examples.example23) follow their input's namespace, so the
same functions run on both paths; the first test checks they trace and agree.
"""

import re

import numpy as np
import pytest

jax = pytest.importorskip("jax")

import lieflow as lf  # noqa: E402
import functools  # noqa: E402

from lieflow import compiled, control, jax_runtime  # noqa: E402
from lieflow.examples import example23  # noqa: E402
from lieflow.methods import METHODS  # noqa: E402

from float32_process import run_float32  # noqa: E402
from problems import PROBLEMS, entrywise  # noqa: E402

jax_runtime.setup()  # float64 on, before anything below is traced
#: the compiled path of lf.solve
solve_jax = functools.partial(lf.solve, backend="jax")
jnp = jax.numpy

ADAPTIVE = sorted(n for n, m in METHODS.items() if getattr(m, "adaptive", False))


# --- the shipped problems: their generators follow the input's namespace ----------

#: name -> (NumPy generator, JAX generator, y0, action, t1); one function serves both
CASES = {name: (p.generator, p.generator, p.y0, p.action, p.t1) for name, p in PROBLEMS.items()}
CASES["example23"] = (example23.generator, example23.generator, example23.Y0, example23.ACTION, 2.0)
ex23_jax = example23.generator


@pytest.mark.parametrize("case", sorted(CASES))
def test_transcriptions_equal_the_numpy_generators(case):
    gen_np, gen_jax, y0, action, t1 = CASES[case]
    rng = np.random.default_rng(1)
    for t in (0.0, 0.37, t1):
        y = y0 + 0.1 * rng.normal(size=y0.shape)
        np.testing.assert_allclose(np.asarray(gen_jax(jnp.asarray(t), jnp.asarray(y))),
                                   gen_np(t, y), rtol=1e-15, atol=1e-15)


# --- agreement with the NumPy path ------------------------------------------------


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("method", sorted(METHODS))
@pytest.mark.slow
def test_fixed_steps_agree_with_numpy(method, case):
    gen_np, gen_jax, y0, action, t1 = CASES[case]
    if type(action).__name__ not in METHODS[method].actions:
        pytest.skip(f"{method} does not take {type(action).__name__}")
    h = t1 / 23.5  # 24 steps, the last one shortened
    ref = lf.solve(gen_np, y0, (0.0, t1), h=h, method=method, action=action)
    sol = solve_jax(gen_jax, y0, (0.0, t1), h=h, method=method, action=action)
    assert sol.success and ref.success, (sol.message, ref.message)
    assert sol.y.shape == ref.y.shape == (25,) + y0.shape
    np.testing.assert_array_equal(np.asarray(sol.t), ref.t)
    np.testing.assert_allclose(np.asarray(sol.y), ref.y, rtol=0, atol=1e-12)
    assert sol.nfev == ref.nfev and sol.n_steps == ref.n_steps == 24


@pytest.mark.parametrize("method", ["rkmk4", "cg3", "cf4", "rkmk45", "rk4"])
@pytest.mark.parametrize("case", ["so3_left", "sphere"])
@pytest.mark.slow
def test_integrate_agrees_with_numpy(method, case):
    # the functional form: equal steps of (t1 - t0) / n_steps, final state only
    gen_np, gen_jax, y0, action, t1 = CASES[case]
    ref = lf.solve(gen_np, y0, (0.0, t1), h=t1 / 24, method=method, action=action)
    yT = compiled.integrate(gen_jax, y0, 0.0, t1, 24, method=method, action=action)
    np.testing.assert_allclose(np.asarray(yT), ref.y[-1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ADAPTIVE)
@pytest.mark.parametrize("case", ["example23", "se3_right"])
@pytest.mark.slow
def test_adaptive_steps_agree_with_numpy(method, case):
    gen_np, gen_jax, y0, action, t1 = CASES[case]
    kw = dict(method=method, action=action, rtol=1e-8, atol=1e-8)
    ref = lf.solve(gen_np, y0, (0.0, t1), **kw)
    # a small buffer, so that the compiled loop is refilled several times
    sol = solve_jax(gen_jax, y0, (0.0, t1), buffer=16, **kw)
    assert sol.success and ref.success, (sol.message, ref.message)
    assert (len(sol.t), sol.n_rejected, sol.nfev) == (len(ref.t), ref.n_rejected, ref.nfev)
    # the controller amplifies round-off in the step sizes a little
    np.testing.assert_allclose(np.asarray(sol.t), ref.t, rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.asarray(sol.y[-1]), ref.y[-1], rtol=0, atol=1e-12)
    assert float(sol.t[-1]) == t1


@pytest.mark.slow
def test_adaptive_options_and_backward_integration():
    kw = dict(method="rkmk45", action=example23.ACTION, rtol=1e-7, atol=1e-7)
    for extra in (dict(first_step=1e-3), dict(max_step=0.05)):
        ref = lf.solve(example23.generator, example23.Y0, (2.0, -1.0), **kw, **extra)
        sol = solve_jax(ex23_jax, example23.Y0, (2.0, -1.0), **kw, **extra)
        assert len(sol.t) == len(ref.t) and sol.nfev == ref.nfev
        np.testing.assert_allclose(np.asarray(sol.t), ref.t, rtol=0, atol=1e-7)
        np.testing.assert_allclose(np.asarray(sol.y[-1]), ref.y[-1], rtol=0, atol=1e-12)
    sol = solve_jax(ex23_jax, example23.Y0, (0.0, 10.0), max_steps=50, **kw)
    assert not sol.success and sol.status == -1 and "max_steps = 50" in sol.message
    assert len(sol.t) == sol.n_steps + 1 <= 51


def _event(fn, terminal=False, direction=0):
    fn.terminal, fn.direction = terminal, direction
    return fn


@pytest.mark.parametrize("method", ADAPTIVE)
@pytest.mark.parametrize("fixed", [False, True], ids=["adaptive", "fixed"])
@pytest.mark.slow
def test_dense_output_t_eval_and_events_agree_with_numpy(method, fixed):
    # the compiled steps go through the NumPy driver's recorder: the same interpolants,
    # samples and event times as the NumPy path, to the steps' round-off
    gen_np, gen_jax, y0, action, t1 = CASES["example23"]
    kw = dict(method=method, action=action)
    kw.update(h=t1 / 17) if fixed else kw.update(rtol=1e-8, atol=1e-8)  # h excludes rtol/atol
    t_eval = np.linspace(0.0, t1, 7)
    crossing = _event(lambda t, y: y[0, 0] - 0.6)  # y00 crosses 0.6 both ways in [0, 2]
    ref = lf.solve(gen_np, y0, (0.0, t1), t_eval=t_eval, dense_output=True, events=crossing, **kw)
    sol = solve_jax(gen_jax, y0, (0.0, t1), t_eval=t_eval, dense_output=True,
                             events=crossing, buffer=8, **kw)
    assert sol.success and ref.success, (sol.message, ref.message)
    assert (sol.n_steps, sol.n_rejected, sol.nfev) == (ref.n_steps, ref.n_rejected, ref.nfev)
    np.testing.assert_array_equal(np.asarray(sol.t), t_eval)
    np.testing.assert_allclose(np.asarray(sol.y), ref.y, rtol=0, atol=1e-11)  # controller round-off
    probe = np.linspace(0.0, t1, 41)
    np.testing.assert_allclose(sol.sol(probe), ref.sol(probe), rtol=0, atol=1e-11)
    assert len(ref.t_events[0]) >= 1
    np.testing.assert_allclose(sol.t_events[0], ref.t_events[0], rtol=0, atol=1e-11)
    np.testing.assert_allclose(sol.y_events[0], ref.y_events[0], rtol=0, atol=1e-11)


@pytest.mark.slow
def test_terminal_event_and_failure_with_dense_output():
    gen_np, gen_jax, y0, action, t1 = CASES["example23"]
    kw = dict(method="rkmk45", action=action, rtol=1e-8, atol=1e-8)
    stop = _event(lambda t, y: y[0, 0] - 0.6, terminal=True)
    ref = lf.solve(gen_np, y0, (0.0, t1), events=stop, **kw)
    sol = solve_jax(gen_jax, y0, (0.0, t1), events=stop, **kw)
    assert sol.status == ref.status == 1 and sol.message == ref.message
    assert len(sol.t) == len(ref.t) and sol.n_steps == ref.n_steps
    np.testing.assert_allclose(float(sol.t[-1]), ref.t_events[0][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.y[-1]), ref.y[-1], rtol=0, atol=1e-11)

    def gen_nan(t, y):
        return jnp.where(t >= 0.55, jnp.nan, 1.0) * jnp.array([0.0, 0.0, 1.0])

    sol = solve_jax(gen_nan, np.eye(3), (0, 1), h=0.1, method="rkmk45", action=action,
                             t_eval=[0.25, 0.45, 0.75])
    assert not sol.success and sol.status == -1 and "t = 0.5" in sol.message
    np.testing.assert_array_equal(np.asarray(sol.t), [0.25, 0.45])  # the points before it
    np.testing.assert_allclose(np.asarray(sol.y[-1]), lf.SO3.exp(np.array([0, 0, 0.45])),
                               rtol=0, atol=1e-15)


@pytest.mark.slow
def test_second_order_t_eval_on_jax():
    from lieflow.examples import multirotor as mr

    kw = dict(group=lf.SE3, method="rkmk45", rtol=1e-7, atol=1e-7, t_eval=[4.0, 4.6, 5.5])
    ref = lf.solve_second_order(mr.accel, mr.Q0, mr.V0, (4.0, 5.5), **kw)
    sol = lf.solve_second_order(mr.accel, mr.Q0, mr.V0, (4.0, 5.5), backend="jax", **kw)
    assert sol.success and ref.success and sol.nfev == ref.nfev
    np.testing.assert_array_equal(np.asarray(sol.t), kw["t_eval"])
    # as in test_second_order_agrees_with_numpy: step-size round-off, poses at ~10 m/s
    np.testing.assert_allclose(np.asarray(sol.g), ref.g, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(sol.w), ref.w, rtol=0, atol=1e-9)


def test_controller_traces_to_the_numpy_values():
    # one implementation of the initial step and the PI factors serves both paths
    from lieflow.problem import define

    problem = define(ex23_jax, example23.Y0, (0.0, 10.0), method="rkmk45", action=example23.ACTION)
    y0, system, m = problem.y0, problem.system(), problem.method
    f0 = system.f(0.0, y0)
    ref = control.initial_step(system, m, 0.0, y0, f0, 10.0, 1e-7, 1e-7, np.inf)
    jsys = jax_runtime.JaxSystem(ex23_jax, example23.ACTION)
    got = jax.jit(lambda y, f, t1: control.initial_step(jsys, m, 0.0, y, f, t1, 1e-7, 1e-7, np.inf))(
        y0, f0, 10.0)
    assert float(got) == pytest.approx(ref, rel=1e-13)
    factors = jax.jit(lambda e, p, r: (control.growth(e, p, 5, r), control.shrink(e + 1.0, 5)))
    for err, prev, rejected in ((0.25, 0.5, False), (1e-30, 1.0, True), (0.7, 1e-4, False)):
        g, s_ = factors(err, prev, rejected)
        assert float(g) == pytest.approx(control.growth(err, prev, 5, rejected), rel=1e-15)
        assert float(s_) == pytest.approx(control.shrink(err + 1.0, 5), rel=1e-15)


def test_agreement_over_many_steps():
    # 10^4 steps of Example 23: round-off differences stay far below 1e-12
    ref = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), h=1e-3, method="rkmk4_opt",
                   action=example23.ACTION)
    sol = solve_jax(ex23_jax, example23.Y0, (0.0, 10.0), h=1e-3, method="rkmk4_opt",
                             action=example23.ACTION)
    np.testing.assert_allclose(np.asarray(sol.y[-1]), ref.y[-1], rtol=0, atol=1e-12)


# --- failures, errors -------------------------------------------------------------


def numpy_only(t, y):
    """A generator written with NumPy: not traceable."""
    return np.array([np.sin(y[2, 1]), 0.0, 1.0])


def test_numpy_generator_is_a_clear_type_error():
    with pytest.raises(TypeError, match="not traceable by JAX.*jax.numpy"):
        compiled.integrate(numpy_only, example23.Y0, 0.0, 1.0, 10, action=example23.ACTION)
    with pytest.raises(TypeError, match="jnp.where"):
        solve_jax(lambda t, y: jnp.zeros(3) if t > 0.5 else jnp.ones(3), np.eye(3),
                           (0, 1), h=0.1, action=example23.ACTION)


def test_a_numpy_only_group_is_a_clear_type_error():
    """SciPy's expm/logm cannot be traced: every compiled entry point says so and names the
    way out, instead of JAX's TracerArrayConversionError from inside the kernels."""
    G = lf.SO(4)  # a generic MatrixGroup
    assert not G.traceable and not lf.DirectProduct(lf.SO3, G).traceable
    assert lf.SemidirectProduct(lf.SO3).traceable and lf.SE23.traceable
    gen = lambda t, y: jnp.ones(6)  # noqa: E731
    calls = [lambda: lf.solve(gen, G.identity(), (0.0, 1.0), h=0.5, action=lf.LeftAction(G),
                              backend="jax"),
             lambda: lf.integrate(gen, G.identity(), 0.0, 1.0, 2, action=lf.LeftAction(G)),
             lambda: lf.solve_ensemble(gen, G.identity((2,)), (0.0, 1.0), h=0.5,
                                       action=lf.LeftAction(G), backend="jax")]
    for call in calls:
        with pytest.raises(TypeError, match=r"SO\(4\) runs on the NumPy path only.*backend='numpy'"):
            call()


def test_host_arrays_reach_the_device_without_a_compile():
    """jnp.asarray of a NumPy array compiles a copy kernel for each new shape (JAX 0.10);
    the time grids and results the compiled path moves to the device change length at
    nearly every solve, so they go through jax_runtime.device_array, which compiles none."""
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: compiles.append(name)
        if name == "/jax/core/compile/backend_compile_duration" else None)
    for n in (17, 18):  # shapes no other test makes
        x = np.linspace(0.0, 1.0, n * 7).reshape(n, 7)
        y = jax_runtime.device_array(x)
        assert y.dtype == jnp.asarray(x[:1]).dtype and np.array_equal(np.asarray(y), x)
    assert jax_runtime.device_array(2.5).dtype == jnp.float64
    before = len(compiles)
    jax_runtime.device_array(np.ones((19, 7)))
    assert len(compiles) == before  # compiled nothing


def test_bad_input():
    action = example23.ACTION
    with pytest.raises(ValueError, match="n_steps"):
        compiled.integrate(ex23_jax, np.eye(3), 0.0, 1.0, 0, action=action)
    with pytest.raises(ValueError, match="shape"):
        compiled.integrate(ex23_jax, np.eye(4), 0.0, 1.0, 5, action=action)
    with pytest.raises(ValueError, match="shape"):
        compiled.integrate(lambda t, y: jnp.zeros(4), np.eye(3), 0.0, 1.0, 5, action=action)
    with pytest.raises(ValueError, match="action"):
        compiled.integrate(ex23_jax, np.eye(3), 0.0, 1.0, 5)
    with pytest.raises(ValueError, match="unknown method"):
        compiled.integrate(ex23_jax, np.eye(3), 0.0, 1.0, 5, method="rkmk5", action=action)
    with pytest.raises(ValueError, match="not an element"):
        solve_jax(ex23_jax, 1.05 * np.eye(3), (0, 1), h=0.1, action=action)
    with pytest.raises(ValueError, match="error estimate"):
        solve_jax(ex23_jax, np.eye(3), (0, 1), action=action)
    with pytest.raises(ValueError, match="continuous extension"):
        solve_jax(ex23_jax, np.eye(3), (0, 1), h=0.1, method="rk4", action=action,
                  t_eval=[0.5])
    with pytest.raises(ValueError, match="t_eval must lie within"):
        solve_jax(ex23_jax, np.eye(3), (0, 1), method="rkmk45", action=action,
                           t_eval=[2.0])
    with pytest.raises(ValueError, match="step h"):
        solve_jax(ex23_jax, np.eye(3), (0, 1), h=-0.1, action=action)


@pytest.mark.slow
def test_nan_generator_stops_and_keeps_the_steps_before():
    def gen(t, y):
        return jnp.where(t >= 0.55, jnp.nan, 1.0) * jnp.array([0.0, 0.0, 1.0])

    sol = solve_jax(gen, np.eye(3), (0, 1), h=0.1, action=example23.ACTION)
    assert not sol.success and sol.status == -1 and "NaN" in sol.message
    assert "t = 0.5" in sol.message
    np.testing.assert_allclose(np.asarray(sol.t), np.arange(6) * 0.1, atol=1e-15)
    np.testing.assert_allclose(np.asarray(sol.y[-1]), lf.SO3.exp(np.array([0, 0, 0.5])), atol=1e-15)
    adaptive = solve_jax(gen, np.eye(3), (0, 1), method="rkmk45", action=example23.ACTION)
    assert not adaptive.success and "NaN" in adaptive.message
    assert np.all(np.asarray(adaptive.t) < 0.55) and np.isfinite(np.asarray(adaptive.y)).all()


def test_t0_equals_t1():
    sol = solve_jax(ex23_jax, example23.Y0, (1.0, 1.0), h=0.1, action=example23.ACTION)
    assert sol.success and sol.y.shape == (1, 3, 3)


# --- jit, vmap, args -------------------------------------------------------------


def gain_field(t, R, args):
    """Example 23 scaled by a gain, plus a parameterised spin (args: a dict)."""
    return args["gain"] * ex23_jax(t, R) + args["spin"] * jnp.cos(t)


ARGS = {"gain": jnp.asarray(0.7), "spin": jnp.asarray([0.2, -0.1, 0.4])}


def test_integrate_inside_jit_with_args_matches_numpy():
    @jax.jit
    def final(R0, args):
        return compiled.integrate(gain_field, R0, 0.0, 1.5, 30, method="cf4",
                                  action=lf.LeftAction(lf.SO3), args=args)

    def gen_np(t, R):
        return 0.7 * example23.generator(t, R) + np.array([0.2, -0.1, 0.4]) * np.cos(t)

    ref = lf.solve(gen_np, example23.Y0, (0.0, 1.5), h=0.05, method="cf4", action=example23.ACTION)
    np.testing.assert_allclose(np.asarray(final(example23.Y0, ARGS)), ref.y[-1], atol=1e-12)


@pytest.mark.parametrize("method", ["rkmk4", "cg3", "rkmk45"])
@pytest.mark.slow
def test_vmap_over_initial_values_equals_a_loop(method):
    rng = np.random.default_rng(3)
    R0s = lf.SO3.exp(rng.normal(size=(5, 3)))

    def final(R0):
        return compiled.integrate(ex23_jax, R0, 0.0, 1.0, 20, method=method,
                                  action=lf.LeftAction(lf.SO3))

    batched = jax.jit(jax.vmap(final))(R0s)
    loop = np.stack([np.asarray(final(R0)) for R0 in R0s])
    np.testing.assert_allclose(np.asarray(batched), loop, rtol=0, atol=1e-14)


def test_vmap_over_parameters_and_vectors():
    m0 = PROBLEMS["sphere"].y0
    gains = jnp.linspace(0.5, 1.5, 4)

    def final(gain):
        return compiled.integrate(lambda t, m, a: a * PROBLEMS["sphere"].generator(t, m), m0, 0.0, 1.0, 16,
                                  method="rkmk4_opt", action=lf.LeftAction(lf.SO3), args=gain)

    out = jax.vmap(final)(gains)
    for gain, m in zip(np.asarray(gains), np.asarray(out)):
        ref = lf.solve(lambda t, m: gain * PROBLEMS["sphere"].generator(t, m), m0, (0, 1),
                       h=1 / 16, method="rkmk4_opt", action=lf.LeftAction(lf.SO3))
        np.testing.assert_allclose(m, ref.y[-1], atol=1e-12)
        assert abs(np.linalg.norm(m) - 1.0) < 1e-14  # the sphere is kept


def test_solvers_compile_with_the_cpu_options():
    # the solvers' functions get XLA's loop emitters on the CPU (a speed choice, same math)
    f = jax_runtime.jit(lambda x: jnp.sin(x) * 2.0)
    np.testing.assert_allclose(np.asarray(f(jnp.arange(3.0))), 2.0 * np.sin(np.arange(3.0)),
                               rtol=1e-15)
    if jax.default_backend() == "cpu":
        assert jax_runtime._compiler_options == [jax_runtime.CPU_OPTIONS]
    # integrate's function may run inside a user's jit, where JAX refuses compiler options
    inner = jax.jit(lambda R: compiled.integrate(ex23_jax, R, 0.0, 1.0, 4, action=example23.ACTION))
    assert np.isfinite(np.asarray(inner(example23.Y0))).all()


@pytest.mark.slow
def test_compiled_function_is_reused():
    jax_runtime._CACHE.clear()
    for _ in range(3):  # a new LeftAction each time, as users write it
        compiled.integrate(ex23_jax, example23.Y0, 0.0, 1.0, 7, action=lf.LeftAction(lf.SO3))
    assert len(jax_runtime._CACHE) == 1


# --- second-order systems on TG -----------------------------------------------------


@pytest.mark.parametrize("formulation", ["direct", "semidirect"])
@pytest.mark.slow
def test_second_order_agrees_with_numpy(formulation):
    from lieflow.examples import multirotor as mr

    def fly(backend, **options):
        return lf.solve_second_order(mr.accel, mr.Q0, mr.V0, (4.0, 5.5), group=lf.SE3,
                                     formulation=formulation, backend=backend, **options)

    # fixed steps through the turn entry, where every term of accel is active
    ref, sol = fly("numpy", h=0.1, method="rkmk4"), fly("jax", h=0.1, method="rkmk4")
    assert sol.success and type(sol.g).__module__.startswith("jax")
    # round-off (1e-16 per operation) grown over 15 steps of a feedback loop
    np.testing.assert_allclose(np.asarray(sol.g), ref.g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.w), ref.w, rtol=0, atol=1e-12)
    # adaptive steps: the same accepted steps and generator calls
    ref, sol = (fly(b, method="rkmk45", rtol=1e-7, atol=1e-7) for b in ("numpy", "jax"))
    assert (len(sol.t), sol.nfev, sol.n_rejected) == (len(ref.t), ref.nfev, ref.n_rejected)
    # the controller turns round-off in the error estimate (a difference of close stage
    # combinations) into step sizes that differ by ~1e-12 s; the poses move ~10 m/s
    np.testing.assert_allclose(np.asarray(sol.t), ref.t, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(sol.g), ref.g, rtol=0, atol=1e-9)


def test_second_order_jax_needs_a_traceable_accel():
    def numpy_accel(t, g, w):
        return np.asarray(-w)  # np.asarray of a tracer: not traceable

    with pytest.raises(TypeError, match="not traceable by JAX"):
        lf.solve_second_order(numpy_accel, np.eye(3), np.ones(3), (0.0, 1.0), h=0.1,
                              group=lf.SO3, backend="jax")


@pytest.mark.parametrize("G", [lf.SemidirectProduct(lf.SO3), lf.SemidirectProduct(lf.SE3, "right")],
                         ids=lambda G: G.name)
@pytest.mark.slow
def test_series_to_round_off_under_jax(G):
    # the semidirect product's exact dexp/dexpinv sum a series to round-off: traced as
    # one loop, equal to the NumPy sum
    rng = np.random.default_rng(3)
    u, v = 0.5 * rng.normal(size=G.dim), rng.normal(size=G.dim)
    for side in ("left", "right"):
        for name in ("dexp", "dexpinv"):
            kernel = getattr(G, name)
            got = jax.jit(lambda a, b: kernel(a, b, side))(u, v)
            np.testing.assert_allclose(np.asarray(got), kernel(u, v, side), rtol=0, atol=1e-13)


@pytest.mark.parametrize("n, shape", [(9, (3, 3)), (12, None), (16, (4, 4)), (20, (4, 5)),
                                      (70, None)])
@pytest.mark.parametrize("batch", [(), (2,)])
def test_assemble_of_many_parts_under_jax(n, shape, batch):
    # more than eight parts are stacked in padded rows under JAX (for XLA's fusion);
    # the result must be the plain stack, entry for entry, with constants broadcast
    from lieflow._backend import assemble, components

    x = np.arange(1.0, 1.0 + n * int(np.prod(batch))).reshape(batch + (n,))

    def parts(x, xp):
        p = [2.0 * c for c in components(x, xp)]
        return p[:1] + [0.0] + p[2:]  # a constant entry

    expected = np.stack(np.broadcast_arrays(*parts(x, np)), axis=-1)
    expected = expected if shape is None else expected.reshape(batch + shape)
    got = jax.jit(lambda x: assemble(parts(x, jax.numpy), jax.numpy, shape))(x)
    assert got.shape == expected.shape
    np.testing.assert_array_equal(np.asarray(got), expected)  # a copy: exact


def test_divergent_series_is_nan_under_jax():
    from lieflow.groups.base import MAX_SERIES_TERMS, bernoulli_coefficients

    G = lf.SemidirectProduct(lf.SO3)
    bernoulli = bernoulli_coefficients(MAX_SERIES_TERMS)  # radius of convergence ||ad_u|| = 2 pi
    u, v = np.array([8.0, 0, 0, 0, 0, 0]), np.arange(1.0, 7.0)
    assert np.isnan(np.asarray(jax.jit(lambda a, b: G._series(a, b, bernoulli, None))(u, v))).all()
    with pytest.raises(ValueError, match="did not converge"):  # NumPy says so
        G._series(u, v, bernoulli, None)


# --- gradients --------------------------------------------------------------------

#: every family (RKMK of several orders, the commutator method, Crouch-Grossman,
#: commutator-free, the extrinsic baseline, an FSAL pair, and cf43 whose step takes logs)
GRAD_METHODS = ["lie_euler", "rkmk4", "rkmk4_opt", "rkmk6", "cg3", "cf4", "rk4", "rkmk45", "cf43"]
WEIGHTS = np.array([[0.3, -1.0, 0.5], [0.2, 0.7, -0.4], [1.1, -0.6, 0.9]])


def vanishing_field(t, R, args):
    """Zero at the start (R = I, t = 0): the first steps' stages all sit at u = 0."""
    return args[0] * lf.SO3.vee(R - R.T) + args[1:] * t


def example23_field(t, R, args):
    """Example 23 scaled by a gain, plus a parameterised spin."""
    return args[0] * ex23_jax(t, R) + args[1:] * jnp.cos(t)


def check_gradient(loss, x, rel=1e-6, delta=1e-5, atol=0.0):
    """jax.grad(loss)(x) against central differences, relative to the largest entry
    (``atol`` for gradients that vanish, where the differences are round-off)."""
    g = np.asarray(jax.jit(jax.grad(loss))(x))
    assert np.isfinite(g).all(), g
    f = jax.jit(loss)
    fd = np.zeros(x.size)
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = delta
        e = e.reshape(x.shape)
        fd[i] = (float(f(x + e)) - float(f(x - e))) / (2 * delta)
    fd = fd.reshape(x.shape)
    assert np.abs(g - fd).max() <= rel * np.abs(fd).max() + atol, (g, fd)
    return g


@pytest.mark.parametrize("field, method", [("vanishing", m) for m in GRAD_METHODS] +
                         [("example23", m) for m in ("rkmk4", "rkmk4_opt", "cf4", "cf43")])
@pytest.mark.slow
def test_gradients_match_finite_differences(field, method):
    """d loss / d (tangent perturbation of R0, generator parameters), one grad for both."""
    gen, R0 = (vanishing_field, np.eye(3)) if field == "vanishing" else (example23_field,
                                                                         example23.Y0)
    p0 = np.array([0.8, 0.3, -0.2, 0.5])

    def loss(x):  # x = (eps, params): R0 <- exp(eps) R0, evaluated at eps = 0
        R = compiled.integrate(gen, lf.SO3.exp(x[:3]) @ R0, 0.0, 1.0, 12, method=method,
                               action=lf.LeftAction(lf.SO3), args=x[3:])
        return jnp.sum(WEIGHTS * R)

    g = check_gradient(loss, jnp.concatenate([jnp.zeros(3), p0]))
    assert np.abs(g[:3]).max() > 1e-3 and np.abs(g[3:]).max() > 1e-3


@pytest.mark.slow
def test_gradient_through_se3_with_pure_translation_at_the_start():
    # omega = 0 at the start: SE(3)'s c_theta, d_theta and half_cot all at theta = 0
    def gen(t, g, v):
        return jnp.concatenate([v, t * lf.SO3.vee(g[:3, :3] - g[:3, :3].T) + 0.1 * t * v])

    def loss(v):
        # (rkmk_midpoint: one dexpinv per step; rkmk4's gradient takes 15 s to compile)
        g = compiled.integrate(gen, np.eye(4), 0.0, 1.0, 10, method="rkmk_midpoint",
                               action=lf.RightAction(lf.SE3), args=v)
        return jnp.sum(g[:3, :] ** 2) + jnp.sum(g[:3, :3] * WEIGHTS)

    check_gradient(loss, jnp.asarray([0.5, -0.3, 0.2]))


@pytest.mark.slow
def test_gradient_with_respect_to_the_final_time():
    def loss(t1):
        R = compiled.integrate(ex23_jax, example23.Y0, 0.0, t1, 20, action=lf.LeftAction(lf.SO3))
        return jnp.sum(WEIGHTS * R)

    check_gradient(loss, jnp.asarray(1.3), rel=1e-6, delta=1e-6)


@pytest.mark.parametrize("group, u", [
    (lf.SO3, np.zeros(3)), (lf.SO3, np.array([1e-9, 0, 0])),
    (lf.SO3, np.array([0.0, 0.0, np.pi - 1e-6])), (lf.SO3, np.array([0.3, -0.2, 0.5])),
    (lf.SE3, np.zeros(6)), (lf.SE3, np.array([0.3, -0.2, 0.1, 0, 0, 0])),
    (lf.SE3, np.array([0.3, -0.2, 0.1, 0.0, 3.1, 0.0])),
    (lf.SO2, np.zeros(1)), (lf.SE2, np.zeros(3)), (lf.SE2, np.array([0.2, 0.1, 0.0])),
])
@pytest.mark.slow
def test_kernel_gradients_have_no_nan(group, u):
    """exp, log, dexp, dexpinv at u = 0 (every RKMK step starts there), tiny and near pi."""
    v = np.linspace(0.3, -0.4, group.dim)
    weights = np.linspace(-1, 1, group.n ** 2).reshape(group.n, group.n)

    def f(x):  # exp, both dexpinv, dexp: a wrong or NaN gradient in any shows in the sum
        return (jnp.sum(group.exp(x) * weights)
                + jnp.sum(group.dexpinv(x, v, "right") ** 2 + 0.7 * group.dexpinv(x, v, "left"))
                + jnp.sum(group.dexp(x, v, "right") * v))

    check_gradient(f, jnp.asarray(u), rel=1e-6, delta=1e-6, atol=1e-8)
    # log, differentiated at the element exp(u) (through the matrix entries)
    near_pi = group in (lf.SO3, lf.SE3) and np.linalg.norm(u[-3:]) > 3
    g = jax.jit(jax.grad(lambda x: jnp.sum(group.log(group.exp(x)) * v)))(jnp.asarray(u))
    assert np.isfinite(np.asarray(g)).all()
    if not near_pi:  # log(exp(u)) = u there, so the gradient is v
        np.testing.assert_allclose(np.asarray(g), v, atol=1e-8)


# --- float32 and the public hooks --------------------------------------------------


@pytest.mark.slow
def test_float32_when_x64_is_off():
    code = (
        "import numpy as np, jax, lieflow as lf; from lieflow import compiled;"
        "from lieflow.examples import example23 as ex; import jax.numpy as jnp\n"
        "def g(t, y):\n"
        "    A = 3.0 * jnp.sin(y - y.T); X = A @ y + y.T @ A\n"
        "    return jnp.stack([X[2, 1], X[0, 2], X[1, 0]])\n"
        "R = compiled.integrate(g, ex.Y0, 0.0, 10.0, 1000, action=ex.ACTION)\n"
        "assert R.dtype == jnp.float32, R.dtype\n"
        "R = np.asarray(R, dtype=float)\n"
        "print(ex.error(ex.reference(), R), np.linalg.norm(R.T @ R - np.eye(3)))\n")
    error, defect = map(float, run_float32(code).split())
    assert error < 2e-4 and defect < 1e-4  # float64: 8.3e-7 and 1e-14


hooked = pytest.mark.skipif(not hasattr(lf, "integrate"),
                            reason="lf.integrate / backend='jax' hook not applied yet")


@hooked
def test_public_api():
    assert lf.integrate is compiled.integrate
    sol = lf.solve(ex23_jax, example23.Y0, (0.0, 1.0), h=0.1, action=example23.ACTION, backend="jax")
    ref = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.1, action=example23.ACTION)
    np.testing.assert_allclose(np.asarray(sol.y), ref.y, atol=1e-12)
    assert type(sol.y).__module__.startswith("jax")
    # a JAX y0 picks the compiled path by itself
    auto = lf.solve(ex23_jax, jnp.asarray(example23.Y0), (0.0, 1.0), h=0.1, action=example23.ACTION)
    assert type(auto.y).__module__.startswith("jax")
    with pytest.raises(ValueError, match="backend"):
        lf.solve(ex23_jax, example23.Y0, (0.0, 1.0), h=0.1, action=example23.ACTION, backend="torch")


@pytest.mark.parametrize("case", ["nan_fixed", "nan_adaptive", "max_steps", "underflow"])
def test_failures_read_the_same_on_both_backends(case):
    # one outcome table and one state machine: the same outcome, message (with the time),
    # kept steps and counts on both paths
    def gen_nan(t, y):
        return jnp.where(t >= 0.55, jnp.nan, 1.0) * jnp.array([0.0, 0.0, 1.0])

    action = example23.ACTION
    run = {"nan_fixed": (gen_nan, np.eye(3), (0.0, 1.0), dict(h=0.1)),
           "nan_adaptive": (gen_nan, np.eye(3), (0.0, 1.0), dict(method="rkmk45")),
           "max_steps": (ex23_jax, example23.Y0, (0.0, 10.0), dict(method="rkmk45", max_steps=7)),
           "underflow": (ex23_jax, np.eye(3), (1e10, 1e10 + 1.0),
                         dict(method="cf43", first_step=1e-7))}[case]
    generator, y0, span, kw = run
    ref = lf.solve(generator, y0, span, action=action, **kw)
    sol = solve_jax(generator, y0, span, action=action, **kw)
    assert not ref.success and sol.outcome is ref.outcome
    # the same words; the times agree to the controller's round-off: each step size is
    # err^(-1/5) of an embedded error estimate, itself a difference of two solutions that
    # agree to ~1e-7 here, so the backends' last-bit differences in the stages reach the
    # step sizes at ~1e-11 and their sum at 7 steps a few times that (measured 1.1e-11)
    times = r"t = ([-0-9.e+]+)"
    assert re.sub(times, "t = T", sol.message) == re.sub(times, "t = T", ref.message)
    np.testing.assert_allclose([float(x) for x in re.findall(times, sol.message)],
                               [float(x) for x in re.findall(times, ref.message)], rtol=5e-11)
    assert sol.n_steps == ref.n_steps and sol.n_rejected == ref.n_rejected
    np.testing.assert_allclose(np.asarray(sol.t), ref.t, rtol=0, atol=1e-11)  # as the message


def test_adaptive_loop_compiles_once_across_buffer_refills():
    from lieflow.problem import define

    # the carry keeps its (strong) types from one call of the loop to the next, so a solve
    # that refills its buffer many times, and a second solve at another tolerance (more
    # steps), reuse one compiled loop
    problem = define(ex23_jax, example23.Y0, (0.0, 10.0), method="rkmk45",
                     action=example23.ACTION, rtol=1e-6, atol=1e-6)
    _, advance = jax_runtime.cached(compiled.compiled_adaptive, problem.generator,
                                    problem.method, problem.action, problem.coordinates,
                                    problem.kind, 16, False)
    for tol in (1e-6, 1e-9):
        sol = solve_jax(ex23_jax, example23.Y0, (0.0, 10.0), method="rkmk45",
                        action=example23.ACTION, rtol=tol, atol=tol, buffer=16)
        assert sol.success and sol.n_steps > 3 * 16  # several refills
    assert advance._cache_size() == 1


@pytest.mark.parametrize("method", ["rkmk4", "cf4", "cg3", "rkmk4_opt"])
def test_fixed_step_dense_output_and_events_agree_with_numpy(method):
    # the fixed-step methods' Hermite extensions: the compiled scan keeps each step's data
    # and the NumPy recorder builds the same interpolants from it
    gen_np, gen_jax, y0, action, t1 = CASES["example23"]
    t_eval = np.linspace(0.0, t1, 7)
    crossing = _event(lambda t, y: y[0, 0] - 0.6)
    kw = dict(method=method, action=action, h=t1 / 40, t_eval=t_eval, dense_output=True,
              events=crossing)
    ref = lf.solve(gen_np, y0, (0.0, t1), **kw)
    sol = solve_jax(gen_jax, y0, (0.0, t1), **kw)
    assert sol.success and ref.success and sol.nfev == ref.nfev
    np.testing.assert_allclose(np.asarray(sol.y), ref.y, rtol=0, atol=1e-13)  # round-off
    ts = np.linspace(0.0, t1, 29)
    np.testing.assert_allclose(sol.sol(ts), ref.sol(ts), rtol=0, atol=1e-13)
    np.testing.assert_allclose(sol.t_events[0], ref.t_events[0], rtol=0, atol=1e-12)


def test_solve_under_a_jax_transformation_points_to_integrate():
    # lf.solve runs its own compiled loops: a trace of it gets lieflow's message, not JAX's
    # error about compiler options inside a trace
    action = example23.ACTION

    def final(gain):
        return lf.solve(lambda t, y, a: a * ex23_jax(t, y), example23.Y0, (0.0, 1.0), h=0.1,
                        action=action, args=gain, backend="jax").y[-1, 0, 0]

    with pytest.raises(TypeError, match=r"lf\.integrate\(generator, y0, t0, t1, n_steps"):
        jax.grad(final)(1.0)
    with pytest.raises(TypeError, match="cannot be called inside jax.jit"):
        jax.jit(lambda y: lf.solve(ex23_jax, y, (0.0, 1.0), h=0.1, action=action).y)(
            jnp.asarray(example23.Y0))
    with pytest.raises(TypeError, match="lf.integrate"):
        jax.jit(lambda w: lf.solve_second_order(lambda t, g, v: -v, np.eye(3), w, (0, 1),
                                                h=0.1, group=lf.SO3, backend="jax").w)(
            jnp.ones(3))
    # a generator that only closes over the tracer (the arguments are concrete): the same
    with pytest.raises(TypeError, match=r"lf\.solve runs its own.*closes over.*lf\.integrate\("):
        jax.grad(lambda a: lf.solve(lambda t, y: a * ex23_jax(t, y), example23.Y0, (0.0, 1.0),
                                    h=0.1, action=action, backend="jax").y[-1, 0, 0])(1.0)
    with pytest.raises(TypeError, match=r"lf\.integrate_second_order\(accel"):
        jax.grad(lambda a: lf.solve_second_order(lambda t, g, v: -a * v, np.eye(3), np.ones(3),
                                                 (0, 1), h=0.1, group=lf.SO3,
                                                 backend="jax").w[-1, 0])(1.0)
    # the traceable form works, and agrees with the solver at the same steps
    grad = jax.grad(lambda a: lf.integrate(lambda t, y, a: a * ex23_jax(t, y), example23.Y0,
                                           0.0, 1.0, 10, action=action, args=a)[0, 0])(1.0)
    assert np.isfinite(float(grad))



@pytest.mark.parametrize("shapes", [((9, 9), (9, 9)), ((9, 6), (6, 6)), ((15, 5, 5), (5, 5))])
def test_small_matmul_stays_in_the_compiled_loop(shapes):
    """lieflow._backend.matmul: ``a @ b`` (to round-off: the same products, summed in
    another order), which XLA:CPU does not hand to its YNNPACK library fusion, so a loop
    that multiplies 9 x 9 covariances is compiled into one function."""
    from lieflow._backend import matmul

    jax_runtime.setup()
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(shapes[0]), rng.standard_normal(shapes[1])
    assert np.array_equal(matmul(a, b), a @ b)  # NumPy: its own product
    x, y = jax.numpy.asarray(a), jax.numpy.asarray(b)
    # k products summed: each sum's round-off is below k eps times the sum of |terms|
    bound = shapes[1][0] * np.finfo(float).eps * (np.abs(a) @ np.abs(b))
    assert (np.abs(np.asarray(matmul(x, y)) - a @ b) <= bound).all()

    def loop(product):
        return jax.jit(lambda x, y: jax.lax.scan(lambda c, _: (product(c, y) * 0.5 + x, None),
                                                 x, None, length=4)[0])

    assert "__ynn_fusion" not in loop(matmul).lower(x, y).compile().as_text()
    if shapes[0] == (9, 9):  # why the helper exists: XLA's own 9 x 9 dot is a library call
        assert "__ynn_fusion" in loop(jax.numpy.matmul).lower(x, y).compile().as_text()


# -- speculation: lieflow's series-only kernels first (lieflow.jax_runtime.speculate) ----------

def test_series_only_coefficients_are_the_series_below_the_bound_and_nan_above():
    from lieflow.groups import coefficients as coef

    jax_runtime.setup()
    jnp = jax.numpy
    below = np.r_[0.0, np.geomspace(1e-20, coef.SERIES_BOUND2, 400, endpoint=False)]
    above = np.r_[coef.SERIES_BOUND2, np.geomspace(coef.SERIES_BOUND2, 40.0, 50)[1:], np.inf]
    theta2 = jnp.asarray(np.r_[below, above])
    for c in coef.ALL + (coef.se3_c_prime, coef.se3_d_prime, coef.half_cot_prime):
        full = np.asarray(c(theta2))
        series = np.asarray(c.series_alone(theta2, jnp))
        np.testing.assert_array_equal(series[:len(below)], full[:len(below)])  # bit for bit
        assert np.isnan(series[len(below):]).all(), c
        with coef.series_only():  # traced anew (a new function): the series alone
            traced = np.asarray(jax.jit(lambda x: c(x))(theta2))
        np.testing.assert_array_equal(traced[:len(below)], full[:len(below)])
        assert np.isnan(traced[len(below):]).all(), c
    # the one-angle kernel of SO(3) and SE_2(3), and its derivative
    which = coef.ALL
    full = jax.jit(lambda x: jnp.stack(coef.together(x, which)))
    with coef.series_only():
        series = jax.jit(lambda x: jnp.stack(coef.together(x, which)))
        s_val, s_dot = jax.jvp(lambda x: jnp.stack(coef.together(x, which)), (theta2,),
                               (jnp.ones_like(theta2),))
    f_val, f_dot = jax.jvp(lambda x: jnp.stack(coef.together(x, which)), (theta2,),
                           (jnp.ones_like(theta2),))
    n = len(below)
    np.testing.assert_array_equal(np.asarray(series(theta2))[:, :n], np.asarray(full(theta2))[:, :n])
    np.testing.assert_array_equal(np.asarray(s_val)[:, :n], np.asarray(f_val)[:, :n])
    np.testing.assert_array_equal(np.asarray(s_dot)[:, :n], np.asarray(f_dot)[:, :n])
    assert np.isnan(np.asarray(s_val)[:, n:]).all() and np.isnan(np.asarray(s_dot)[:, n:]).all()
    assert not np.isnan(np.asarray(f_val)[:, n:-1]).any()  # the full kernels: outside the mode


def _both_marches(G, side, name):
    """The states of 20 small steps (0.01: stage angles of a few 0.01) of the compiled
    march with the full kernels and with the series-only ones, and whether the latter
    are finite."""
    from lieflow.problem import bind

    jax_runtime.setup()
    y0 = jax.numpy.asarray(G.exp(0.5 * np.random.default_rng(3).normal(size=G.dim)))
    t = jax.numpy.linspace(0.0, 0.2, 21)
    action, method, coords = bind(lf.LeftAction(G) if side == "left" else lf.RightAction(G),
                                  name, "exp")
    runs = [compiled.compiled_march(entrywise(G), method, action, coords, "element", 1,
                                    True, False, series)(y0, t, None) for series in (False, True)]
    return np.asarray(runs[0].states), np.asarray(runs[1].states), bool(runs[1].finite.all())


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("case", [c for c in __import__("group_list").GROUPS if c.group.traceable],
                         ids=lambda c: c.id)
def test_series_only_march_is_the_full_march(case, side):
    """Small steps (every angle below the bound): the speculative compiled march gives the
    full kernels' states, on every traceable group of the suite: the same formulas, but
    XLA may fuse them otherwise once the closed forms are gone (measured: SO(3) bit for
    bit, SE(3), SE_2(3) and S3 x| s3 within 2 ulp over 20 steps; 8 ulp allowed)."""
    full, series, finite = _both_marches(case.group, side, "rkmk4")
    assert finite
    np.testing.assert_allclose(series, full, rtol=0, atol=8 * np.finfo(float).eps * np.abs(full).max())


@pytest.mark.parametrize("name", ["rkmk87", "lie_euler", "rkmk6", "rkmk45"])
def test_series_only_march_is_bit_for_bit_on_so3(name):
    full, series, finite = _both_marches(lf.SO3, "left", name)
    assert finite
    np.testing.assert_array_equal(series, full)


def test_speculation_falls_back_to_the_full_kernels_and_remembers():
    jax_runtime.setup()
    G, action = lf.SO3, lf.LeftAction(lf.SO3)
    y0 = lf.SO3.exp(np.array([0.3, -0.2, 0.4]))

    def dropping(t, y):
        # a generator that drops NaN from its input: a NaN stage point gives a finite value
        xi = entrywise(G)(t, y)
        return jax.numpy.where(jax.numpy.isnan(y[0, 0]), 0.0, xi)

    for gen in (entrywise(G), dropping):
        small = lf.solve(gen, y0, (0.0, 1.0), h=0.01, action=action, backend="jax")
        # steps of 0.5: stage angles near 0.5, beyond the series: the full kernels' numbers
        big = lf.solve(gen, y0, (0.0, 3.0), h=0.5, action=action, backend="jax")
        full = compiled.compiled_march(gen, METHODS["rkmk4"], action, lf.problem.bind(
            action, "rkmk4", "exp")[2], "element", 1, True)(jax.numpy.asarray(y0),
                                                            jax.numpy.asarray(big.t), None)
        assert small.success and big.success
        np.testing.assert_array_equal(np.asarray(big.y), np.asarray(full.states))
        np.testing.assert_allclose(np.asarray(big.y)[-1],
                                   lf.solve(gen, y0, (0.0, 3.0), h=0.5, action=action).y[-1],
                                   rtol=0, atol=1e-14)  # NumPy's numbers, to round-off
    # each generator's solver fell back once and now runs the full kernels first
    assert sum(1 for key in jax_runtime._FULL_ONLY if key[1] in (dropping,)) == 1


def test_an_ensemble_with_a_large_angle_is_the_full_ensemble():
    jax_runtime.setup()
    G, action = lf.SO3, lf.LeftAction(lf.SO3)
    y0s = lf.SO3.exp(0.5 * np.random.default_rng(3).normal(size=(5, 3)))
    gen = entrywise(G)
    ens = lf.solve_ensemble(gen, y0s, (0.0, 2.0), h=0.4, action=action, backend="jax")
    for i in range(5):
        one = lf.solve(gen, y0s[i], (0.0, 2.0), h=0.4, action=action)
        np.testing.assert_allclose(np.asarray(ens.y)[:, i], one.y, rtol=0, atol=1e-14)


def test_integrate_with_a_generator_closing_over_a_tracer():
    """``lf.integrate`` called with concrete arguments but a generator that closes over the
    user's tracer (``vmap`` or ``grad`` over a parameter): the speculative run's result is
    a tracer, which cannot be checked, so the full kernels run; the numbers are the
    single calls' and the derivative the central difference's."""
    jax_runtime.setup()
    jnp = jax.numpy

    def final(k):
        gen = lambda t, y: k * jnp.stack([jnp.sin(y[2, 1]), y[0, 2], y[1, 0]])  # noqa: E731
        return lf.integrate(gen, example23.Y0, 0.0, 1.0, 50, action=lf.LeftAction(lf.SO3))[0, 0]

    ks = jnp.array([1.0, 2.0])
    np.testing.assert_allclose(np.asarray(jax.vmap(final)(ks)),
                               [float(final(k)) for k in (1.0, 2.0)], rtol=0, atol=1e-15)
    e = 1e-6  # central difference: truncation ~e^2, round-off ~eps/e
    fd = (float(final(2.0 + e)) - float(final(2.0 - e))) / (2 * e)
    assert abs(float(jax.grad(final)(2.0)) - fd) < 1e-8
