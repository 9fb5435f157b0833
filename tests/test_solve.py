"""The driver: grids, directions, Solution fields, failures and bad input."""

import numpy as np
import pytest

import lieflow as lf
from lieflow.examples import example23
from lieflow.methods import METHODS

SO3 = lf.SO3
ACTION = lf.LeftAction(SO3)


def spin(t, y):
    return np.array([0.0, 0.0, 1.0])


def test_time_first_shapes_and_counts():
    sol = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.1, action=ACTION)
    assert sol.success and sol.status == 0
    assert sol.t.shape == (11,) and sol.y.shape == (11, 3, 3)
    assert sol.nfev == 40  # rkmk4: 4 evaluations per step, 10 steps
    np.testing.assert_array_equal(sol.y[0], example23.Y0)


def test_last_step_lands_on_t1():
    sol = lf.solve(spin, np.eye(3), (0.0, 1.0), h=0.3, action=ACTION)
    np.testing.assert_allclose(sol.t, [0.0, 0.3, 0.6, 0.9, 1.0], rtol=0, atol=1e-15)
    # a constant field is integrated exactly by any Lie method: exp(t hat(e_z))
    np.testing.assert_allclose(sol.y[-1], SO3.exp(np.array([0, 0, 1.0])), atol=1e-15)


def test_grid_has_no_sliver_step():
    sol = lf.solve(spin, np.eye(3), (0.0, 10.0), h=0.1, action=ACTION)
    assert len(sol.t) == 101 and sol.t[-1] == 10.0


def test_backward_integration_inverts_forward():
    fwd = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.0025, action=ACTION)
    back = lf.solve(example23.generator, fwd.y[-1], (1.0, 0.0), h=0.0025, action=ACTION)
    assert np.all(np.diff(back.t) < 0)
    # |xi| ~ 5 here: each direction carries O(h^4) error ~4e-9 at this h (1e-6 at h = 0.01)
    assert np.linalg.norm(back.y[-1] - example23.Y0) < 1e-8


def test_zero_length_span_returns_y0():
    sol = lf.solve(spin, np.eye(3), (2.0, 2.0), h=0.1, action=ACTION)
    assert sol.success and sol.t.tolist() == [2.0] and sol.y.shape == (1, 3, 3)


@pytest.mark.slow
def test_rkmk4_stays_on_so3_for_1e5_steps():
    sol = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), h=1e-4, action=ACTION)
    R = sol.y[-1]
    # intrinsic: only round-off accumulates, ~sqrt(1e5) * eps
    assert np.linalg.norm(R.T @ R - np.eye(3)) <= 1e-12


def test_rk4_leaves_so3_but_lie_methods_do_not():
    rk4 = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), h=0.1, method="rk4", action=ACTION)
    lie = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), h=0.1, method="rkmk4_opt", action=ACTION)
    assert abs(np.linalg.det(rk4.y[-1]) - 1) > 1e-6  # O(h^4) drift, visible
    assert abs(np.linalg.det(lie.y[-1]) - 1) < 1e-14  # round-off


# --- bad input ------------------------------------------------------------------


def test_y0_off_group_names_the_defect():
    R = np.eye(3)
    R[0, 0] = 1.05
    with pytest.raises(ValueError, match=r"\|\|R\^T R - I\|\| = 0\.1"):
        lf.solve(spin, R, (0, 1), h=0.1, action=ACTION)
    sol = lf.solve(spin, R, (0, 1), h=0.1, action=ACTION, check=False)  # opt-out
    assert sol.success


@pytest.mark.parametrize("y0", [np.eye(4), np.ones(4), np.ones((3, 3, 3))])
def test_y0_wrong_shape(y0):
    with pytest.raises(ValueError, match="shape"):
        lf.solve(spin, y0, (0, 1), h=0.1, action=ACTION)


def test_generator_wrong_shape():
    # at the first call a mistake in the generator: it raises (tests/test_newcomer.py);
    # a shape that goes wrong later ends the solve with success=False
    with pytest.raises(ValueError, match=r"shape \(4,\).*needs algebra vectors of shape \(3,\)"):
        lf.solve(lambda t, y: np.zeros(4), np.eye(3), (0, 1), h=0.1, action=ACTION)
    sol = lf.solve(lambda t, y: np.zeros(4 if t > 0.5 else 3), np.eye(3), (0, 1), h=0.1,
                   action=ACTION)
    assert not sol.success and "shape (4,)" in sol.message and "(3,)" in sol.message
    assert sol.outcome is lf.Outcome.GENERATOR_SHAPE and "t = 0.55" in sol.message


