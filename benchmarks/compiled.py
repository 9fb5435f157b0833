"""Benchmark: the compiled path (JAX) on Example 23, in one run.

Measured (``time.perf_counter`` after ``jax.block_until_ready``; best of ``REPEATS``
runs; process CPU time alongside, which other work on the machine inflates less):

0. lieflow's own cost per step against the bare loop (:func:`bare_loop`): a jitted
   ``lax.scan`` that makes the 4 calls of Example 23's field of one rkmk4 step and nothing
   else (rkmk4 with its arithmetic taken out: each stage's point is ``y`` plus a multiple
   of ``hat`` of the previous stage's value, so that the calls are made in sequence, as in
   the method). ``lf.integrate`` with ``rkmk4``, ``rk4`` and ``rkmk4_opt`` over the same
   10^4 steps inside a ``jax.jit`` (the full kernels), and ``rkmk4`` called as it is
   (``rkmk4 as called``: lieflow's series-only kernels first,
   :func:`lieflow.jax_runtime.speculate`), for ``unroll`` 1, 2 and 4, timed round-robin
   with the bare loop; the ratio
   of each step to the bare step (wall and CPU time), and the kernels XLA runs per step
   (:func:`kernels_per_step`: ``fusion`` and ``dot`` instructions and ``copy``-es in the
   compiled loop's body, divided by ``unroll``);
1. single trajectory, ``rkmk4``, h = 1e-3 over t in [0, 10] (10^4 steps) with
   ``lf.integrate``: microseconds per step after compilation, and the
   compile time (first call minus a warm call) separately, for ``unroll`` 1, 2, 4 and for
   two transcriptions of the generator (below);
2. ``rkmk4_opt`` and the extrinsic ``rk4``, compiled, at step counts around error 1e-8:
   wall time to reach 1e-8 (log-log interpolation between the bracketing runs, as in
   ``benchmarks.example23``), and the ratio (target <= 1);
3. ensembles with ``lieflow.solve_ensemble(..., save="final")``: nanoseconds per
   trajectory-step on the JAX backend for both transcriptions (10^4 trajectories x 1000
   steps, best of ``ENSEMBLE_REPEATS``, split over one CPU device per core; the same on one
   device, 10^4 x 300; the issue's 10^5 x 1000, once after the compiling call, about 20 s
   each) and on the NumPy backend (``fused``, 10^4 x 100, 10^5 x 20). ``--quick``: the
   same rows, 10^4 x 300 on all devices at best of 2, 10^5 x 100, NumPy 10^5 x 5.
   ``benchmarks._harness.jax_runtime`` sets
   ``XLA_FLAGS=--xla_force_host_platform_device_count=<cpus>`` before JAX starts.

4. the compile cache (``lieflow.jax_runtime``): the compile time of the compiled ``rkmk87``
   (adaptive) and ``rkmk4`` (fixed steps) solves of Example 23 in a first and a second
   Python process sharing a fresh cache directory (first call minus a warm call, each
   in its process), the cache hits JAX counted, and where the time of all of JAX's
   compiles in the process went (``jax.monitoring``: tracing, lowering to HLO, XLA's
   compile or the read from the cache). The cache skips only XLA's part: tracing and
   lowering, which make the cache key, are paid in every process.

Generators (both exactly Example 23's field):

* ``literal``: ``lieflow.examples.example23.generator`` in ``jax.numpy`` (9 sines, two
  3x3 matrix products; the same floating-point operations as the NumPy original);
* ``fused``: ``A = 3 sin(y - y^T)`` is skew, so ``vee(A y + y^T A)`` takes 6 products
  of its 3 distinct entries; written with ``...`` indexing it also takes a batch on the
  NumPy backend. It differs from ``literal`` by round-off only. The sine is taken of the
  whole 3x3 array although only 3 entries are used: XLA evaluates 9 sines of one
  contiguous array faster than 3 of strided entries (ensembles on one device, measured:
  320 against 470-500 ns per trajectory-step; one trajectory: 1.39-1.48 against
  1.25-1.43 us per step, about even).

One more ensemble row uses ``cheap``, a state-dependent field of a few additions (not
Example 23), to show lieflow's own cost per trajectory-step; the rest is the field's,
mostly its float64 sines.

Run ``python -m benchmarks.compiled [--quick]`` from the repository root; results go to
``benchmarks/results/compiled.json`` (``--quick``: ``compiled_quick.json``). About 5
minutes on 2 busy cores (about 3.5 with --quick; parts 0 and 4 take about a minute each).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

# The harness imports lieflow, which imports JAX only on its first compiled call, so JAX
# is first imported here, after jax_runtime has set XLA_FLAGS for one CPU device per core.
from ._harness import TARGET_ERROR, Run, best_of, jax_runtime, machine, parse_args, time_to_error

jax = jax_runtime()
jnp = jax.numpy

import lieflow as lf  # noqa: E402  (after JAX's set-up, though lieflow would not import JAX)
from lieflow._backend import namespace  # noqa: E402
from lieflow.compiled import compiled_march  # noqa: E402
from lieflow.problem import bind  # noqa: E402
from lieflow.examples import example23 as ex  # noqa: E402

REPEATS = 3
ENSEMBLE_REPEATS = 5  # two devices share the machine with everything else: more tries
TARGET_US_PER_STEP = 2.0
TARGET_NS_PER_TRAJECTORY_STEP = 200.0
BIG_STEPS = 1000  # the 10^5 x 1000
#: ensemble sizes (steps) and repeats; --quick keeps every row but shrinks the large ones,
#: which take most of a full run
FULL = {"steps": 1000, "big_steps": BIG_STEPS, "numpy_big_steps": 20, "repeats": ENSEMBLE_REPEATS}
QUICK = {"steps": 300, "big_steps": 100, "numpy_big_steps": 5, "repeats": 2}
ACTION = lf.LeftAction(lf.SO3)


def literal(t, y):
    """Example 23's field as written (``example23.generator``) in ``jax.numpy``."""
    A = 3.0 * jnp.sin(y - y.T)
    X = A @ y + y.T @ A
    return jnp.stack([X[2, 1], X[0, 2], X[1, 0]])


