"""Adaptive steps, dense output on the manifold, t_eval and events."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lieflow as lf
from lieflow.examples import example23, pendulum

from convergence import log_slope
from lieflow.methods import METHODS

ADAPTIVE = ["rkmk45", "rkmk23", "rkmk87", "cf43"]
#: every method with a continuous extension: the embedded pairs' own, and the cubic
#: Hermite extension of the fixed-step methods (all but the extrinsic rk4)
DENSE = sorted(name for name, m in METHODS.items() if m.dense_order is not None)
ACTION = example23.ACTION


def ex23(method, tol, **kw):
    return lf.solve(example23.generator, example23.Y0, (0.0, 10.0), method=method, action=ACTION,
                    rtol=tol, atol=tol, **kw)


@pytest.mark.parametrize("method", ADAPTIVE)
def test_tolerance_proportionality_over_six_decades(method):
    tols = 10.0 ** -np.arange(4, 11, 2) if method != "rkmk23" else 10.0 ** -np.arange(3, 10, 2)
    R = example23.reference()
    errors = []
    for tol in tols:
        sol = ex23(method, tol)
        assert sol.success, sol.message
        errors.append(example23.error(R, sol.y[-1]))
    slope = log_slope(tols, errors)
    # error proportional to tolerance: slope 1 (a controller with a wrong exponent
    # gives p/(p+1) or so); the global error, a sum of local errors over 10^2-10^4
    # steps, stays within a factor 30 of the tolerance
    # (8th-order pairs over-deliver at tight tolerances: 1.2 for rkmk87, as for DOP853)
    assert 0.85 < slope < 1.25, (slope, errors)
    assert np.all(np.array(errors) / tols < 30) and np.all(np.array(errors) / tols > 1e-2), errors


@pytest.mark.parametrize("method", ADAPTIVE)
def test_dense_output_on_manifold_and_through_the_steps(method):
    sol = ex23(method, 1e-8, dense_output=True)
    np.testing.assert_allclose(sol.sol(sol.t), sol.y, rtol=0, atol=1e-14)  # same points
    t = np.linspace(0, 10, 997)
    R = sol.sol(t)
    assert R.shape == (997, 3, 3)
    defect = np.linalg.norm(np.swapaxes(R, 1, 2) @ R - np.eye(3), axis=(1, 2))
    assert defect.max() < 1e-13  # exp of an algebra element: orthogonal to round-off
    assert sol.sol(3.3).shape == (3, 3)


def single_step_interpolation_error(method, h, theta=0.5):
    """|sol.sol(theta h) - y(theta h)| after one step from the exact y0."""
    sol = lf.solve(example23.generator, example23.Y0, (0.0, h), h=h, method=method, action=ACTION,
                   dense_output=True)
    ref = solve_ivp(example23.vector_field, (0, h), example23.Y0.ravel(), method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=True).sol(theta * h).reshape(3, 3)
    return np.linalg.norm(sol.sol(theta * h) - ref)


def test_every_intrinsic_method_has_a_continuous_extension():
    assert set(METHODS) - set(DENSE) == {"rk4"}


@pytest.mark.parametrize("method", DENSE)
def test_interpolation_error_has_the_order_of_the_continuous_extension(method):
    q = lf.get_method(method).dense_order
    # steps where h |xi| (|xi| ~ 5 here) is small enough to be asymptotic, and the
    # errors stay above the reference's ~1e-14
    hs = np.array([0.01, 0.005, 0.0025]) if q < 6 else np.array([0.16, 0.08, 0.04])
    errs = np.array([single_step_interpolation_error(method, h) for h in hs])
    slope = log_slope(hs, errs)
    # local interpolation error O(h^(q+1)) for an extension of order q
    assert abs(slope - (q + 1)) < 0.4, (slope, errs)


def test_t_eval_returns_exactly_those_times():
    t_eval = np.linspace(0, 10, 11)
    sol = ex23("rkmk45", 1e-9, t_eval=t_eval)
    np.testing.assert_array_equal(sol.t, t_eval)
    assert example23.error(example23.reference(), sol.y[-1]) < 1e-8


def test_fixed_step_calls_with_embedded_methods_still_work():
    sol = lf.solve(example23.generator, example23.Y0, (0, 1), h=0.01, method="rkmk45", action=ACTION)
    assert sol.success and len(sol.t) == 101
    assert sol.nfev == 1 + 6 * 100  # first-same-as-last: six new evaluations per step


# --- events -----------------------------------------------------------------------

def vertical(t, s):
    """The pendulum passes the vertical: x = 0 on S^1."""
    return s[0]


def test_events_located_to_1e10_against_a_fine_reference():
    sol = lf.solve(pendulum.varying_speed, pendulum.S0, (0.0, 20.0), method="rkmk45",
                   action=pendulum.ACTION, rtol=1e-10, atol=1e-12, events=vertical)

    def rhs(t, s):
        w = pendulum.varying_speed(t, s)[0]
        return [-w * s[1], w * s[0]]

    ref = solve_ivp(rhs, (0, 20), pendulum.S0, method="DOP853", rtol=1e-13, atol=1e-13, events=vertical)
    assert len(sol.t_events[0]) == len(ref.t_events[0]) >= 3
    np.testing.assert_allclose(sol.t_events[0], ref.t_events[0], rtol=0, atol=1e-10)
    ys = sol.y_events[0]
    np.testing.assert_allclose(np.linalg.norm(ys, axis=1), 1.0, atol=1e-14)  # on S^1
    np.testing.assert_allclose(ys[:, 0], 0.0, atol=1e-12)  # at the zero


def test_terminal_and_direction():
    def up(t, s):
        return s[1]

    up.terminal, up.direction = True, 1.0
    # a constant speed is integrated exactly, so steps grow without bound: cap them, or
    # two crossings could fall inside one step (as with SciPy)
    sol = lf.solve(pendulum.unit_speed, np.array([0.0, -1.0]), (0.0, 20.0), method="rkmk45",
                   action=pendulum.ACTION, rtol=1e-10, atol=1e-12, events=up, max_step=0.5)
    # starts at the bottom-left going up: y crosses 0 upward at t = pi/2 (x = 1)
    assert sol.status == 1 and sol.success
    assert sol.t[-1] == pytest.approx(np.pi / 2, abs=1e-10)
    np.testing.assert_allclose(sol.y[-1], [1.0, 0.0], atol=1e-10)

    def down(t, s):
        return s[1]

    down.direction = -1.0
    sol = lf.solve(pendulum.unit_speed, np.array([0.0, -1.0]), (0.0, 20.0), method="rkmk45",
                   action=pendulum.ACTION, rtol=1e-10, atol=1e-12, events=down, max_step=0.5)
    # downward crossings at 3 pi/2 + 2 pi k
    np.testing.assert_allclose(sol.t_events[0], 1.5 * np.pi + 2 * np.pi * np.arange(3), atol=1e-9)


def test_backward_integration_with_events():
    def bottom(t, s):  # angle 0 on S^1
        return s[1]

    sol = lf.solve(pendulum.unit_speed, np.array([1.0, 0.0]), (0.0, -7.0), method="rkmk87",
                   action=pendulum.ACTION, rtol=1e-11, atol=1e-12, events=bottom, dense_output=True,
                   max_step=0.5)
    assert sol.success and np.all(np.diff(sol.t) < 0)
    # rotating backward from angle 0: y = sin(t) vanishes at t = -pi, -2 pi
    np.testing.assert_allclose(sol.t_events[0], [-np.pi, -2 * np.pi], atol=1e-10)
    np.testing.assert_allclose(sol.sol(-1.0), [np.cos(1.0), -np.sin(1.0)], atol=1e-10)


# --- failures --------------------------------------------------------------------

def test_max_steps_reached_keeps_steps():
    sol = ex23("rkmk45", 1e-8, max_steps=20)
    assert not sol.success and sol.status == -1 and "max_steps = 20" in sol.message
    assert 5 < len(sol.t) <= 21 and sol.t[-1] < 10
    np.testing.assert_array_equal(sol.y[0], example23.Y0)


def test_step_below_float_spacing_fails_cleanly():
    rng = np.random.default_rng(0)

    def noisy(t, y):  # past t = 1.5, noise of size 1e12: no step passes the error test
        return np.array([0.0, 0.0, 1.0 + (1e12 * rng.standard_normal() if t > 1.5 else 0.0)])

    sol = lf.solve(noisy, np.eye(3), (1.0, 3.0), method="rkmk45", action=ACTION, rtol=1e-6, atol=1e-9)
    assert not sol.success and sol.status == -1 and "spacing of floats" in sol.message
    assert 1.4 < sol.t[-1] <= 1.5 and len(sol.t) > 2  # the accepted steps are kept
    np.testing.assert_allclose(sol.y[-1], lf.SO3.exp(np.array([0, 0, sol.t[-1] - 1.0])), atol=1e-12)


def test_nan_generator_in_adaptive_solve_keeps_accepted_steps():
    def gen(t, y):
        return example23.generator(t, y) if t < 2.0 else np.full(3, np.nan)

    sol = lf.solve(gen, example23.Y0, (0, 10), method="rkmk45", action=ACTION, rtol=1e-8, atol=1e-8)
    assert not sol.success and "NaN" in sol.message and "t = 2" in sol.message
    assert sol.t[-1] < 2.0 and len(sol.t) > 10


def test_bad_adaptive_input():
    with pytest.raises(ValueError, match="no error estimate"):
        lf.solve(pendulum.unit_speed, pendulum.S0, (0, 1), method="rkmk4", action=pendulum.ACTION)
    with pytest.raises(ValueError, match="continuous extension"):  # rk4: extrinsic, none
        lf.solve(pendulum.unit_speed, pendulum.S0, (0, 1), h=0.1, method="rk4",
                 action=pendulum.ACTION, dense_output=True)
    with pytest.raises(ValueError, match="rtol"):
        lf.solve(pendulum.unit_speed, pendulum.S0, (0, 1), method="rkmk45", action=pendulum.ACTION, rtol=0)
    with pytest.raises(ValueError, match="t_eval"):
        lf.solve(pendulum.unit_speed, pendulum.S0, (0, 1), method="rkmk45", action=pendulum.ACTION,
                 t_eval=[0.5, 2.0])
    with pytest.raises(ValueError, match="sorted"):
        lf.solve(pendulum.unit_speed, pendulum.S0, (0, 1), method="rkmk45", action=pendulum.ACTION,
                 t_eval=[0.5, 0.2])


@pytest.mark.parametrize("method", ["rkmk4", "rkmk4_opt", "cf4", "cg3", "rkmk6"])
def test_fixed_steps_have_dense_output_events_and_t_eval(method):
    # fixed steps, as SciPy users expect: points on SO(3) between the steps, event times
    # to the interpolant's accuracy, one extra generator evaluation per step for it
    stop = lambda t, y: y[0, 0] - 0.6  # noqa: E731
    t_eval = np.linspace(0.0, 2.0, 9)
    sol = lf.solve(example23.generator, example23.Y0, (0.0, 2.0), h=0.01, method=method,
                   action=ACTION, dense_output=True, events=stop, t_eval=t_eval)
    ref = lf.solve(example23.generator, example23.Y0, (0.0, 2.0), method="rkmk87", rtol=1e-12,
                   atol=1e-12, action=ACTION, dense_output=True, events=stop)
    assert sol.success and np.array_equal(sol.t, t_eval)
    m = lf.get_method(method)
    assert sol.nfev == 200 * m.fevals + 200  # the steps, then one evaluation per interpolant
    inside = sol.sol(np.linspace(0.003, 1.997, 50))
    defect = np.abs(np.swapaxes(inside, -1, -2) @ inside - np.eye(3)).max()
    assert defect < 1e-14  # on the manifold to round-off
    assert len(sol.t_events[0]) == len(ref.t_events[0]) >= 1
    # the global error of a 4th-order method at h = 0.01 here is ~1e-7 (3rd order: 1e-5)
    tol = 2e-5 if m.order < 4 else 1e-6
    np.testing.assert_allclose(sol.t_events[0], ref.t_events[0], rtol=0, atol=tol)
