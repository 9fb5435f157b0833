"""A Monte Carlo dispersion study of the multirotor (seed Example 2) with sampled errors.

``lieflow simulate multirotor --monte-carlo N [--scheduler ADDRESS] [--workers K]
[--out DIR]`` flies ``N`` copies of :mod:`lieflow.examples.multirotor`'s hover and
climbing turn, each with its own errors, drawn from a seed and the flight's index
(:mod:`lieflow.sampling`, so the draws do not depend on how the flights are split):

* mass ``m (1 + 0.05 z)`` and rotational inertia ``J_k (1 + 0.1 z_k)``, which the
  controller does not know (it keeps the nominal ``m`` and ``J``);
* a thrust-coefficient error: thrust and moment scaled by ``1 + 0.03 z``;
* the initial attitude ``exp(hat(0.05 z)) R_0`` (about 3 degrees per axis);
* wind, in NED: steady ``(2 z_N, 2 z_E, 0.2 z_D)`` m/s plus a gust
  ``(1 z_N, 1 z_E, 0.1 z_D) sin(2 pi 0.5 t + phi)`` m/s, ``phi`` uniform in ``[0, 2 pi)``;
  the drag acts on the velocity through the air, ``-c (rho - R^T w(t))``

(``z`` standard normal, one per quantity and flight). The flights run as one
:func:`lieflow.solve_ensemble` on ``SE(3) x| se(3)`` (every core, or a Dask cluster),
reduced to a small table per flight (final position, speed, tilt) so that the states are
never gathered; a sample of the flights is flown again with every step stored, for the
3-D paths. Outputs: ``dispersion.png`` (sample paths, the final positions with their 1-
and 3-sigma ellipses, histograms), ``dispersion_summary.csv`` and ``dispersion.json``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from .._backend import namespace
from ..ensemble import solve_ensemble
from ..groups.se3 import SE3
from ..groups.so3 import SO3, cross
from ..plotting import finish, panels
from ..reducers import Gather
from ..sampling import normal, uniform
from ..second_order import tangent_bundle
from ..validation import check_count
from . import multirotor as mr

T1 = 10.0
H = 0.01
BUNDLE = tangent_bundle(SE3)
GUST_FREQUENCY = 0.5  # Hz
#: The columns of the per-flight table, in order.
COLUMNS = ("north (m)", "east (m)", "altitude (m)", "speed (m/s)", "tilt (deg)")
#: How many flights are drawn in 3-D (flown again with every step stored).
SAMPLE_PATHS = 30


def parameters(seed, start, stop):
    """The sampled errors of flights ``start`` to ``stop - 1``: a dict of arrays with
    leading axis ``stop - start`` (the module docstring gives the distributions)."""
    z = lambda stream, size=(): normal(seed, start, stop, size, stream)  # noqa: E731
    wind_scale = np.array([2.0, 2.0, 0.2])
    return {"mass": mr.MASS * (1.0 + 0.05 * z(0)),
            "inertia": mr.INERTIA_ROT * (1.0 + 0.1 * z(1, 3)),
            "thrust_gain": 1.0 + 0.03 * z(2),
            "tilt": 0.05 * z(3, 3),
            "wind": wind_scale * z(4, 3),
            "gust": 0.5 * wind_scale * z(5, 3),
            "phase": 2.0 * math.pi * uniform(seed, start, stop, (), 6)}


def initial_states(p):
    """The packed initial states ``(n, 8, 8)`` on ``TG``: the nominal hover at 10 m with
    the sampled attitude error, at rest."""
    q0 = np.broadcast_to(mr.Q0, p["tilt"].shape[:1] + mr.Q0.shape).copy()
    q0[:, :3, :3] = SO3.exp(p["tilt"]) @ mr.Q0[:3, :3]
    return BUNDLE.pack(q0, np.zeros(q0.shape[:1] + (6,)))


def accel(t, q, v, p):
    """``v'`` of the multirotor with the errors ``p``: seed Example 2's
    ``I v' = ad_v^T I v + F`` with the sampled ``I`` and forces, the controller of
    :func:`lieflow.examples.multirotor.controls` on the nominal model. A batch
    (``q`` ``(n, 4, 4)``, ``v`` ``(n, 6)``, ``p`` of leading axis ``n``) or one flight
    (traced by JAX): ``...`` indexing throughout."""
    xp = namespace(q, v)
    R, pos = q[..., :3, :3], q[..., :3, 3]
    rho, omega = v[..., :3], v[..., 3:]
    R_d, omega_d, altitude, climb = mr.reference(t)
    a = mr.K_H * (altitude + pos[..., 2]) + mr.K_HD * (climb + xp.sum(R[..., 2, :] * rho, axis=-1))
    gain = p["thrust_gain"]
    thrust = gain * mr.MASS * (mr.GRAVITY + a) / R[..., 2, 2]
    E = xp.swapaxes(R_d, -1, -2) @ R
    e_w = omega - xp.sum(E * omega_d[..., :, None], axis=-2)  # E^T omega_d
    moment = gain[..., None] * (mr.INERTIA_ROT * (-mr.K_R * SO3.vee(E) - mr.K_W * e_w)
                                + cross(omega, mr.INERTIA_ROT * omega))
    wind = p["wind"] + p["gust"] * xp.sin(2.0 * math.pi * GUST_FREQUENCY * t + p["phase"])[..., None]
    air = rho - xp.sum(R * wind[..., :, None], axis=-2)  # rho - R^T wind
    m = p["mass"][..., None]
    f = m * mr.GRAVITY * R[..., 2, :] - thrust[..., None] * mr.E3 - mr.DRAG * air
    inertia = xp.concatenate([xp.broadcast_to(m, f.shape), p["inertia"]], axis=-1)
    Iv = inertia * v
    adT_Iv = xp.sum(SE3.ad(v) * Iv[..., :, None], axis=-2)  # ad_v^T (I v)
    return (adT_Iv + xp.concatenate([f, moment], axis=-1)) / inertia


def generator(t, y, p):
    """The generator ``(w, accel)`` on ``TG = SE(3) x| se(3)`` of the packed states ``y``."""
    g, w = BUNDLE.unpack(y)
    return BUNDLE.join(w, accel(t, g, w, p))


def flight_table(t, y):
    """The per-flight row of :data:`COLUMNS` at the last stored time: ``(n, 5)``."""
    g, w = BUNDLE.unpack(np.asarray(y)[-1])
    pos = g[:, :3, 3]
    tilt = np.degrees(np.arccos(np.clip(g[:, 2, 2], -1.0, 1.0)))
    return np.column_stack([pos[:, 0], pos[:, 1], -pos[:, 2], np.linalg.norm(w[:, :3], axis=1),
                            tilt])


def fly(n, seed=0, t1=T1, h=H, method="rkmk4_opt", backend="numpy", client=None, workers=None,
        chunk_size=None, progress=False, save="final", reduce=None, start=0):
    """Flights ``start`` to ``start + n - 1`` as one ensemble (arguments of
    :func:`lieflow.solve_ensemble`); default: the final states, reduced with ``reduce``."""
    p = parameters(seed, start, start + n)
    return solve_ensemble(generator, initial_states(p), (0.0, t1), h=h, method=method,
                          action=BUNDLE.action, args=p, backend=backend, save=save,
                          client=client, workers=workers, chunk_size=chunk_size,
                          reduce=reduce, progress=progress, check=False)


def summary_rows(table):
    """Per column of :data:`COLUMNS`: mean, standard deviation and percentiles."""
    rows = []
    for name, x in zip(COLUMNS, table.T):
        x = x[np.isfinite(x)]
        p = np.percentile(x, [1, 50, 99]) if x.size else [math.nan] * 3
        rows.append({"quantity": name, "mean": x.mean(), "std": x.std(ddof=1) if x.size > 1 else 0.0,
                     "min": x.min(), "p1": p[0], "median": p[1], "p99": p[2], "max": x.max()})
    return rows


def ellipse(points, k):
    """The ``k``-sigma ellipse of 2-D ``points`` ``(n, 2)`` from their covariance: ``(2, 200)``."""
    mean, cov = points.mean(axis=0), np.cov(points.T)
    vals, vecs = np.linalg.eigh(cov)
    a = np.linspace(0.0, 2.0 * math.pi, 200)
    circle = np.stack([np.cos(a), np.sin(a)])
    return mean[:, None] + k * vecs @ (np.sqrt(np.maximum(vals, 0.0))[:, None] * circle)


def draw(table, paths, path, title):
    """Sample paths in 3-D, final positions with 1- and 3-sigma ellipses, histograms."""
    fig, (ax3, ax, hx, hs) = panels(4, (20, 5), projections=("3d", None, None, None))
    for g in paths:  # each (K, 4, 4)
        ax3.plot(g[:, 1, 3], g[:, 0, 3], -g[:, 2, 3], lw=0.6)  # east, north, altitude
    ax3.set(xlabel="east (m)", ylabel="north (m)", zlabel="altitude (m)",
            title=f"{len(paths)} of the flights")
    ok = np.isfinite(table).all(axis=1)
    ne = table[ok][:, [1, 0]]  # east, north
    ax.scatter(*ne.T, s=4, alpha=0.5, label="final positions")
    if len(ne) > 2:
        for k in (1, 3):
            ax.plot(*ellipse(ne, k), label=f"{k}-sigma ellipse")
    ax.set(xlabel="east (m)", ylabel="north (m)", title=f"at t1, {ok.sum()} flights", aspect="equal")
    ax.legend()
    hx.hist(table[ok, 2], bins=40)
    hx.set(xlabel=COLUMNS[2], ylabel="flights", title="altitude at t1")
    hs.hist(table[ok, 3], bins=40)
    hs.set(xlabel=COLUMNS[3], ylabel="flights", title="speed at t1")
    return finish(fig, title, path, dpi=100, announce=True)


def study(n, out=".", seed=0, scheduler=None, workers=None, t1=T1, h=H, method="rkmk4_opt",
          chunk_size=None, progress=True):  # noqa: PLR0913 - the command line's options
    """Run the dispersion study of ``n`` flights and write its figure and tables.

    Parameters
    ----------
    n : int
        Flights.
    out : str or path-like
        Folder for ``dispersion.png``, ``dispersion_summary.csv`` and ``dispersion.json``.
    seed : int
    scheduler : str or dask.distributed.Client, optional
        A Dask scheduler's address (or a client): run the flights there.
    workers : int, optional
        On this machine: processes (default every core).
    t1, h : float
    method : str
    chunk_size : int, optional
    progress : bool
        A progress bar over the chunks.

    Returns
    -------
    dict
        What ``dispersion.json`` holds.
    """
    n = check_count(n, "the number of flights (--monte-carlo)")
    if workers is not None:
        check_count(workers, "workers")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    ens = fly(n, seed, t1, h, method, client=scheduler, workers=workers, chunk_size=chunk_size,
              progress=progress, reduce=Gather(flight_table))
    seconds = time.perf_counter() - start
    table = ens.reduced
    if table is None:
        table = np.full((n, len(COLUMNS)), np.nan)
    lost = np.concatenate([f.indices for f in ens.failures]) if ens.failures else np.array([], int)
    table[lost] = np.nan
    sample = fly(min(n, SAMPLE_PATHS), seed, t1, h, method, save="all", workers=1)
    paths = [BUNDLE.unpack(sample.y[:, i])[0] for i in range(sample.y.shape[1])]
    rows = summary_rows(table)
    with open(out / "dispersion_summary.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    ok = np.isfinite(table).all(axis=1)
    report = {"flights": n, "seed": seed, "t1": t1, "h": h, "method": method,
              "workers": ens.workers, "chunks": ens.chunks, "seconds": seconds,
              "trajectory_steps_per_second": n * round(t1 / h) / seconds,
              "failed": int(lost.size), "failures": [f.reason for f in ens.failures],
              "north_east_mean": table[ok][:, :2].mean(axis=0).tolist() if ok.any() else None,
              "north_east_covariance": np.cov(table[ok][:, :2].T).tolist() if ok.sum() > 2 else None,
              "summary": rows}
    (out / "dispersion.json").write_text(json.dumps(report, indent=2, default=float))
    draw(table, paths, out / "dispersion.png",
         f"multirotor dispersion: {n} flights, {method}, h = {h:g}, t1 = {t1:g} s")
    print(f"{n} flights on {ens.workers} workers in {ens.chunks} chunks: {seconds:.1f} s, "
          f"{report['trajectory_steps_per_second']:.3g} flight-steps/s; {lost.size} failed")
    for r in rows:
        print(f"  {r['quantity']:>14}: mean {r['mean']:9.3f}, std {r['std']:8.3f}, "
              f"1% {r['p1']:9.3f}, 99% {r['p99']:9.3f}")
    print(f"wrote {out / 'dispersion_summary.csv'} and {out / 'dispersion.json'}")
    return report