@pytest.mark.parametrize("h", [0.0, -0.1, np.nan, np.inf, "x"])
def test_bad_step(h):
    with pytest.raises(ValueError, match="step h"):
        lf.solve(spin, np.eye(3), (0, 1), h=h, action=ACTION)


def test_missing_step():
    with pytest.raises(ValueError, match="step size h"):
        lf.solve(spin, np.eye(3), (0, 1), action=ACTION)


def test_unknown_method_lists_valid_names():
    with pytest.raises(ValueError, match="rkmk4_opt") as info:
        lf.solve(spin, np.eye(3), (0, 1), h=0.1, method="rkmk5", action=ACTION)
    assert "unknown method 'rkmk5'" in str(info.value)


@pytest.mark.parametrize("span", [(0,), (0, 1, 2), ("a", 1), (0, np.inf), 3.0])
def test_bad_span(span):
    with pytest.raises(ValueError, match="t_span"):
        lf.solve(spin, np.eye(3), span, h=0.1, action=ACTION)


def test_missing_action_and_bad_action():
    with pytest.raises(ValueError, match="action"):
        lf.solve(spin, np.eye(3), (0, 1), h=0.1)
    with pytest.raises(TypeError, match="action"):
        lf.solve(spin, np.eye(3), (0, 1), h=0.1, action="SO3")


def test_cayley_needs_a_quadratic_group():
    with pytest.raises(ValueError, match="Cayley"):
        lf.solve(lambda t, y: np.zeros(4), np.eye(2), (0, 1), h=0.1, action=lf.LeftAction(lf.GL(2)),
                 coordinates="cayley")
    with pytest.raises(ValueError, match="exponential map"):
        lf.solve(spin, np.eye(3), (0, 1), h=0.1, action=ACTION, method="cf4", coordinates="cayley")


def test_inconsistent_tableau():
    with pytest.raises(ValueError, match="row sums"):
        lf.ButcherTableau(a=[[0, 0], [0.5, 0]], b=[0.5, 0.5], c=[0, 1], order=2)
    with pytest.raises(ValueError, match="sum to"):
        lf.ButcherTableau(a=[[0, 0], [1, 0]], b=[0.5, 0.6], c=[0, 1], order=1)
    with pytest.raises(ValueError, match="order-3 condition"):
        lf.ButcherTableau(a=[[0, 0], [1, 0]], b=[0.5, 0.5], c=[0, 1], order=3)
    with pytest.raises(ValueError, match="lower triangular"):
        lf.ButcherTableau(a=[[0, 1], [1, 0]], b=[0.5, 0.5], c=[1, 1], order=1)


def nan_after(t_bad):
    def gen(t, y):
        return np.array([np.nan, 0, 0]) if t >= t_bad else np.array([0.0, 0.0, 1.0])
    return gen


def test_nan_generator_stops_with_time_and_keeps_steps():
    sol = lf.solve(nan_after(0.55), np.eye(3), (0, 1), h=0.1, action=ACTION)
    assert not sol.success and sol.status == -1
    assert "NaN" in sol.message and "t = 0.55" in sol.message  # rkmk4 stage at 0.5 + 0.05
    np.testing.assert_allclose(sol.t, np.arange(6) * 0.1, atol=1e-15)
    np.testing.assert_allclose(sol.y[-1], SO3.exp(np.array([0, 0, 0.5])), atol=1e-15)


def test_raising_generator_stops_with_time_and_keeps_steps():
    def gen(t, y):
        if t > 0.31:
            raise ZeroDivisionError("boom")
        return np.array([0.0, 0.0, 1.0])

    sol = lf.solve(gen, np.eye(3), (0, 1), h=0.1, action=ACTION, method="lie_euler")
    assert not sol.success and "ZeroDivisionError: boom" in sol.message and "t = 0.4" in sol.message
    assert len(sol.t) == 5 and sol.t[-1] == pytest.approx(0.4)