def fused(t, y):
    """Example 23's field through the 3 distinct entries of ``A``; one point or a batch,
    NumPy or JAX."""
    xp = namespace(y)
    A = 3.0 * xp.sin(y - xp.swapaxes(y, -1, -2))  # skew: a = (A21, A02, A10) = vee(A)
    a0, a1, a2 = A[..., 2, 1], A[..., 0, 2], A[..., 1, 0]
    y00, y01, y02 = y[..., 0, 0], y[..., 0, 1], y[..., 0, 2]
    y10, y11, y12 = y[..., 1, 0], y[..., 1, 1], y[..., 1, 2]
    y20, y21, y22 = y[..., 2, 0], y[..., 2, 1], y[..., 2, 2]
    # B = A y; xi = vee(B - B^T)
    return xp.stack([(a0 * y11 - a1 * y01) - (a2 * y02 - a0 * y22),
                     (a1 * y22 - a2 * y12) - (a0 * y10 - a1 * y00),
                     (a2 * y00 - a0 * y20) - (a1 * y21 - a2 * y11)], axis=-1)


def cheap(t, y):
    """A state-dependent field of negligible cost (not Example 23): lieflow's part alone."""
    return 0.3 * y[..., 0, :] + 0.1


def timed(fn, repeats=REPEATS):
    """(best wall seconds, best CPU seconds, last result) of ``repeats`` calls, each
    waited for (JAX dispatches lazily)."""
    return best_of(fn, repeats, jax.block_until_ready)


def fresh(gen):
    """A new function object computing ``gen``.

    lieflow keeps compiled code per generator; the first call of a fresh one compiles, so
    the compile time measured is not a cache hit left by an earlier measurement.
    """
    def generator(t, y):
        return gen(t, y)

    return generator


