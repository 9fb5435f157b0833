"""The seed's first-order examples reproduce known values; what every example exposes."""

import inspect
import math

import numpy as np
import pytest

from lieflow.examples import example23, pendulum, rigid_body, studies
from lieflow.examples.registry import SIMULATIONS, STUDIES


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


@pytest.mark.parametrize("name", list(STUDIES))
def test_every_study_is_a_study_of_its_module(name):
    study = STUDIES[name]()
    assert isinstance(study, studies.Study)
    assert study.methods == studies.METHODS and len(study.hs) == 4
    assert all(a == 2 * b for a, b in zip(study.hs, study.hs[1:]))  # halving, largest first
    assert "t in [0, " in study.description
    assert STUDIES[name].__module__ == f"lieflow.examples.{name.replace('-', '_')}"


@pytest.mark.parametrize("name", list(SIMULATIONS))
def test_every_simulation_takes_the_command_line_options(name):
    simulate = SIMULATIONS[name]
    assert simulate.__module__ == f"lieflow.examples.{name.replace('-', '_')}"
    params = list(inspect.signature(simulate).parameters)
    assert params == ["t1", "method", "h", "plot"]


def test_convergence_rows_and_table():
    study = studies.Study(final=lambda m, h: h ** 2, truth=lambda: 0.0,
                          error=lambda ref, x: abs(x - ref), methods=("rkmk4",),
                          hs=(0.1, 0.05, 0.025), description="h^2")
    rows = studies.convergence(study)
    assert [r["h"] for r in rows] == [0.1, 0.05, 0.025] and rows[0]["order"] == 4
    assert math.isnan(rows[0]["observed"])
    assert [r["observed"] for r in rows[1:]] == pytest.approx([2.0, 2.0])
    text = studies.format_convergence(study, rows).splitlines()
    assert text[0] == "h^2" and text[1].split() == ["method", "order", "h", "error", "observed"]
    assert text[3].split() == ["rkmk4", "4", "0.1", "1.00e-02"] and text[4].endswith("2.00")


def test_slopes_are_the_observed_orders():
    first, second = studies.slopes([0.2, 0.1], [8e-4, 5e-5])
    assert math.isnan(first) and second == pytest.approx(4.0)


def test_example_main_takes_its_defaults_from_simulate():
    seen = {}

    def simulate(t1=3.0, method=None, h=0.5, plot=None):
        seen.update(t1=t1, method=method, h=h, plot=plot)

    studies.example_main([], simulate, "Title.\n\nMore.")
    assert seen == {"t1": 3.0, "method": None, "h": 0.5, "plot": None}
    studies.example_main(["--h", "0.25", "--method", "cf4", "--plot", "x.png"], simulate, "T.")
    assert seen == {"t1": 3.0, "method": "cf4", "h": 0.25, "plot": "x.png"}


def test_pendulum_simulate_reports_against_the_reference(capsys):
    pendulum.simulate(t1=2.0, method="rkmk4", h=0.1)
    out = capsys.readouterr().out
    assert "method rkmk4, 20 steps to t = 2" in out and "error against DOP853" in out