def test_methods_table_lists_every_method():
    rows = {r["name"]: r for r in lf.methods()}
    assert {"lie_euler", "rkmk4", "rkmk4_opt", "rkmk6", "cg3", "cf4", "rk4"} <= set(rows)
    assert rows["rkmk4_opt"]["commutators"] == 2 and rows["cf4"]["exponentials"] == 5
    assert rows["cg3"]["exponentials"] == 6 and rows["rkmk6"]["order"] == 6


@pytest.mark.parametrize("shape", [(6,), (4, 6)], ids=["one vector", "a batch"])
def test_linear_combination_matrix_product_equals_the_sum(shape):
    # NumPy stage vectors (more than three) are combined by one matrix product
    from lieflow.methods.base import linear_combination, nonzero

    rng = np.random.default_rng(5)
    row = np.array([0.3, 0.0, -1.2, 0.7, 0.0, 2.5, 0.1])
    vectors = [rng.normal(size=shape) for _ in row]
    expected = sum(c * v for c, v in zip(row, vectors))
    got = linear_combination(row, vectors, nonzero(row))
    assert got.shape == shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)  # round-off of 5 terms


# --- the step-size controller (shared with the compiled path) ------------------------


@pytest.mark.parametrize("method", ["rkmk23", "rkmk45", "rkmk87"])
@pytest.mark.parametrize("tol", [1e-3, 1e-6, 1e-9])
def test_initial_step_is_hairers_heuristic(method, tol):
    # SciPy's select_initial_step is the same heuristic on the embedded ODE; lieflow probes
    # with exp(h0 xi) y0 instead of y0 + h0 y0', a difference of O(h0) in d2 (measured
    # 0.05-0.12% here), while a wrong exponent or factor moves h by far more than 0.5%
    from scipy.integrate._ivp.common import select_initial_step

    from lieflow.control import initial_step
    from lieflow.problem import define

    problem = define(example23.generator, example23.Y0, (0.0, 10.0), method=method, action=ACTION)
    y0, system, m = problem.y0, problem.system(), problem.method
    h = initial_step(system, m, 0.0, y0, system.f(0.0, y0), 10.0, tol, tol, np.inf)

    def embedded(t, z):
        y = z.reshape(3, 3)
        return (SO3.hat(example23.generator(t, y)) @ y).ravel()

    z0 = y0.ravel()
    expected = select_initial_step(embedded, 0.0, z0, 10.0, np.inf, embedded(0.0, z0), 1.0,
                                   m.error_order, tol, tol)
    assert h == pytest.approx(expected, rel=5e-3)
    # bounded by max_step and by the interval
    assert initial_step(system, m, 0.0, y0, system.f(0.0, y0), 10.0, tol, tol, 1e-5) == 1e-5
    assert initial_step(system, m, 0.0, y0, system.f(0.0, y0), 1e-7, tol, tol, np.inf) <= 1e-5


def test_controller_factors():
    from lieflow.control import MAX_FACTOR, MIN_FACTOR, SAFETY
    from lieflow.control import growth as _growth
    from lieflow.control import shrink as _shrink

    k = 5  # an order-4 error estimate
    # Gustafsson's PI form: SAFETY err^(-0.7/k) err_prev^(0.4/k)
    assert _growth(0.25, 0.5, k, False) == pytest.approx(0.9 * 0.25 ** -0.14 * 0.5 ** 0.08, rel=1e-15)
    assert _growth(1.0, 1.0, k, False) == pytest.approx(SAFETY, rel=1e-15)
    assert _growth(1e-30, 1.0, k, False) == MAX_FACTOR  # bounded growth
    assert _growth(1e-30, 1.0, k, True) == 1.0  # none right after a rejection
    assert _growth(0.5, 1.0, k, True) == pytest.approx(0.9 * 0.5 ** -0.14, rel=1e-15)
    assert _shrink(2.0, k) == pytest.approx(0.9 * 2.0 ** -0.2, rel=1e-15)
    assert _shrink(1e12, k) == MIN_FACTOR


# --- the method contract, over the registry -------------------------------------------


