"""The seed's aircraft: Example 2 (multirotor on SE(3)) and Example 24 (sUAV in momentum form).

Orders are fitted against SciPy DOP853 (rtol = atol = 1e-13) on the embedded system
(pose as 16 numbers, body velocity as 6), over the hover-to-turn transition, where the
controller's references vary in time.
"""

import numpy as np
import pytest

import lieflow as lf
from lieflow.examples import multirotor as mr
from lieflow.examples import suav

from test_second_order import ORDER_METHODS, method_id, observed_order, order_of

#: The hover-to-turn transition: from hover one second before its centre the references
#: (attitude, rates, climb) sweep from 12% to 88% of the turn, so the field varies in t.
T0, T1 = mr.T_TURN - 1.0, mr.T_TURN + 1.0
Q0, V0 = mr.Q0, mr.V0
#: Steps over [T0, T1]: in the asymptotic range for each order (RKMK6's slope approaches 6
#: from above here, so it needs the finest steps), and above the reference's accuracy.
NS = {1: 192, 3: 24, 4: 24, 6: 16}
#: The reference agrees with rkmk6 at h = 2/512 to 1e-14 on this window.
FLOOR = 1e-12


@pytest.fixture(scope="module")
def reference():
    return mr.reference_solution(T1, T0, Q0, V0)


def test_ad_transpose_is_the_rigid_body_law():
    """ERRATA 11: ad_v^T (m rho, J omega) = (-omega x m rho, -omega x J omega)."""
    v = np.array([0.3, -1.2, 0.7, 0.4, 0.9, -0.5])
    rho, omega = v[:3], v[3:]
    m, J = mr.MASS, mr.INERTIA_ROT
    expected = np.concatenate([-np.cross(omega, m * rho), -np.cross(omega, J * omega)])
    np.testing.assert_allclose(lf.SE3.ad(v).T @ (mr.INERTIA * v), expected, atol=1e-14)


@pytest.mark.parametrize("formulation", ["semidirect", "direct"])
@pytest.mark.parametrize("method", ORDER_METHODS, ids=method_id)
def test_order_on_the_multirotor(method, formulation, reference):
    p = order_of(method)
    ns = NS[p] * 2 ** np.arange(3 if p == 1 else 4)
    slope, errors = observed_order(
        lambda n: mr.run(method, (T1 - T0) / n, T1, formulation, T0, Q0, V0), reference, ns, FLOOR)
    assert abs(slope - p) < 0.3, f"slope {slope:.2f}, errors {errors}"


@pytest.mark.parametrize("method", ["rkmk4_opt", "cf4"])
def test_momentum_form_reproduces_the_multirotor(method, reference):
    """Two formulations, one trajectory: they differ by the integration error, O(h^4)."""
    gaps, errors = [], []
    for n in (25, 50):
        a = suav.run(method, (T1 - T0) / n, T1, T0, Q0, V0)
        b = mr.run(method, (T1 - T0) / n, T1, "semidirect", T0, Q0, V0)
        gaps.append(max(suav.agreement(a, b)))
        errors.append(max(mr.pose_error(reference.g[-1], a.g[-1])))
    assert 3.6 < np.log2(gaps[0] / gaps[1]) < 4.4, gaps
    assert gaps[-1] < 5e-7 and errors[-1] < 5e-7  # the integration error at h = 0.04


def test_seed_generator_without_the_correction_is_wrong(reference):
    """ERRATA 10: with b = F (the seed's mu' = ad_{-a} mu + b read literally) the flight
    departs from the physics by far more than the integration error."""
    def naive(t, y):
        x, mu = suav.BUNDLE.unpack(y)
        a = mu / suav.INERTIA
        return suav.BUNDLE.join(a, mr.force(t, x, a))

    y = lf.solve(naive, suav.BUNDLE.pack(Q0, mr.INERTIA * V0), (T0, T1), h=0.02,
                 action=suav.BUNDLE.action).y[-1]
    wrong = max(mr.pose_error(reference.g[-1], suav.BUNDLE.unpack(y)[0]))
    right = max(mr.pose_error(reference.g[-1], suav.run("rkmk4", 0.02, T1, T0, Q0, V0).g[-1]))
    assert right < 1e-8 and wrong > 1e-3


def test_flight_plan_hover_then_climbing_turn():
    sol = mr.run("rkmk4_opt", 0.05, 25.0)
    p, speed = sol.g[:, :3, 3], np.linalg.norm(sol.w[:, :3], axis=1)
    hover = sol.t <= 1.5
    assert np.max(np.abs(p[hover] - mr.Q0[:3, 3])) < 1e-3  # holds its place before the turn
    late = sol.t >= 18.0  # transients of the turn entry have settled
    climb = np.diff(-p[late, 2]) / np.diff(sol.t[late])
    np.testing.assert_allclose(climb, mr.CLIMB, atol=0.02)  # the altitude loop tracks 1 m/s
    # steady speed from the drag balance, to the accuracy of that estimate (small angles)
    np.testing.assert_allclose(speed[late], np.hypot(mr.SPEED, mr.CLIMB), rtol=0.1)
    yaw = np.unwrap(mr.euler_angles(sol.g[late, :3, :3])[2])
    np.testing.assert_allclose(np.diff(yaw) / np.diff(sol.t[late]), mr.YAW_RATE, rtol=0.02)
    R = sol.g[:, :3, :3]
    assert np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3))) < 1e-13  # on SE(3) throughout


@pytest.mark.parametrize("module", [mr, suav])
def test_example_main_prints_and_plots(module, tmp_path, capsys):
    png = tmp_path / "flight.png"
    module.main(["--t1", "4", "--h", "0.05", "--method", "rkmk4_opt", "--plot", str(png)])
    out = capsys.readouterr().out
    assert "error against DOP853" in out and png.stat().st_size > 20_000


def test_draw_flight_is_a_3d_path_beside_the_attitude(tmp_path, capsys):
    png = tmp_path / "flight.png"
    fig = mr.draw_flight(mr.run("rkmk4_opt", 0.1, 2.0), png, "title")
    assert [ax.name for ax in fig.axes] == ["3d", "rectilinear"]
    assert len(fig.axes[1].get_lines()) == 3  # roll, pitch, yaw
    assert capsys.readouterr().out == f"wrote {png}\n" and png.stat().st_size > 10_000