def hat(k):
    """``hat(k)`` for ``k`` ``(3,)`` in ``jax.numpy`` (the bare loop's own, not lieflow's)."""
    return jnp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


#: The bare loop's stage points are ``y + EPS hat(K)``: the calls then depend on each other
#: as in a step, while the state stays bounded over 10^4 steps (the field is not a rotation's
#: velocity off SO(3), so a true step size would let it grow without bound)
EPS = 1e-9


def bare_loop(gen, n):
    """A jitted ``(y0, t0, t1) -> y``: ``n`` steps of 4 calls of ``gen`` and nothing else
    (no exponential, no ``dexpinv``, no time grid): the floor of a 4-stage step's cost."""
    def run(y0, t0, t1):
        h = (t1 - t0) / n

        def body(y, k):
            t = t0 + k * h
            K1 = gen(t, y)
            K2 = gen(t + 0.5 * h, y + EPS * hat(K1))
            K3 = gen(t + 0.5 * h, y + EPS * hat(K2))
            K4 = gen(t + h, y + EPS * hat(K3))
            return y + EPS * hat(K4), None

        return jax.lax.scan(body, y0, jnp.arange(n, dtype=float))[0]

    return jax.jit(run)


def kernels_per_step(fn, args, unroll):
    """The kernels of one step in the compiled loop of ``fn(*args)``: the ``fusion``,
    ``dot`` and ``copy`` instructions of the (first) ``while`` body of the optimised HLO,
    divided by ``unroll``."""
    text = jax.jit(fn).lower(*args).compile().as_text()
    name = re.search(r"body=%?([\w.\-]+)", text).group(1)
    start = text.index(f"\n%{name} ")
    body = text[start:text.index("\n}", start)]
    count = {op: len(re.findall(rf"= \S+ {op}\(", body)) / unroll for op in ("fusion", "dot", "copy")}
    return {**count, "total": sum(count.values())}


def overhead(repeats):
    """Part 0: lieflow's compiled step against :func:`bare_loop`, per method and ``unroll``."""
    n = 10_000
    y0 = jnp.asarray(ex.Y0)
    bare = bare_loop(literal, n)
    rows = []
    for unroll in (1, 2, 4):
        jobs = {"bare": (lambda: bare(y0, 0.0, ex.T1), kernels_per_step(bare, (y0, 0.0, ex.T1), 1))}
        for method in ("rkmk4", "rk4", "rkmk4_opt"):
            def run(y, method=method):
                return lf.integrate(literal, y, 0.0, ex.T1, n, method=method, action=ACTION,
                                    unroll=unroll)

            fn = jax.jit(run)  # what lf.integrate compiles, here with the HLO at hand
            jobs[method] = (lambda fn=fn: fn(y0), kernels_per_step(run, (y0,), unroll))
        # lf.integrate called as it is (not inside a jit): rkmk4 runs lieflow's series-only
        # kernels first (lieflow.jax_runtime.speculate), the same numbers here
        t = jnp.linspace(0.0, ex.T1, n + 1)
        action, rkmk4, coords = bind(ACTION, "rkmk4", "exp")
        series = compiled_march(literal, rkmk4, action, coords, "element", unroll, False, False,
                                True)
        jobs["rkmk4 as called"] = (
            lambda: lf.integrate(literal, y0, 0.0, ex.T1, n, method="rkmk4", action=ACTION,
                                 unroll=unroll),
            kernels_per_step(lambda y: series(y, t, None).final, (y0,), unroll))
        best = {name: [np.inf, np.inf] for name in jobs}
        for name, (call, _) in jobs.items():
            jax.block_until_ready(call())  # compile
        for _ in range(repeats):  # round-robin: a burst of load hits every job alike
            for name, (call, _) in jobs.items():
                wall, cpu, _ = timed(call, 1)
                best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
        for name, (call, kernels) in jobs.items():
            rows.append({"loop": name, "unroll": unroll, "steps": n,
                         "us_per_step": 1e6 * best[name][0] / n,
                         "cpu_us_per_step": 1e6 * best[name][1] / n,
                         "ratio": best[name][0] / best["bare"][0],
                         "cpu_ratio": best[name][1] / best["bare"][1], "kernels": kernels})
            r = rows[-1]
            print(f"  unroll {unroll} {name:15s}: {r['us_per_step']:6.3f} us/step (cpu "
                  f"{r['cpu_us_per_step']:.3f}), / bare {r['ratio']:.2f} (cpu {r['cpu_ratio']:.2f}); "
                  f"kernels per step {kernels['fusion']:.0f} fusions + {kernels['dot']:.0f} dots + "
                  f"{kernels['copy']:.1f} copies", flush=True)
    return rows


