"""Benchmark: Monte Carlo ensembles of multirotor flights on one core, every core and Dask.

The flights are those of ``lieflow simulate multirotor --monte-carlo``
(:mod:`lieflow.examples.dispersion`: sampled mass, inertia, thrust coefficient, attitude
and gust wind), 10 s each at the fixed step h = 0.01 (1000 steps of ``rkmk4_opt`` on
``SE(3) x| se(3)``), ``save="final"``. Measured in one run (wall time, best of
``REPEATS``):

1. in-process, NumPy: trajectory-steps per second on one core (``workers=1``) and on
   every core (the default: forked processes), and the ratio (target >= 1.8 on 2
   cores); and, as the peer that processes were chosen over, two threads each solving
   half the flights;
2. in-process, JAX (float64, one CPU device per core, set by
   ``benchmarks._harness.jax_runtime``): one device (``workers=1``) against all, after
   a compiling call (run last: a process that imported JAX does not fork NumPy workers);
3. a 2-worker ``LocalCluster`` (processes, one thread each, loopback), NumPy backend, at
   several chunk sizes: throughput against the in-process every-core figure (target:
   within 15% at a stated chunk size);
4. the overhead per chunk: ``CHUNKS`` chunks of one trajectory and one step through the
   cluster against the same chunks one after the other in this process (each worker's
   time per chunk beyond that work: the scheduler's and the transfers' cost), and the
   chunk size at which it falls below 5% of the chunk's own time;
5. a paper estimate, from those figures, of ``10^8`` flights on 100 nodes with as many
   cores as this machine: the hours taken, and the smallest chunk that keeps the one
   scheduler from being the bottleneck.

The flights measured are fewer than the issue's 10^6 (``SIZES``; a million NumPy flights
take about 7 hours on one core here); the time of 10^6 flights is projected from each
measured rate. Run ``python -m benchmarks.ensemble_scaling [--quick]`` from the
repository root; results go to ``benchmarks/results/ensemble_scaling.json``
(``--quick``: flights of 1 s, fewer of them; ``ensemble_scaling_quick.json``).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from benchmarks._harness import Run, best_of, jax_runtime, machine, parse_args

from lieflow.examples import dispersion

H = 0.01
#: per mode: the flights' length and the flights of each configuration (NumPy
#: in-process, JAX in-process, the cluster) and the cluster's chunk sizes
SIZES = {"full": {"t1": 10.0, "numpy": 4096, "jax": 65536, "cluster": 4096,
                  "chunks": (64, 256, 1024, 2048)},
         "quick": {"t1": 1.0, "numpy": 600, "jax": 1024, "cluster": 512, "chunks": (32, 128)}}
T1 = SIZES["full"]["t1"]
STEPS = round(T1 / H)
REPEATS = {"full": 2, "quick": 1}
#: tiny chunks timed for the overhead per chunk
CHUNKS = {"full": 400, "quick": 100}
NODES, TARGET_FLIGHTS = 100, 10**8


def rate(n, seconds):
    """Trajectory-steps per second of ``n`` flights in ``seconds``."""
    return n * STEPS / seconds


def configure(mode):
    """Flights of ``SIZES[mode]["t1"]`` seconds from here on (``--quick``: 1 s)."""
    global T1, STEPS
    T1 = SIZES[mode]["t1"]
    STEPS = round(T1 / H)


def timed_flights(n, repeats, **options):
    """``(best seconds, result)`` of :func:`lieflow.examples.dispersion.fly` of ``n`` flights."""
    seconds, _, sol = best_of(lambda: dispersion.fly(n, t1=T1, h=H, **options), repeats)
    if not sol.success:
        raise RuntimeError(sol.message)
    return seconds, sol


def row(label, n, seconds, sol):
    r = {"label": label, "flights": n, "seconds": seconds, "rate": rate(n, seconds),
         "workers": sol.workers, "chunks": sol.chunks,
         "projected_hours_for_1e6_flights": 1e6 * STEPS / rate(n, seconds) / 3600}
    print(f"  {label:38s} {n:7d} flights, {sol.workers} workers, {sol.chunks:4d} chunks: "
          f"{seconds:8.2f} s, {r['rate']:10.4g} trajectory-steps/s, 10^6 flights "
          f"{r['projected_hours_for_1e6_flights']:7.2f} h")
    return r


def numpy_part(size, repeats):
    """Part 1: one core against every core on NumPy (before JAX is imported: a process
    with JAX does not fork its workers)."""
    rows = {}
    n = size["numpy"]
    s1, one = timed_flights(n, repeats, workers=1)
    rows["numpy_one_core"] = row("numpy, one core", n, s1, one)
    sa, every = timed_flights(n, repeats)
    rows["numpy_all_cores"] = row("numpy, every core (default)", n, sa, every)
    rows["numpy_equal_bit_for_bit"] = bool(np.array_equal(one.y, every.y))
    # the alternative to processes: the same two halves in two threads of this process
    halves = [(0, n // 2), (n // 2, n)]

    def threaded():
        with ThreadPoolExecutor(len(halves)) as pool:
            parts = list(pool.map(lambda ab: dispersion.fly(ab[1] - ab[0], t1=T1, h=H, workers=1,
                                                            start=ab[0]), halves))
        return replace(parts[0], y=np.concatenate([p.y for p in parts], axis=1), workers=2,
                       chunks=2)

    st, _, threads = best_of(threaded, repeats)
    rows["numpy_two_threads"] = row("numpy, two threads (not used)", n, st, threads)
    rows["numpy_threads_equal_bit_for_bit"] = bool(np.array_equal(one.y, threads.y))
    return rows


def jax_part(size, repeats):
    """Part 2: one CPU device against one per core (JAX imported here, float64)."""
    rows = {}
    n = size["jax"]
    for label, workers in (("jax_one_device", 1), ("jax_all_devices", None)):
        dispersion.fly(n, t1=T1, h=H, backend="jax", workers=workers)  # compile
        s, sol = timed_flights(n, repeats, backend="jax", workers=workers)
        rows[label] = row(label.replace("_", " "), n, s, sol)
    return rows


def cluster_part(size, repeats, chunks):
    """Parts 3 and 4 on a 2-worker LocalCluster."""
    import dask
    from dask.distributed import Client, LocalCluster

    # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536; setting it turns off
    # glibc's adaptive mmap threshold, so every temporary above 128 KiB (a batch's stage
    # values) is mapped and unmapped anew, and a Lie group step costs about twice the CPU
    # time. The workers here start without it (the README says so to cluster users)
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    dask.config.set({"distributed.nanny.pre-spawn-environ": environ})
    cluster = LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                           dashboard_address=None)
    rows = []
    with Client(cluster) as client:
        n = size["cluster"]
        s_ref, ref = timed_flights(n, repeats)
        rows.append(row("in-process, every core (same flights)", n, s_ref, ref))
        for c in size["chunks"]:
            s, sol = timed_flights(n, repeats, client=client, chunk_size=c)
            r = row(f"LocalCluster(2), chunk_size={c}", n, s, sol)
            r["chunk_size"] = c
            r["ratio_to_in_process"] = r["rate"] / rows[0]["rate"]
            r["equal_bit_for_bit"] = bool(np.array_equal(sol.y, ref.y))
            rows.append(r)
        m = chunks
        wall, _, tiny = best_of(lambda: dispersion.fly(m, t1=H, h=H, client=client, chunk_size=1),
                                repeats)
        assert tiny.success and tiny.chunks == m
    cluster.close()
    # the same chunks one after the other in this process: their own work
    alone, _, _ = best_of(lambda: dispersion.fly(m, t1=H, h=H, workers=1, chunk_size=1), repeats)
    per_chunk = max(2 * wall / m - alone / m, 0.0)
    overhead = {"chunks": m, "cluster_wall": wall, "in_process_wall": alone,
                "scheduler_seconds_per_chunk": wall / m, "worker_seconds_per_chunk": per_chunk}
    print(f"  overhead: {m} chunks of one flight-step in {wall:.2f} s on the cluster, {alone:.2f} s "
          f"one after the other here: {1e3 * per_chunk:.2f} ms per chunk of a worker's time "
          f"beyond the step, {1e3 * wall / m:.2f} ms per chunk through the scheduler")
    return rows, overhead


def estimate(rows, overhead):
    """Parts 4 and 5 from the measured figures."""
    per_core = rows["numpy_one_core"]["rate"]
    per_flight = STEPS / per_core  # seconds of one flight on one core
    o = overhead["worker_seconds_per_chunk"]
    size_5pct = math.ceil(o / (0.05 * per_flight))
    cores = os.cpu_count()
    workers = NODES * cores
    best = max(per_core, rows["jax_one_device"]["rate"])
    hours = TARGET_FLIGHTS * STEPS / (best * workers) / 3600
    # the scheduler hands out one chunk per `scheduler_seconds_per_chunk`; the workers ask
    # for workers / chunk_time chunks per second: below this size it is the bottleneck
    per_flight_best = STEPS / best
    bottleneck = math.ceil(workers * overhead["scheduler_seconds_per_chunk"] / per_flight_best)
    out = {"chunk_size_overhead_below_5pct": size_5pct, "nodes": NODES, "cores_per_node": cores,
           "workers": workers, "flights": TARGET_FLIGHTS,
           "best_rate_per_core": best, "hours": hours,
           "scheduler_bottleneck_below_chunk_size": bottleneck}
    print(f"  one flight takes {per_flight * 1e3:.1f} ms on one core (NumPy); a chunk's overhead "
          f"is under 5% of its time from {size_5pct} flights per chunk")
    print(f"  paper estimate: 10^8 flights of {T1:g} s on {NODES} nodes x {cores} cores at "
          f"{best:.3g} trajectory-steps/s per core: {hours:.2f} h; the scheduler "
          f"({1e3 * overhead['scheduler_seconds_per_chunk']:.2f} ms per chunk) is the bottleneck "
          f"below {bottleneck} flights per chunk")
    return out


def main(argv=None):
    args = parse_args("ensemble_scaling", __doc__, argv)
    mode = "quick" if args.quick else "full"
    configure(mode)
    run = Run("ensemble_scaling", f"Monte Carlo ensembles of multirotor flights ({T1:g} s, h = {H:g})",
              args.quick, machine())
    print("1. in-process NumPy: one core against every core")
    rows = numpy_part(SIZES[mode], REPEATS[mode])
    print("3-4. a 2-worker LocalCluster")
    cluster_rows, overhead = cluster_part(SIZES[mode], REPEATS[mode], CHUNKS[mode])
    print("2. in-process JAX: one device against one per core")
    jax = jax_runtime()  # one CPU device per core, float64
    run.info.update(machine(jax))
    rows.update(jax_part(SIZES[mode], REPEATS[mode]))
    ratio_np = rows["numpy_all_cores"]["rate"] / rows["numpy_one_core"]["rate"]
    ratio_jax = rows["jax_all_devices"]["rate"] / rows["jax_one_device"]["rate"]
    print(f"  every core / one core: NumPy {ratio_np:.2f}, JAX {ratio_jax:.2f} (target >= 1.8 on 2 "
          f"cores); NumPy equal bit for bit: {rows['numpy_equal_bit_for_bit']}")
    best = max(cluster_rows[1:], key=lambda r: r["ratio_to_in_process"])
    print(f"  best: chunk_size={best['chunk_size']}, {best['ratio_to_in_process']:.2f} of the "
          f"in-process every-core rate (target >= 0.85)")
    print("5. estimates")
    est = estimate(rows, overhead)
    run.finish({"t1": T1, "h": H, "steps": STEPS, "sizes": SIZES[mode], "in_process": rows,
                "ratio_numpy": ratio_np, "ratio_jax": ratio_jax, "cluster": cluster_rows,
                "overhead": overhead, "estimate": est})


if __name__ == "__main__":
    main()
