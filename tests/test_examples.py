"""The seed's first-order examples reproduce known values."""

import numpy as np
import pytest

from lieflow.examples import example23, pendulum, rigid_body


def test_pendulum_unit_speed_is_exact():
    sol = pendulum.solve(pendulum.unit_speed, pendulum.S0, (0.0, 10.0), h=0.1, method="rkmk4",
                         action=pendulum.ACTION)
    # a constant generator is integrated exactly: only round-off over 100 steps
    assert np.max(np.abs(sol.y - np.array([pendulum.exact_unit_speed(t) for t in sol.t]))) < 1e-13


def test_pendulum_varying_speed_converges_and_stays_on_circle():
    ref = pendulum.reference(10.0)
    errs = []
    for h in (0.1, 0.05):
        s = pendulum.solve(pendulum.varying_speed, pendulum.S0, (0, 10), h=h, method="rkmk4",
                           action=pendulum.ACTION).y
        errs.append(np.linalg.norm(s[-1] - ref))
        assert np.max(np.abs(np.linalg.norm(s, axis=1) - 1)) < 1e-14  # rotations only
    assert 3.6 < np.log2(errs[0] / errs[1]) < 4.4  # order 4


def test_rigid_body_matches_published_value_and_keeps_casimir():
    sol = rigid_body.run("rkmk6", h=0.05)
    # rkmk6 at h = 0.05 has global error ~1e-10 here; the reference is good to 1e-16
    assert np.linalg.norm(sol.y[-1] - rigid_body.M_AT_10) < 1e-9
    assert np.max(np.abs(np.linalg.norm(sol.y, axis=1) - 1)) < 1e-14


@pytest.mark.parametrize("method,order", [("rkmk4", 4), ("cf4", 4), ("lie_euler", 1)])
def test_rigid_body_energy_error_at_method_order(method, order):
    H0 = rigid_body.energy(rigid_body.M0)
    dH = [np.max(np.abs(rigid_body.energy(rigid_body.run(method, h).y) - H0)) for h in (0.04, 0.02)]
    assert abs(np.log2(dH[0] / dH[1]) - order) < 0.3


def test_example23_rk4_drifts_lie_methods_do_not():
    rows = {(r[0], r[1]): r for r in example23.convergence_table(("rk4", "rkmk4_opt"), hs=(0.05, 0.025))}
    for h in (0.05, 0.025):
        assert rows[("rk4", h)][4] > 1e-9  # |det R - 1| of rk4: O(h^4), visible
        assert rows[("rkmk4_opt", h)][4] < 1e-14  # round-off
    assert abs(rows[("rkmk4_opt", 0.025)][3] - 4) < 0.3  # observed order