@pytest.mark.parametrize("name", sorted(METHODS))
def test_nfev_is_what_the_method_declares(name):
    # every evaluation is counted by System.f; the declared per-step count must match it:
    # steps * fevals, plus the one evaluation that starts a first-same-as-last method
    method = METHODS[name]
    sol = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.1, method=name,
                   action=ACTION)
    assert sol.success and sol.n_steps == 10
    assert sol.nfev == 10 * method.fevals + int(method.fsal)


def test_capabilities_are_consistent_over_the_registry():
    for name, m in METHODS.items():
        assert m.adaptive == (m.error_order is not None), name
        if m.adaptive:  # the drivers pass f0 to every embedded method's step
            assert m.fsal and m.dense_order is not None, name
        assert isinstance(m.fevals, int) and m.fevals >= 1, name


def test_a_subclass_of_an_action_is_accepted():
    class BodyRates(lf.RightAction):
        """A user's own name for the body-frame action."""

    sol = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.1, method="cf4",
                   action=BodyRates(SO3))
    ref = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.1, method="cf4",
                   action=lf.RightAction(SO3))
    np.testing.assert_array_equal(sol.y, ref.y)  # the same arithmetic, bit for bit


def test_step_returns_one_result_type():
    from lieflow.methods import StepResult
    from lieflow.problem import define

    system = define(example23.generator, example23.Y0, (0.0, 1.0), h=0.1,
                               action=ACTION).system()
    for name, m in METHODS.items():
        f0 = system.f(0.0, example23.Y0)
        r = m.step(system, 0.0, example23.Y0, 0.1, f0)
        assert isinstance(r, StepResult), name
        assert (r.error is not None) == m.adaptive and (r.f_new is not None) == m.fsal, name
        # f0 replaces the first stage's evaluation: the same point either way
        np.testing.assert_array_equal(r.y, m.step(system, 0.0, example23.Y0, 0.1).y)


# --- outcomes and results ---------------------------------------------------------------


def test_every_failure_has_a_message_with_the_time():
    from lieflow.outcomes import Outcome

    facts = dict(t=0.25, t_end=0.5, h=1e-17, max_steps=7, who="generator", error="E: x",
                 shape=(4,), group="SO(3)", expected=(3,), count=1, n=2, index=0,
                 when="at t = 0.25", reason="t = 0.25", name="ev", problem="raised E: x")
    for outcome in Outcome:
        if outcome is Outcome.RUNNING:
            continue
        text = outcome.message(**facts)
        assert text.startswith("step failed: ") == (outcome.status == -1), outcome
        if outcome.status == -1:
            assert "0.25" in text, outcome


def test_results_are_built_once():
    import dataclasses

    sol = lf.solve(spin, np.eye(3), (0.0, 1.0), h=0.5, action=ACTION)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.message = "changed"
    assert sol.outcome is lf.Outcome.COMPLETED and sol.success and sol.status == 0


def test_max_steps_and_underflow_name_the_time():
    sol = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), method="rkmk45",
                   action=ACTION, max_steps=5)
    assert sol.outcome is lf.Outcome.MAX_STEPS and not sol.success
    assert f"t = {float(sol.t[-1])!r}" in sol.message and "max_steps = 5" in sol.message

    # at t = 1e10 floats are 1.9e-6 apart: a step of 1e-7 cannot be taken
    sol = lf.solve(spin, np.eye(3), (1e10, 1e10 + 1.0), method="rkmk45", action=ACTION,
                   first_step=1e-7)
    assert sol.outcome is lf.Outcome.STEP_UNDERFLOW and sol.n_steps == 0
    assert "step size 1e-07" in sol.message and "t = 10000000000.0" in sol.message


def test_step_grids_merge_only_the_rounding_of_the_span():
    from lieflow.grid import step_times

    # far from t = 0 the span t1 - t0 is rounded by ~1e-10: no sliver step, no repeated time
    t = step_times(1e6, 1e6 + 0.011, 0.001)
    assert len(t) == 12 and t[-1] == 1e6 + 0.011 and np.diff(t).min() > 0.9e-3
    assert len(step_times(0.0, 10.0, 0.1)) == 101
    # a last step that is really shorter is kept
    t = step_times(0.0, 1.05, 0.1)
    assert len(t) == 12 and t[-1] - t[-2] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="give a larger h"):
        step_times(0.0, 1.0, 1e-9)