def single_trajectory():
    """Part 1: ``rkmk4``, 10^4 steps, per generator and ``unroll``; compile time apart."""
    n = 10_000
    rows = []
    for name, gen in (("literal", literal), ("fused", fused)):
        for unroll in (1, 2, 4):
            field = fresh(gen)

            def run():
                return lf.integrate(field, ex.Y0, 0.0, ex.T1, n, method="rkmk4", action=ACTION,
                                    unroll=unroll)

            start = time.perf_counter()
            jax.block_until_ready(run())
            first = time.perf_counter() - start
            wall, cpu, R = timed(run, REPEATS + 2)
            rows.append({"generator": name, "unroll": unroll, "steps": n,
                         "compile_s": first - wall, "us_per_step": 1e6 * wall / n,
                         "cpu_us_per_step": 1e6 * cpu / n,
                         "error": ex.error(ex.reference(), np.asarray(R))})
            print(f"  rkmk4 {name:8s} unroll {unroll}: {rows[-1]['us_per_step']:6.3f} us/step "
                  f"(cpu {rows[-1]['cpu_us_per_step']:.3f}), compile {rows[-1]['compile_s']:.2f} s, "
                  f"error {rows[-1]['error']:.2e}", flush=True)
    return rows


def work_precision():
    """Part 2: compiled ``rkmk4_opt`` and ``rk4`` around error 1e-8; their time ratio there."""
    steps = {"rkmk4_opt": (1000, 1500, 2000, 2500, 3000), "rk4": (2000, 3000, 4000, 5000, 6000)}
    rows = []
    for method, ns in steps.items():
        for n in ns:
            def run():
                return lf.integrate(literal, ex.Y0, 0.0, ex.T1, n, method=method,
                                          action=ACTION, unroll=2)

            jax.block_until_ready(run())  # compile
            wall, cpu, R = timed(run)
            rows.append({"method": method, "steps": n, "seconds": wall, "cpu_seconds": cpu,
                         "us_per_step": 1e6 * wall / n,
                         "error": ex.error(ex.reference(), np.asarray(R))})
            print(f"  {method:9s} n = {n:5d}: error {rows[-1]['error']:.2e}, {1e3 * wall:7.2f} ms",
                  flush=True)
    t = {m: time_to_error([r for r in rows if r["method"] == m], target=TARGET_ERROR) for m in steps}
    ratio = None if None in t.values() else t["rkmk4_opt"] / t["rk4"]
    return rows, {"error": TARGET_ERROR, "rkmk4_opt_s": t["rkmk4_opt"], "rk4_s": t["rk4"],
                  "ratio": ratio, "target": 1.0}


