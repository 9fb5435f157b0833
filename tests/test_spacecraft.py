"""The spacecraft example (``lieflow.examples.spacecraft``): invariants, S^3 against SO(3),
the closed-form flip period, the gravity-gradient torque against SciPy, ``|q|`` over a long
run, the compiled path and the command line."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lieflow as lf
from lieflow import cli
from lieflow.examples import free_rigid_body, spacecraft as sc
from lieflow.examples.studies import convergence

H, T1 = 0.01, 100.0  # rkmk4 at h = 0.01 over 100 s: 5.7 periods, 11 flips of w_2


@pytest.fixture(scope="module")
def free():
    """The torque-free runs, rkmk4, h = 0.01, t in [0, 100], on S^3 and on SO(3)."""
    return {group: sc.run(group, "rkmk4", H, T1) for group in sc.GROUPS}


def max_relative_drift(values):
    return float(np.max(sc.relative_drift(values)))


def test_closed_form_period():
    # 4 K(k) / lambda for I = diag(10, 20, 30), w0 = (0.1, 2, 0.05): L^2 < 2E I2
    assert sc.PERIOD == pytest.approx(17.565501029999343, rel=1e-14)
    # the other case (L^2 > 2E I2) reproduces free_rigid_body's Landau-Lifshitz period
    assert sc.closed_form_period(free_rigid_body.INERTIA, free_rigid_body.W0) == pytest.approx(
        free_rigid_body.PERIOD, rel=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("group", sc.GROUPS)
def test_torque_free_conserves_energy_and_momentum_to_the_method_error(free, group):
    sol = free[group]
    assert sol.success and len(sol.t) == 10001
    # rkmk4's global error at h = 0.01 over 100 s: measured 1.7e-10 (E), 8.4e-11 (|L|)
    assert max_relative_drift(sc.energy(sol)) < 1e-9
    assert max_relative_drift(sc.momentum_norm(sol)) < 1e-9


@pytest.mark.slow
def test_the_drift_is_fourth_order():
    coarse = sc.run("S3", "rkmk4", 2 * H, T1)
    fine = sc.run("S3", "rkmk4", H, T1)
    for invariant in (sc.energy, sc.momentum_norm):
        ratio = max_relative_drift(invariant(coarse)) / max_relative_drift(invariant(fine))
        assert 3.5 < np.log2(ratio) < 5.0  # measured 4.5: order 4, not yet asymptotic


@pytest.mark.slow
def test_s3_and_so3_agree_through_to_matrix(free):
    q, R = free["S3"], free["SO3"]
    # the same algebra increments: round-off only (measured 4.6e-14 and 0)
    assert np.max(np.linalg.norm(lf.S3.to_matrix(q.g) - R.g, axis=(-2, -1))) < 1e-12
    assert np.max(np.abs(q.w - R.w)) < 1e-12


@pytest.mark.slow
def test_euler_angles_rebuild_the_attitude(free):
    for sol in free.values():
        angles = sc.euler_angles(sol)
        assert angles.shape == (len(sol.t), 3)
        rebuilt = Rotation.from_euler("ZYX", angles).as_matrix()
        assert np.max(np.abs(rebuilt - sc.as_matrix(sol.g))) < 1e-12  # round-off of SciPy's round trip


@pytest.mark.parametrize("group", sc.GROUPS)
def test_measured_period_matches_the_closed_form(group):
    sol = sc.run(group, "rkmk87", None, 60.0, rtol=1e-12, atol=1e-12, events=sc.RATE_CROSSING)
    assert sol.success and len(sc.rate_crossings(sol)) == 3
    # events on the dense output at tol 1e-12: measured 4e-14 relative
    assert abs(sc.measured_period(sol) / sc.PERIOD - 1) < 1e-8


@pytest.mark.slow
def test_period_from_fixed_steps_without_events(free):
    # crossings by cubic Hermite between the samples: 1.4e-10 relative at h = 0.01
    assert free["S3"].t_events is None
    assert abs(sc.measured_period(free["S3"]) / sc.PERIOD - 1) < 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("group", sc.GROUPS)
def test_gravity_gradient_agrees_with_scipy_on_the_embedding(free, group):
    sol = sc.run(group, "rkmk4", H, T1, torque="gravity-gradient")
    ref = sc.reference_solution(T1, torque="gravity-gradient", group=group)
    # rkmk4's error at h = 0.01 (1.7e-8 rad, as in the torque-free case)
    assert sc.attitude_error(ref.g[-1], sol.g[-1]) < 1e-7
    assert np.linalg.norm(ref.w[-1] - sol.w[-1]) < 1e-7
    # and the torque is felt (4.5e-5 rad from the free motion), so the test tells them apart
    assert sc.attitude_error(free[group].g[-1], sol.g[-1]) > 1e-5
    assert max_relative_drift(sc.energy(sol)) > 1e-8  # 3e-8: not conserved


@pytest.mark.slow
def test_unit_quaternion_stays_unit_over_a_long_run():
    sol = sc.run("S3", "rkmk4", 0.05, 1000.0)  # 2e4 steps, 57 periods
    assert sol.success and sc.unit_defect(sol) < 1e-13  # measured 7.8e-15: round-off


@pytest.mark.slow
@pytest.mark.parametrize("group", sc.GROUPS)
@pytest.mark.parametrize("torque", sc.ACCELS)
def test_compiled_path_traces_both_torques(group, torque):
    pytest.importorskip("jax")
    from lieflow import jax_runtime

    jax_runtime.setup()  # float64, to compare with NumPy at round-off
    numpy = sc.run(group, "rkmk4", H, 20.0, torque)
    jax = sc.run(group, "rkmk4", H, 20.0, torque, backend="jax")
    # the same steps, other round-off (measured 4e-13 rad, 3e-12 rad/s)
    assert sc.attitude_error(numpy.g[-1], np.asarray(jax.g[-1])) < 1e-11
    assert np.max(np.abs(numpy.w - np.asarray(jax.w))) < 1e-10


@pytest.mark.slow
def test_convergence_study_is_fourth_order_for_rkmk4():
    rows = convergence(sc.study(), ["rkmk4"])
    assert abs(rows[-1]["observed"] - 4) < 0.3  # measured 4.06


def test_command_line_exit_status():
    done = subprocess.run([sys.executable, "-m", "lieflow", "simulate", "spacecraft", "--t1", "20"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "closed form 17.56550103" in done.stdout and "max | |q| - 1 |" in done.stdout


def test_command_line_plot(tmp_path, capsys):
    plot = tmp_path / "spacecraft.png"
    assert cli.main(["simulate", "spacecraft", "--t1", "20", "--h", "0.02", "--plot", str(plot)]) == 0
    assert f"wrote {plot}" in capsys.readouterr().out
    assert plot.stat().st_size > 10_000  # three panels of curves


def test_module_main_takes_the_group(capsys):
    sc.main(["--group", "SO3", "--t1", "5", "--method", "rkmk45", "--h", "0.05"])
    printed = capsys.readouterr().out
    assert "on SO(3), t in [0, 5]" in printed and "max ||R^T R - I||" in printed
