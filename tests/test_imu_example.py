"""lieflow.examples.imu: the analytic flight, its IMU samples and ``lieflow simulate imu``."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import lieflow as lf
from lieflow import cli
from lieflow.examples import imu

from convergence import assert_order, log_slope

T = np.linspace(0.0, 60.0, 37)


def test_derivatives_are_those_of_the_analytic_flight():
    """Central differences (step 1e-4 s: truncation ~1e-8 relative, round-off ~1e-12 / 1e-4)
    of the pose give the velocity, the acceleration and the body rates."""
    e = 1e-4
    for k, tol in ((1, 1e-6), (2, 1e-6)):
        fd = (imu.position(T + e, k - 1) - imu.position(T - e, k - 1)) / (2 * e)
        np.testing.assert_allclose(imu.position(T, k), fd, rtol=0, atol=tol)
    R = imu.attitude(T)
    R_dot = (imu.attitude(T + e) - imu.attitude(T - e)) / (2 * e)
    body = lf.SO3.vee(np.swapaxes(R, -1, -2) @ R_dot)  # R' = R hat(w)
    np.testing.assert_allclose(imu.body_rates(T), body, rtol=0, atol=1e-8)
    # a = R^T (p'' - g): at rest it would read +9.80665 up; here its world image is p'' - g
    a_world = np.einsum("kij,kj->ki", R, imu.specific_force(T))
    np.testing.assert_allclose(a_world, imu.position(T, 2) - np.array(lf.navigation.GRAVITY),
                               rtol=0, atol=1e-13)


def test_integrating_the_analytic_inputs_reproduces_the_analytic_pose():
    """The continuous rates and specific force (no sampling) through lf.solve: rkmk4
    converges to the analytic pose at order 4, to 1e-10 m at h = 0.01."""
    def generator(t, y):
        tt = np.array([t])
        return lf.navigation.navigation_generator(y, imu.body_rates(tt)[0],
                                                  imu.specific_force(tt)[0],
                                                  np.array(lf.navigation.GRAVITY))

    y0 = imu.truth(np.zeros(1))[0]
    t1 = 10.0
    hs, position, attitude = [0.04, 0.02, 0.01], [], []
    for h in hs:
        sol = lf.solve(generator, y0, (0.0, t1), h=h, action=lf.RightAction(lf.SE23))
        dp, dR = imu.errors(sol.y[-1:], imu.truth(np.array([t1])))
        position.append(dp[0])
        attitude.append(dR[0])
    assert_order(log_slope(hs, position), 4, "position", position)
    assert_order(log_slope(hs, attitude), 4, "attitude", attitude)
    assert position[-1] < 1e-10 and attitude[-1] < 1e-13  # measured 1.3e-11 m, 6.4e-15 rad


def test_the_sampled_flight_errors_fall_as_the_interpolations_allow():
    """Noiseless samples at 50 to 400 Hz: rkmk4 on linearly interpolated samples has the
    interpolation's O(dt^2) in position and attitude, the exact ZOH step O(dt)."""
    hs = [0.02, 0.01, 0.005, 0.0025]
    linear, zoh = [], []
    for h in hs:
        samples = imu.imu_samples(4.0, h)
        reference = imu.truth(samples.t[-1:])
        y0 = imu.truth(samples.t[:1])[0]
        linear.append(imu.errors(samples.dead_reckon(y0).y[-1:], reference))
        zoh.append(imu.errors(samples.exact_zoh(y0).y[-1:], reference))
    for what, i in (("position", 0), ("attitude", 1)):
        assert_order(log_slope(hs, [e[i][0] for e in linear]), 2, f"linear {what}", linear)
        assert_order(log_slope(hs, [e[i][0] for e in zoh]), 1, f"zoh {what}", zoh)


def test_simulate_imu_writes_the_figure_and_the_summary(tmp_path, capsys):
    plot = tmp_path / "run.png"
    assert cli.main(["simulate", "imu", "--t1", "2", "--h", "0.01", "--method", "rkmk4",
                     "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out
    assert "201 samples at 100 Hz over 2 s" in printed
    assert plot.stat().st_size > 10_000
    summary = json.loads((tmp_path / "run.json").read_text())
    assert summary["settings"]["rate_hz"] == 100 and summary["settings"]["samples"] == 201
    runs = {r["run"]: r for r in summary["runs"]}
    assert set(runs) == {"rkmk4 (linear)", "exact zoh"}
    with open(tmp_path / "run.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["run"] for r in rows] == list(runs)
    assert float(rows[0]["final_position_error_m"]) == runs["rkmk4 (linear)"][
        "final_position_error_m"]
    # noiseless 100 Hz over 2 s: rkmk4 on linear interpolation is far better than the hold
    # (measured 2.1e-6 m against 4.8e-3 m)
    assert runs["rkmk4 (linear)"]["final_position_error_m"] < 1e-5
    assert runs["exact zoh"]["final_position_error_m"] > 1e3 * runs["rkmk4 (linear)"][
        "final_position_error_m"]


def test_noise_and_bias_enter_the_samples():
    clean = imu.imu_samples(1.0, 0.01)
    noisy = imu.imu_samples(1.0, 0.01, noise=True, seed=3)
    again = imu.imu_samples(1.0, 0.01, noise=True, seed=3)
    np.testing.assert_array_equal(noisy.gyro, again.gyro)  # seeded
    # 101 samples of standard deviation GYRO_NOISE: the sample deviation within 25%
    assert np.std(noisy.gyro - clean.gyro) == pytest.approx(imu.GYRO_NOISE, rel=0.25)
    assert np.std(noisy.accel - clean.accel) == pytest.approx(imu.ACCEL_NOISE, rel=0.25)
    biased = imu.imu_samples(1.0, 0.01, bias=True)
    np.testing.assert_allclose(biased.accel - clean.accel, np.tile(imu.ACCEL_BIAS, (101, 1)),
                               rtol=0, atol=1e-13)
    # an unknown accelerometer bias b displaces the position by about |b| t^2 / 2
    y0 = imu.truth(np.zeros(1))[0]
    dp, _ = imu.errors(biased.dead_reckon(y0).y[-1:], imu.truth(np.ones(1)))
    assert dp[0] == pytest.approx(0.5 * np.linalg.norm(imu.ACCEL_BIAS), rel=0.05)


def test_a_sample_interval_that_does_not_divide_the_span_is_refused():
    with pytest.raises(ValueError, match="must divide t1"):
        imu.imu_samples(1.0, 0.3)


def test_propagated_uncertainty_matches_monte_carlo():
    samples = imu.imu_samples(5.0, 0.01)
    n = 400
    study = imu.uncertainty(samples, imu.truth(samples.t[:1])[0], n, seed=3)
    row = imu.uncertainty_summary(study)
    # the Monte Carlo mean square of a Gaussian error in 3 dimensions has relative standard
    # deviation at most sqrt(2 / n) = 7% (one dimension dominating); its root, half that:
    # 4 standard deviations are 14%
    assert abs(row["position_rms_ratio"] - 1) < 0.14
    assert abs(row["attitude_rms_ratio"] - 1) < 0.14
    assert study["position_deviation"].shape == (n, len(samples.t))
    # the same seed draws the same runs
    again = imu.uncertainty(samples, imu.truth(samples.t[:1])[0], 5, seed=3)
    np.testing.assert_array_equal(again["position_deviation"], study["position_deviation"][:5])