def ensemble(backend, n, steps, repeats, gen=fused, devices=None):
    """One row of part 3: ``n`` trajectories of ``steps`` rkmk4 steps, ``save="final"``."""
    R0s = lf.SO3.exp(0.5 * np.random.default_rng(0).normal(size=(n, 3)))
    extra = {} if backend == "numpy" else {"devices": devices}

    def run():
        return lf.solve_ensemble(gen, R0s, (0.0, 1.0), n_steps=steps, method="rkmk4", action=ACTION,
                              backend=backend, save="final", **extra).y

    jax.block_until_ready(run())  # compile (JAX) / warm up (NumPy)
    wall, cpu, _ = timed(run, repeats)
    n_dev = None if backend == "numpy" else len(devices or jax.local_devices())
    row = {"backend": backend, "generator": gen.__name__, "devices": n_dev, "trajectories": n,
           "steps": steps, "seconds": wall, "ns_per_trajectory_step": 1e9 * wall / (n * steps),
           "cpu_ns_per_trajectory_step": 1e9 * cpu / (n * steps), "repeats": repeats}
    label = backend if backend == "numpy" else f"jax/{n_dev}"
    print(f"  {label:6s} {gen.__name__:7s} N = {n:6d} x {steps:4d} steps: "
          f"{row['ns_per_trajectory_step']:7.1f} ns per trajectory-step "
          f"(cpu {row['cpu_ns_per_trajectory_step']:.1f}), {wall:.2f} s", flush=True)
    return row


def ensembles(sizes):
    """Part 3: the ensemble rows, JAX (all devices, one device, 10^5) and NumPy; ``sizes``:
    :data:`FULL` or :data:`QUICK`."""
    one = jax.local_devices()[:1]
    rows = [row for gen in (fused, literal) for row in (
                ensemble("jax", 10_000, sizes["steps"], sizes["repeats"], gen=gen),
                ensemble("jax", 10_000, 300, REPEATS, gen=gen, devices=one),
                ensemble("jax", 100_000, sizes["big_steps"], 1, gen=gen))]
    return rows + [ensemble("jax", 10_000, 300, sizes["repeats"], gen=cheap),
                   ensemble("numpy", 10_000, 100, REPEATS),
                   ensemble("numpy", 100_000, sizes["numpy_big_steps"], 1)]


def ensemble_layouts(repeats, n=4096, steps=300):
    """Part 3b: one CPU device, ``n`` trajectories x ``steps`` rkmk4 steps of Example 23
    (``fused``): ``solve_ensemble`` (batch last inside the loop, blocks of 64), the
    trajectories-first ``vmap`` of ``lf.integrate`` (the layout before; one block of
    ``n``) and the vmapped :func:`bare_loop` in both layouts; round-robin, best of
    ``repeats``; nanoseconds per trajectory-step and the ratio to the bare loop."""
    one = jax.local_devices()[:1]
    R0s = jnp.asarray(lf.SO3.exp(0.5 * np.random.default_rng(0).normal(size=(n, 3))))
    R0t = jnp.moveaxis(R0s, 0, -1)
    bare = bare_loop(fused, steps)
    first = jax.jit(jax.vmap(lambda y: lf.integrate(fused, y, 0.0, 1.0, steps, method="rkmk4",
                                                    action=ACTION)))
    bare_first = jax.jit(jax.vmap(lambda y: bare(y, 0.0, 1.0)))
    bare_last = jax.jit(jax.vmap(lambda y: bare(y, 0.0, 1.0), in_axes=-1, out_axes=-1))
    calls = {
        "solve_ensemble": lambda: lf.solve_ensemble(fused, R0s, (0.0, 1.0), n_steps=steps,
                                                    method="rkmk4", action=ACTION, backend="jax",
                                                    save="final", devices=one).y,
        "vmap, trajectories first": lambda: first(R0s),
        "bare, trajectories first": lambda: bare_first(R0s),
        "bare, batch last": lambda: bare_last(R0t),
    }
    best = {name: np.inf for name in calls}
    for call in calls.values():
        jax.block_until_ready(call())  # compile
    for _ in range(repeats):  # round-robin: a burst of load hits every job alike
        for name, call in calls.items():
            best[name] = min(best[name], timed(call, 1)[0])
    floor = min(best["bare, trajectories first"], best["bare, batch last"])
    rows = [{"loop": name, "trajectories": n, "steps": steps, "devices": 1,
             "ns_per_trajectory_step": 1e9 * best[name] / (n * steps),
             "ratio_to_bare": best[name] / floor} for name in calls]
    for r in rows:
        print(f"  {r['loop']:26s}: {r['ns_per_trajectory_step']:6.1f} ns per trajectory-step, "
              f"/ bare {r['ratio_to_bare']:.2f}", flush=True)
    return rows


