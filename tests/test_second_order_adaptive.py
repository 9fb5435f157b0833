"""Adaptive steps, dense output and events for second-order systems on TG."""

import numpy as np
import pytest

import lieflow as lf
from lieflow.examples import heavy_top, pendulum2

from convergence import log_slope


@pytest.mark.slow
def test_tolerance_proportionality_on_the_heavy_top():
    ref = heavy_top.reference_solution()
    R_ref = ref.g[-1]
    tols = 10.0 ** -np.arange(5, 12, 2)
    errors = []
    for tol in tols:
        sol = lf.solve_second_order(heavy_top.accel, heavy_top.R0, heavy_top.W0, (0, heavy_top.T1),
                                    group=lf.SO3, method="rkmk45", rtol=tol, atol=tol)
        assert sol.success, sol.message
        errors.append(np.linalg.norm(sol.g[-1] - R_ref))
    slope = log_slope(tols, errors)
    assert 0.85 < slope < 1.25, (slope, errors)  # error proportional to the tolerance


def ground_fall(t, q, v):
    """Gravity only, no rotation: body acceleration R^T g e_z (NED, z down)."""
    return np.concatenate([q[:3, :3].T @ np.array([0.0, 0.0, 9.81]), np.zeros(3)])


def test_multirotor_touching_the_ground():
    def ground(t, q, v):  # NED: the ground is z = 0, the vehicle starts at z = -10
        return q[2, 3]

    ground.terminal = True
    q0 = lf.SE3.exp(np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0]))
    sol = lf.solve_second_order(ground_fall, q0, np.zeros(6), (0.0, 5.0), group=lf.SE3,
                                method="rkmk45", rtol=1e-10, atol=1e-12, events=ground,
                                dense_output=True)
    t_hit = np.sqrt(2 * 10.0 / 9.81)  # free fall from 10 m
    assert sol.status == 1 and sol.t[-1] == pytest.approx(t_hit, abs=1e-10)
    assert sol.t_events[0][0] == pytest.approx(t_hit, abs=1e-10)
    assert abs(sol.g_events[0][0][2, 3]) < 1e-10 and sol.w_events[0].shape == (1, 6)
    g, w = sol.sol(0.5 * t_hit)  # dense output as (g, w), on SE(3)
    assert g[2, 3] == pytest.approx(-10 + 9.81 * (0.5 * t_hit) ** 2 / 2, abs=1e-10)
    lf.SE3.check(g, 1e-13)


def test_pendulum_passing_the_bottom():
    def bottom(t, R, w):  # theta = 0: sin theta = R[1, 0] changes sign
        return R[1, 0]

    sol = lf.solve_second_order(pendulum2.accel, lf.SO2.exp(np.array([pendulum2.THETA0])),
                                np.zeros(1), (0.0, 10.0), group=lf.SO2, method="rkmk87",
                                rtol=1e-11, atol=1e-12, events=bottom)
    # released from rest: it passes the bottom at T/4, 3T/4, ... of the exact period
    period = pendulum2.exact_period()
    expected = period * (0.25 + 0.5 * np.arange(len(sol.t_events[0])))
    assert len(expected) >= 5
    np.testing.assert_allclose(sol.t_events[0], expected, atol=1e-9)
