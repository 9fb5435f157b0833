"""Inertial dead reckoning on SE_2(3): a climbing figure-eight flown from IMU samples.

A synthetic flight with an analytic pose: the position ``p(t) = (A sin(W t), B sin(2 W t),
C t + D (1 - cos(W t)))`` (a figure-eight of period ``2 pi / W`` climbing at ``C`` m/s,
world frame z up) and the attitude ``R(t) = Rz(psi) Ry(theta) Rx(phi)`` with smooth
yaw, pitch and roll angles. The IMU's inputs follow analytically: the body rates from the
ZYX Euler-angle kinematics, ``w = (phi' - psi' sin(theta), theta' cos(phi) + psi'
sin(phi) cos(theta), psi' cos(phi) cos(theta) - theta' sin(phi))``, and the specific force
``a = R^T (p'' - g)``. Sampled at ``1/h`` Hz (100-1000 Hz), optionally with white noise
and constant biases, the samples are dead-reckoned by several lieflow methods (linear
interpolation, one step per sample interval) and by the exact zero-order-hold step of the
preintegration literature (:mod:`lieflow.navigation`); the position error ``|p - p_true|``
and attitude error ``|log(R_true^T R)|`` are drawn against time. Beside them, the error
that the IMU's white noise adds: its covariance propagated along the flight by
:func:`lieflow.linearize` against a Monte Carlo of noisy sample sets
(:func:`uncertainty`).

Run ``lieflow simulate imu [--t1 T] [--method M] [--h H] [--plot FILE]`` (``--h``: the
sample interval) or ``python -m lieflow.examples.imu [...] [--noise] [--bias]``; with a
plot ``FILE``, the summary is also written to ``FILE`` with the suffixes ``.csv`` and
``.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from ..actions import RightAction
from ..groups.se23 import SE23
from ..groups.so3 import SO3
from ..linearization import linearize
from ..navigation import GRAVITY, Strapdown
from ..plotting import finish, panels
from .studies import begin_simulation, headline, print_lines

#: The figure-eight: amplitudes A, B (m), climb C (m/s), vertical wave D (m), rate W (rad/s).
A, B, C, D = 100.0, 50.0, 2.0, 10.0
W = 2.0 * math.pi / 60.0
#: Yaw ``psi = PSI_RATE t + PSI_AMP sin(W t)``, pitch ``theta = THETA_AMP sin(2 W t)``,
#: roll ``phi = PHI_AMP sin(W t + PHI_PHASE)`` (rad).
PSI_RATE, PSI_AMP, THETA_AMP, PHI_AMP, PHI_PHASE = 0.5 * W, 0.8, 0.15, 0.35, 0.3

T1 = 60.0
H = 1.0 / 200.0
#: The methods compared when none is named.
METHODS = ("lie_euler", "cg3", "rkmk4", "rkmk4_opt", "cf4", "rkmk6")
#: White noise per sample (gyro rad/s, accel m/s^2) and constant biases of ``noise=True`` /
#: ``bias=True``: a consumer-grade MEMS IMU.
GYRO_NOISE, ACCEL_NOISE = 1e-3, 2e-2
GYRO_BIAS = np.array([2e-4, -1e-4, 3e-4])
ACCEL_BIAS = np.array([0.02, -0.01, 0.03])


def angles(t):
    """``(psi, theta, phi)`` and their first derivatives at times ``t`` (arrays ``(K,)``)."""
    t = np.asarray(t, dtype=float)
    psi = PSI_RATE * t + PSI_AMP * np.sin(W * t)
    theta = THETA_AMP * np.sin(2 * W * t)
    phi = PHI_AMP * np.sin(W * t + PHI_PHASE)
    d_psi = PSI_RATE + PSI_AMP * W * np.cos(W * t)
    d_theta = 2 * W * THETA_AMP * np.cos(2 * W * t)
    d_phi = PHI_AMP * W * np.cos(W * t + PHI_PHASE)
    return (psi, theta, phi), (d_psi, d_theta, d_phi)


def attitude(t):
    """``R(t) = Rz(psi) Ry(theta) Rx(phi)``, shape ``(K, 3, 3)``."""
    (psi, theta, phi), _ = angles(t)
    x, y, z = np.eye(3)
    return SO3.exp(psi[:, None] * z) @ SO3.exp(theta[:, None] * y) @ SO3.exp(phi[:, None] * x)


def position(t, derivative=0):
    """``p(t)`` or its first or second derivative, shape ``(K, 3)``."""
    t = np.asarray(t, dtype=float)
    s, c, s2, c2 = np.sin(W * t), np.cos(W * t), np.sin(2 * W * t), np.cos(2 * W * t)
    if derivative == 0:
        return np.stack([A * s, B * s2, C * t + D * (1 - c)], -1)
    if derivative == 1:
        return np.stack([A * W * c, 2 * B * W * c2, C + D * W * s], -1)
    return np.stack([-A * W**2 * s, -4 * B * W**2 * s2, D * W**2 * c], -1)


def truth(t):
    """The analytic extended poses ``[[R, v, p], ...]`` at times ``t``, ``(K, 5, 5)``."""
    return SE23.element(attitude(t), position(t, 1), position(t))


def body_rates(t):
    """The body angular velocity ``w(t)`` (rad/s), ``(K, 3)``: ZYX Euler kinematics."""
    (_, theta, phi), (d_psi, d_theta, d_phi) = angles(t)
    return np.stack([d_phi - d_psi * np.sin(theta),
                     d_theta * np.cos(phi) + d_psi * np.sin(phi) * np.cos(theta),
                     d_psi * np.cos(phi) * np.cos(theta) - d_theta * np.sin(phi)], -1)


def specific_force(t, gravity=GRAVITY):
    """``a(t) = R^T (p'' - g)`` (m/s^2), ``(K, 3)``."""
    R = attitude(t)
    return np.einsum("kji,kj->ki", R, position(t, 2) - np.asarray(gravity))


def imu_samples(t1=T1, h=H, noise=False, bias=False, seed=0) -> Strapdown:
    """The IMU samples of the flight at ``t = 0, h, 2h, ...`` up to ``t1``, as a
    :class:`~lieflow.navigation.Strapdown`.

    ``noise``: white noise of :data:`GYRO_NOISE` and :data:`ACCEL_NOISE` per sample (seeded
    by ``seed``); ``bias``: the samples carry :data:`GYRO_BIAS` and :data:`ACCEL_BIAS`,
    which the dead reckoning does not know (they are not subtracted).
    """
    n = int(round(t1 / h))
    if n < 1 or abs(n * h - t1) > 1e-9 * t1:
        raise ValueError(f"the sample interval h = {h!r} must divide t1 = {t1!r}")
    t = h * np.arange(n + 1)
    gyro, accel = body_rates(t), specific_force(t)
    if noise:
        rng = np.random.default_rng(seed)
        gyro = gyro + GYRO_NOISE * rng.standard_normal(gyro.shape)
        accel = accel + ACCEL_NOISE * rng.standard_normal(accel.shape)
    if bias:
        gyro, accel = gyro + GYRO_BIAS, accel + ACCEL_BIAS
    return Strapdown(t, gyro, accel)


def errors(y, reference):
    """``(position error (m), attitude error (rad))`` of states ``y`` against ``reference``,
    both ``(K, 5, 5)``: ``|p - p_ref|`` and ``|log(R_ref^T R)|``, each ``(K,)``."""
    R, _, p = SE23.parts(np.asarray(y))
    R_ref, _, p_ref = SE23.parts(reference)
    angle = np.linalg.norm(SO3.log(np.swapaxes(R_ref, -1, -2) @ R), axis=-1)
    return np.linalg.norm(p - p_ref, axis=-1), angle


def dead_reckoning(imu: Strapdown, methods=METHODS):
    """Each method's dead reckoning (linear interpolation) and the exact ZOH step from the
    true initial state: ``{label: (states (K, 5, 5), wall seconds)}``."""
    y0 = truth(imu.t[:1])[0]
    runs = {}
    for method in methods:
        start = time.perf_counter()
        runs[f"{method} (linear)"] = (imu.dead_reckon(y0, method).y, time.perf_counter() - start)
    start = time.perf_counter()
    runs["exact zoh"] = (imu.exact_zoh(y0).y, time.perf_counter() - start)
    return runs


def summary(t, runs, reference):
    """One row per run: final and largest position and attitude errors, seconds."""
    rows = []
    for label, (y, seconds) in runs.items():
        dp, dR = errors(y, reference)
        rows.append({"run": label, "final_position_error_m": float(dp[-1]),
                     "max_position_error_m": float(dp.max()),
                     "final_attitude_error_rad": float(dR[-1]),
                     "max_attitude_error_rad": float(dR.max()), "seconds": seconds})
    return rows


def write_summary(path, rows, settings):
    """The rows as ``path`` with suffixes ``.csv`` and ``.json`` (with ``settings``)."""
    path = Path(path)
    written = [path.with_suffix(".csv"), path.with_suffix(".json")]
    with open(written[0], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    written[1].write_text(json.dumps({"settings": settings, "runs": rows}, indent=2))
    for p in written:
        print(f"wrote {p}")
    return written


#: The step of the covariance propagation (s): the noise enters through its density
#: ``S = sigma^2 h_sample``, so the linearisation need not step once per sample.
COVARIANCE_STEP = 0.05


def uncertainty(imu: Strapdown, y0, n_runs: int, seed: int = 0, step: float = COVARIANCE_STEP):
    """The propagated covariance of the dead-reckoning error from white IMU noise against a
    Monte Carlo of ``n_runs`` noisy sample sets.

    The covariance is :func:`lieflow.linearize` of ``imu``'s navigation generator with the
    noise input (``Strapdown.noisy_generator``) in the right-invariant (``"left"``)
    convention, ``y = exp(d) ybar`` with ``d = (nu, rho, omega)``, from a known initial
    state (``P0 = 0``), with the density ``S = diag(sigma^2) h`` of :data:`GYRO_NOISE` and
    :data:`ACCEL_NOISE` per sample at the sample interval ``h``. To first order the
    position error is ``rho + omega x p`` and the attitude error ``omega``, so their RMS
    sizes are ``sqrt(trace(H P H^T))``, ``H = [0, I, -hat(p)]``, and ``sqrt(trace(P_omega))``.
    Each Monte Carlo run draws fresh noise per sample (``SeedSequence(seed)`` spawned per
    run) and dead-reckons it by the exact zero-order-hold step; its deviation is taken
    from the same step on the noiseless samples.

    Returns
    -------
    dict
        ``t`` (the linearisation's times), ``position_rms`` and ``attitude_rms`` (predicted,
        ``(K,)``), ``t_samples`` and the runs' ``position_deviation`` and
        ``attitude_deviation`` (``(n_runs, n)``), and their ``mc_position_rms`` and
        ``mc_attitude_rms``.
    """
    h = float(imu.t[1] - imu.t[0])
    sigma = np.r_[np.full(3, GYRO_NOISE), np.full(3, ACCEL_NOISE)]
    lin = linearize(imu.noisy_generator, y0, (imu.t[0], imu.t[-1]), h=max(step, h),
                    action=RightAction(SE23), perturbation="left", noise_dim=6,
                    P0=np.zeros((9, 9)), noise_density=np.diag(sigma**2) * h, vectorized=True)
    p = SE23.parts(lin.y)[2]
    H = np.zeros((len(lin.t), 3, 9))
    H[:, :, 3:6] = np.eye(3)
    H[:, :, 6:9] = -SO3.hat(p)
    position_rms = np.sqrt(np.trace(H @ lin.P @ np.swapaxes(H, 1, 2), axis1=1, axis2=2))
    attitude_rms = np.sqrt(np.trace(lin.P[:, 6:9, 6:9], axis1=1, axis2=2))
    nominal = imu.exact_zoh(y0).y
    dp, dR = [], []
    for child in np.random.SeedSequence(seed).spawn(n_runs):
        rng = np.random.default_rng(child)
        noisy = Strapdown(imu.t, imu.gyro + GYRO_NOISE * rng.standard_normal(imu.gyro.shape),
                          imu.accel + ACCEL_NOISE * rng.standard_normal(imu.accel.shape),
                          gravity=imu.gravity)
        run_p, run_R = errors(noisy.exact_zoh(y0).y, nominal)
        dp.append(run_p), dR.append(run_R)
    dp, dR = np.array(dp), np.array(dR)
    return {"t": lin.t, "position_rms": position_rms, "attitude_rms": attitude_rms,
            "t_samples": imu.t, "position_deviation": dp, "attitude_deviation": dR,
            "mc_position_rms": np.sqrt((dp**2).mean(axis=0)),
            "mc_attitude_rms": np.sqrt((dR**2).mean(axis=0))}


def envelope_drawer(study: dict, shown: int = 20):
    """The ``envelope`` hook of :func:`draw_errors` for an :func:`uncertainty` ``study``: a
    few Monte Carlo deviations (grey), their RMS, and three times the predicted RMS."""

    def draw(ax_p, ax_R):
        t, ts = study["t"], study["t_samples"]
        for ax, key in ((ax_p, "position"), (ax_R, "attitude")):
            runs = study[f"{key}_deviation"]
            for run in runs[:shown]:
                ax.semilogy(ts[1:], run[1:], color="0.75", lw=0.5, zorder=0)
            ax.semilogy(ts[1:], study[f"mc_{key}_rms"][1:], color="k", lw=1.5,
                        label=f"Monte Carlo RMS ({len(runs)} runs)")
            ax.semilogy(t[1:], study[f"{key}_rms"][1:], color="tab:red", ls="--",
                        label="propagated RMS, sqrt(trace P)")
            ax.semilogy(t[1:], 3 * study[f"{key}_rms"][1:], color="tab:red", ls=":",
                        label="3 x propagated RMS")

    return draw


def uncertainty_summary(study: dict) -> dict:
    """The final predicted and Monte Carlo RMS sizes and their ratios."""
    row = {}
    for key, unit in (("position", "m"), ("attitude", "rad")):
        predicted, sampled = study[f"{key}_rms"][-1], study[f"mc_{key}_rms"][-1]
        row.update({f"{key}_rms_propagated_{unit}": float(predicted),
                    f"{key}_rms_monte_carlo_{unit}": float(sampled),
                    f"{key}_rms_ratio": float(sampled / predicted)})
    return row


def draw_errors(t, runs, reference, path, title, envelope=None):
    """Position and attitude error against time, log scale, one line per run.

    ``envelope``: when given, ``envelope(ax_position, ax_attitude)`` draws more on the two
    axes (:func:`envelope_drawer`: the propagated uncertainty against Monte Carlo).
    """
    fig, (ax_p, ax_R) = panels(2, (12, 4.8))
    for label, (y, _) in runs.items():
        dp, dR = errors(y, reference)
        ax_p.semilogy(t[1:], dp[1:], label=label)
        ax_R.semilogy(t[1:], dR[1:], label=label)
    if envelope is not None:
        envelope(ax_p, ax_R)
    ax_p.set(xlabel="t (s)", ylabel="|p - p_true| (m)", title="position error")
    ax_R.set(xlabel="t (s)", ylabel="|log(R_true^T R)| (rad)", title="attitude error")
    ax_p.legend(fontsize="small")
    return finish(fig, title, path, announce=True)


def simulate(t1: float = T1, method=None, h: float = H, plot=None, noise=False, bias=False,
             seed=0, monte_carlo: int = 0) -> list:
    """Sample the flight, dead-reckon it, print the errors; with ``plot``, draw them and
    write the summary beside the figure (``.csv``, ``.json``).

    Parameters
    ----------
    t1 : float
        Duration (s), a multiple of ``h``.
    method : str, optional
        One lieflow method (default: the comparison of :data:`METHODS`); the exact ZOH
        step always runs beside it.
    h : float
        IMU sample interval (s): 0.01 to 0.001 for 100-1000 Hz.
    plot : str or path-like, optional
        The figure (PNG); the summary goes to the same path with ``.csv`` and ``.json``.
    noise, bias, seed :
        As for :func:`imu_samples`.
    monte_carlo : int
        With ``N > 0``: also propagate the covariance of the error that the IMU's white
        noise causes and compare it with ``N`` noisy dead reckonings (:func:`uncertainty`);
        the figure shows both and the summary gains their final RMS sizes.

    Returns
    -------
    list of dict
        The summary rows.
    """
    begin_simulation(__doc__, plot)
    imu = imu_samples(t1, h, noise, bias, seed)
    reference = truth(imu.t)
    runs = dead_reckoning(imu, METHODS if method is None else (method,))
    rows = summary(imu.t, runs, reference)
    rate = 1.0 / h
    settings = {"t1": t1, "h": h, "rate_hz": rate, "noise": bool(noise), "bias": bool(bias),
                "seed": seed, "samples": len(imu.t)}
    print(f"  {len(imu.t)} samples at {rate:g} Hz over {t1:g} s"
          f"{', with noise' if noise else ''}{', with bias' if bias else ''}")
    print_lines({r["run"]: f"position error {r['final_position_error_m']:.3e} m (max "
                 f"{r['max_position_error_m']:.3e}), attitude {r['final_attitude_error_rad']:.3e} "
                 f"rad, {r['seconds']:.2f} s" for r in rows})
    envelope = None
    if monte_carlo:
        start = time.perf_counter()
        study = uncertainty(imu_samples(t1, h), reference[0], monte_carlo, seed)
        settings["uncertainty"] = uncertainty_summary(study)
        envelope = envelope_drawer(study)
        u = settings["uncertainty"]
        print(f"  propagated RMS position {u['position_rms_propagated_m']:.3e} m, Monte Carlo "
              f"{u['position_rms_monte_carlo_m']:.3e} m (ratio {u['position_rms_ratio']:.3f}); "
              f"attitude {u['attitude_rms_propagated_rad']:.3e} rad, Monte Carlo "
              f"{u['attitude_rms_monte_carlo_rad']:.3e} rad (ratio {u['attitude_rms_ratio']:.3f}); "
              f"{time.perf_counter() - start:.1f} s")
    if plot:
        draw_errors(imu.t, runs, reference, plot, f"IMU dead reckoning at {rate:g} Hz", envelope)
        write_summary(plot, rows, settings)
    return rows


#: Monte Carlo runs of ``lieflow simulate imu``'s uncertainty study.
MONTE_CARLO = 100


def command(t1: float = T1, method=None, h: float = H, plot=None) -> list:
    """``lieflow simulate imu``: :func:`simulate` of noiseless samples (the methods' own
    errors) beside the uncertainty that the IMU's noise would add, propagated and by
    :data:`MONTE_CARLO` runs (the command line has the options ``--t1 --method --h
    --plot`` of every example; ``--h`` is the sample interval)."""
    return simulate(t1, method, h, plot, monte_carlo=MONTE_CARLO)


def main(argv=None):
    """``python -m lieflow.examples.imu [--t1 T] [--method M] [--h H] [--plot FILE] [--noise]
    [--bias] [--seed N]``."""
    parser = argparse.ArgumentParser(description=headline(__doc__))
    parser.add_argument("--t1", type=float, default=T1, help=f"duration (default {T1:g} s)")
    parser.add_argument("--method", help="one lieflow method (default: a comparison)")
    parser.add_argument("--h", type=float, default=H, help=f"sample interval (default {H:g} s)")
    parser.add_argument("--plot", metavar="FILE", help="the errors (PNG), summary beside it")
    parser.add_argument("--noise", action="store_true", help="white noise on the samples")
    parser.add_argument("--bias", action="store_true", help="constant biases on the samples")
    parser.add_argument("--seed", type=int, default=0, help="the noise's seed")
    parser.add_argument("--monte-carlo", type=int, default=0, metavar="N",
                        help="propagate the noise's covariance against N noisy runs")
    try:
        simulate(**vars(parser.parse_args(argv)))
    except ValueError as err:  # a bad option's value, as lieflow simulate reports it
        parser.exit(2, f"{parser.prog}: error: {err}\n")


if __name__ == "__main__":
    main()