#: One process of part 4: compile times (first call minus a warm one) and the cache hits
CACHE_SCRIPT = r"""
import json, time, jax
jax.config.update("jax_enable_x64", True)
hits, spent = [], {"trace": 0.0, "lower": 0.0, "backend": 0.0}
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name.endswith("/cache_hits") else None)
STAGES = {"/jax/core/compile/jaxpr_trace_duration": "trace",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
          "/jax/core/compile/backend_compile_duration": "backend"}
def record(name, seconds, **kw):
    if name in STAGES:
        spent[STAGES[name]] += seconds
jax.monitoring.register_event_duration_secs_listener(record)
import lieflow as lf
from lieflow.examples import example23 as ex
out = {}
for method, options in (("rkmk87", {"rtol": 1e-8, "atol": 1e-8}), ("rkmk4", {"h": 0.01})):
    times = []
    for _ in range(2):
        start = time.perf_counter()
        jax.block_until_ready(lf.solve(ex.generator, ex.Y0, (0.0, 1.0), method=method,
                                       action=ex.ACTION, backend="jax", **options).y)
        times.append(time.perf_counter() - start)
    out[method] = times[0] - times[1]
out["hits"] = len(hits)
out.update({f"{k}_s": v for k, v in spent.items()})
print(json.dumps(out))
"""


def compile_cache():
    """Part 4: the solvers' compile times in a first and a second process on one cache."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "LIEFLOW_JAX_CACHE": cache}
        for process in ("first", "second"):
            out = subprocess.run([sys.executable, "-c", CACHE_SCRIPT], env=env, capture_output=True,
                                 text=True, timeout=600)
            if out.returncode != 0:
                raise RuntimeError(out.stderr[-2000:])
            row = {"process": process, **json.loads(out.stdout.strip().splitlines()[-1])}
            rows.append(row)
            print(f"  {process:6s} process: compile rkmk87 {row['rkmk87']:.2f} s, rkmk4 "
                  f"{row['rkmk4']:.2f} s; cache hits {row['hits']}; of all JAX's compiles there: "
                  f"tracing {row['trace_s']:.2f} s, lowering {row['lower_s']:.2f} s, XLA (or the "
                  f"cache) {row['backend_s']:.2f} s", flush=True)
    return rows


def fastest(rows, key):
    """The row of ``rows`` with the smallest ``key``."""
    return min(rows, key=lambda r: r[key])


def summarise(single, wp, ens):
    """The best of each part, against its target."""
    best_single = fastest(single, "us_per_step")
    example23_jax = [r for r in ens if r["backend"] == "jax" and r["generator"] != "cheap"]
    best_jax = fastest(example23_jax, "ns_per_trajectory_step")
    best_numpy = fastest([r for r in ens if r["backend"] == "numpy"], "ns_per_trajectory_step")
    return {
        "single_us_per_step": best_single["us_per_step"], "single_setting": best_single,
        "single_target_us": TARGET_US_PER_STEP,
        "compile_s": {f"{r['generator']}/unroll{r['unroll']}": r["compile_s"] for r in single},
        "time_to_error": wp,
        "ensemble_jax_ns": best_jax["ns_per_trajectory_step"],
        "ensemble_jax_devices": best_jax["devices"],
        "ensemble_jax_generator": best_jax["generator"],
        "ensemble_jax_one_device_ns": fastest([r for r in example23_jax if r["devices"] == 1],
                                              "ns_per_trajectory_step")["ns_per_trajectory_step"],
        "ensemble_jax_cheap_field_ns": next(r["ns_per_trajectory_step"] for r in ens
                                            if r["generator"] == "cheap"),
        "ensemble_numpy_ns": best_numpy["ns_per_trajectory_step"],
        "ensemble_speedup": best_numpy["ns_per_trajectory_step"] / best_jax["ns_per_trajectory_step"],
        "ensemble_target_ns": TARGET_NS_PER_TRAJECTORY_STEP,
        "ensemble_1e5": fastest([r for r in example23_jax if r["trajectories"] == 100_000],
                                "ns_per_trajectory_step"),
    }


def print_summary(summary):
    """The summary's figures against their targets."""
    best_single, wp, big = summary["single_setting"], summary["time_to_error"], summary["ensemble_1e5"]
    print(f"\nsingle trajectory: {summary['single_us_per_step']:.2f} us/step "
          f"(target <= {TARGET_US_PER_STEP}; {best_single['generator']}, unroll "
          f"{best_single['unroll']})")
    if wp["ratio"] is not None:
        print(f"time to 1e-8: rkmk4_opt {1e3 * wp['rkmk4_opt_s']:.2f} ms, rk4 {1e3 * wp['rk4_s']:.2f} "
              f"ms, ratio {wp['ratio']:.2f} (target <= 1)")
    print(f"ensemble: JAX {summary['ensemble_jax_ns']:.0f} ns ({summary['ensemble_jax_generator']}, "
          f"{summary['ensemble_jax_devices']} devices; one: "
          f"{summary['ensemble_jax_one_device_ns']:.0f}; cheap field, lieflow's part: "
          f"{summary['ensemble_jax_cheap_field_ns']:.0f}), NumPy {summary['ensemble_numpy_ns']:.0f} "
          f"ns per trajectory-step (target <= {TARGET_NS_PER_TRAJECTORY_STEP:.0f}); 10^5 x "
          f"{big['steps']}: {big['ns_per_trajectory_step']:.0f} ns ({big['generator']}, "
          f"{big['seconds']:.1f} s)")


def main(argv=None):
    """Run the benchmark's three parts, print the summary and write the results file."""
    args = parse_args("compiled", __doc__, argv)
    info = machine(jax)
    run = Run("compiled", f"the compiled path: JAX {info['jax']} on {info['jax_devices']}, "
              f"{info['cpus']} CPUs", args.quick, info)
    print("0. one trajectory against the bare loop (4 calls of the field per step)")
    bare = overhead(REPEATS + 2 if args.quick else 3 * REPEATS)
    print("1. single trajectory, Example 23, rkmk4, 10^4 steps")
    single = single_trajectory()
    print("2. time to error 1e-8, compiled rkmk4_opt vs rk4 (unroll 2)")
    wp_rows, wp = work_precision()
    print("3. ensembles, rkmk4 (save='final')")
    ens = ensembles(QUICK if args.quick else FULL)
    print("3b. ensemble layouts on one device against the vmapped bare loop")
    layouts = ensemble_layouts(REPEATS + 2)
    print("4. the compile cache: the same solvers in a first and a second process")
    cache = compile_cache()
    summary = summarise(single, wp, ens)
    summary["ensemble_layouts"] = layouts
    summary["compile_cache"] = {m: {"first_s": cache[0][m], "second_s": cache[1][m]}
                                for m in ("rkmk87", "rkmk4")}
    # wall time, round-robin: with XLA's loops compiled whole (jax_runtime.LOOP_FLAG) the
    # process CPU time read below the wall time in every row (down to 0.4x), so it is not
    # a measure of the loop's cost there
    summary["against_bare"] = {
        name: min((r for r in bare if r["loop"] == name), key=lambda r: r["ratio"])
        for name in ("rkmk4", "rkmk4 as called", "rk4", "rkmk4_opt")}
    print("\nagainst the bare loop (best unroll, wall time): " + ", ".join(
        f"{name} {r['ratio']:.2f}x (unroll {r['unroll']}, {r['kernels']['total']:.0f} kernels)"
        for name, r in summary["against_bare"].items()) + " (targets: rkmk4 <= 2.5, rk4 <= 1.5)")
    print_summary(summary)
    result = {"repeats": REPEATS, "against_bare": bare, "compile_cache": cache, "single": single, "work_precision": wp_rows, "ensembles": ens, "ensemble_layouts": layouts,
              "summary": summary}
    run.finish(result)
    return result


if __name__ == "__main__":
    main()
