"""Benchmark: Example 23 on SO(3) (t in [0, 10]), accuracy and cost, in one run.

Measured (best of 3 wall times, ``time.perf_counter``, the runs taken round-robin;
errors ``example23.error`` against ``example23.reference()``):

* lieflow ``rkmk4``, ``rkmk4_opt``, ``cf4`` and the extrinsic ``rk4`` at fixed steps
  ``h`` in ``HS``: error, seconds, microseconds per step and per generator call, and
  ``|det R - 1|`` (``rk4`` leaves SO(3); the Lie group methods stay on it);
* SciPy ``solve_ivp`` RK45 and DOP853 on the embedded 9-dimensional system
  (``example23.vector_field``) at ``rtol = atol`` in ``TOLS``: the same columns;
* lielab's RKMK4 (``MuntheKaas`` with the classical RK4 tableau, fixed steps), if
  ``lielab`` is importable: the same field (``example23.generator``), ``y0`` and steps.

Targets, both from this run:

1. lieflow ``rkmk4`` microseconds per step <= lielab RKMK4's (ratio <= 1), each the
   median over the step sizes (the cost per step does not depend on ``h``);
2. wall time of ``rkmk4_opt`` to reach error 1e-8 / that of ``rk4`` <= 1.5, each
   interpolated linearly in log(time) vs log(error) between its two bracketing runs;
   printed from the measured seconds and, less noisy, from steps times the method's
   median microseconds per step.

Run ``python benchmarks/example23.py`` (or ``make bench``); the table is printed and
everything is written to ``benchmarks/results/example23.json``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import solve_ivp

import lieflow as lf
from lieflow.examples import example23 as ex

HS = (0.1, 0.05, 0.025, 0.0125, 0.005, 0.0025, 0.00125)  # rk4 needs 0.00125 to pass 1e-8
TOLS = (1e-3, 1e-5, 1e-7, 1e-9, 1e-11)
LIEFLOW_METHODS = ("rkmk4", "rkmk4_opt", "cf4", "rk4")
SCIPY_METHODS = ("RK45", "DOP853")
REPEATS = 3
TARGET_ERROR = 1e-8
TARGET_PER_STEP = 1.0   # lieflow rkmk4 / lielab RKMK4, microseconds per step
TARGET_TIME = 1.5       # rkmk4_opt / rk4, wall time to TARGET_ERROR
RESULTS = Path(__file__).resolve().parent / "results" / "example23.json"


def measure(jobs, repeats=REPEATS):
    """Rows of ``jobs``, each a pair ``(run, finish)``: ``finish(run(), seconds) -> row``.

    Timed round-robin: each of the ``repeats`` rounds runs every job once, so a burst of
    load from elsewhere spreads over all jobs instead of hitting one; the fastest of the
    rounds is kept.
    """
    best, last = [math.inf] * len(jobs), [None] * len(jobs)
    for _ in range(repeats):
        for i, (run, _) in enumerate(jobs):
            start = time.perf_counter()
            last[i] = run()
            best[i] = min(best[i], time.perf_counter() - start)
    return [finish(out, seconds) for (_, finish), out, seconds in zip(jobs, last, best)]


def row(solver, method, setting, R, steps, nfev, seconds):
    """One result: error against the reference, cost per step and per generator call."""
    return {"solver": solver, "method": method, "setting": setting, "steps": steps, "nfev": nfev,
            "error": ex.error(ex.reference(), R), "det_defect": ex.orthogonality(R)[0],
            "seconds": seconds, "us_per_step": 1e6 * seconds / steps,
            "us_per_nfev": 1e6 * seconds / nfev if nfev else math.nan, "final_state": R.tolist()}


def checked(sol, what):
    if not sol.success:
        raise RuntimeError(f"{what}: {sol.message}")
    return sol


def lieflow_job(method, h):
    def run():
        return lf.solve(ex.generator, ex.Y0, (0.0, ex.T1), h=h, method=method, action=ex.ACTION)

    def finish(sol, seconds):
        checked(sol, f"lieflow {method} h={h}")
        return row("lieflow", method, h, sol.y[-1], len(sol.t) - 1, sol.nfev, seconds)

    return run, finish


def scipy_run(method, tol):
    """SciPy ``solve_ivp`` on Example 23's 9-dimensional embedding at ``rtol = atol = tol``."""
    return solve_ivp(ex.vector_field, (0.0, ex.T1), ex.Y0.ravel(), method=method, rtol=tol, atol=tol)


def scipy_job(method, tol):
    def run():
        return scipy_run(method, tol)

    def finish(sol, seconds):
        checked(sol, f"scipy {method} tol={tol}")
        return row("scipy", method, tol, sol.y[:, -1].reshape(3, 3), len(sol.t) - 1, sol.nfev, seconds)

    return run, finish


class LielabField:
    """``example23.generator`` in lielab's convention, ``(t, CompositeManifold) ->
    CompositeAlgebra``, counting its calls. lielab's default action is the left one,
    ``y <- exp(u) y``, as in Example 23."""

    def __init__(self, lielab):
        self.so, self.algebra = lielab.domain.so, lielab.domain.CompositeAlgebra
        self.nfev = 0

    def __call__(self, t, y):
        self.nfev += 1
        return self.algebra([self.so.from_vector(ex.generator(t, y[0].get_matrix()))])


def lielab_job(lielab, h):
    """lielab's RKMK4: ``MuntheKaas`` with the classical RK4 tableau, fixed step ``h``."""
    from lielab.integrate import HomogeneousIVPSystem, IVPMethod, IVPOptions, RungeKuttaCoefficients

    field = LielabField(lielab)
    system = HomogeneousIVPSystem(field)
    y0 = lielab.domain.CompositeManifold([lielab.domain.SO(ex.Y0)])
    options = IVPOptions()
    options.method = IVPMethod.MuntheKaas
    options.coefficients = RungeKuttaCoefficients.RK4a
    options.variable_time_step = False
    options.dt = h

    def run():
        field.nfev = 0
        return lielab.integrate.solve_ivp(system, [0.0, ex.T1], y0, options)

    def finish(sol, seconds):
        checked(sol, f"lielab RKMK4 h={h}")
        R = np.asarray(sol.y[-1][0].get_matrix())
        return row("lielab", "RKMK4", h, R, len(sol.t) - 1, field.nfev, seconds)

    return run, finish


def guarded_lielab_jobs(build, trials):
    """``(jobs, None)`` from ``build(lielab)``, or ``([], reason)`` when lielab is absent or
    a trial run of ``trials(jobs)`` fails (an API change shows here, not mid-benchmark)."""
    try:
        import lielab
    except ImportError as err:
        return [], f"lielab not installed ({err})"
    try:
        jobs = build(lielab)
        for run, finish in trials(jobs):
            finish(run(), 1.0)
    except Exception as err:  # e.g. another lielab version's API
        return [], f"lielab {getattr(lielab, '__version__', '?')} could not run: {type(err).__name__}: {err}"
    return jobs, None


def lielab_jobs(hs):
    """``(jobs, None)``, or ``([], reason)`` when lielab is absent or cannot run the problem."""
    return guarded_lielab_jobs(lambda lielab: [lielab_job(lielab, h) for h in hs],
                               lambda jobs: jobs[:1])


def select(rows, solver, method):
    return [r for r in rows if r["solver"] == solver and r["method"] == method]


def median_us_per_step(runs):
    """A fixed-step method costs the same per step at every ``h``: the median over the
    runs is its cost with the noise of single runs filtered out."""
    return float(np.median([r["us_per_step"] for r in runs]))


def time_to_error(runs, us_per_step=None, target=TARGET_ERROR):
    """Seconds to reach ``target``: log(seconds) linear in log(error) between the two runs
    that bracket it; ``None`` if no two do. A run costs its measured seconds or, given
    ``us_per_step``, ``steps * us_per_step`` (the same interpolation, less noise)."""
    def seconds(r):
        return r["seconds"] if us_per_step is None else 1e-6 * us_per_step * r["steps"]

    pts = sorted((r["error"], seconds(r)) for r in runs)
    for (e_lo, t_lo), (e_hi, t_hi) in zip(pts, pts[1:]):
        if e_lo <= target <= e_hi and e_lo < e_hi:
            w = math.log(target / e_hi) / math.log(e_lo / e_hi)
            return math.exp(math.log(t_hi) + w * math.log(t_lo / t_hi))
    return None


def time_ratio(rows, steady):
    """``rkmk4_opt`` / ``rk4`` time to ``TARGET_ERROR`` from the measured seconds, or
    (``steady``) from steps times the method's median microseconds per step."""
    t = {}
    for method in ("rkmk4_opt", "rk4"):
        runs = select(rows, "lieflow", method)
        t[method] = time_to_error(runs, median_us_per_step(runs) if steady else None)
    ratio = None if None in t.values() else t["rkmk4_opt"] / t["rk4"]
    return {"rkmk4_opt_s": t["rkmk4_opt"], "rk4_s": t["rk4"], "ratio": ratio}


def ratios(rows, lielab_reason):
    """The two target ratios, with the numbers they come from (``None`` when missing)."""
    out = {}
    if lielab_reason is None:
        ours, theirs = select(rows, "lieflow", "rkmk4"), select(rows, "lielab", "RKMK4")
        # the same method on the same ODE: the final states agree far below the errors
        same_h = {r["setting"]: r for r in ours}
        apart = max(ex.error(np.array(same_h[r["setting"]]["final_state"]), np.array(r["final_state"]))
                    for r in theirs)
        us_ours, us_theirs = median_us_per_step(ours), median_us_per_step(theirs)
        out["per_step"] = {"lieflow_rkmk4_us": us_ours, "lielab_rkmk4_us": us_theirs,
                           "ratio": us_ours / us_theirs, "target": TARGET_PER_STEP,
                           "max_final_state_difference": apart}
    else:
        out["per_step"] = {"skipped": lielab_reason}
    out["time_to_error"] = {"error": TARGET_ERROR, "target": TARGET_TIME,
                            "measured": time_ratio(rows, steady=False),
                            "steps_x_median_us": time_ratio(rows, steady=True)}
    return out


def blas():
    """The BLAS kernel in use (threadpoolctl), else numpy's build-time record."""
    try:
        from threadpoolctl import threadpool_info
        return "; ".join(f"{d.get('internal_api')} {d.get('version')} {d.get('architecture', '')} "
                         f"({d.get('num_threads')} threads)"
                         for d in threadpool_info() if d.get("user_api") == "blas")
    except ImportError:
        try:
            info = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
            return f"{info.get('name')} {info.get('version')} (built with; threadpoolctl not installed)"
        except Exception:  # older numpy: show_config(mode=...) does not exist
            return "unknown (threadpoolctl not installed)"


def machine():
    try:
        import lielab
        lielab_version = lielab.__version__
    except ImportError:
        lielab_version = None
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "lieflow": getattr(lf, "__version__", "?"),
            "lielab": lielab_version, "blas": blas(),
            "load_average": round(os.getloadavg()[0], 2)}  # other work on the machine slows every timing


def write_results(path, info, start, payload):
    """End a benchmark: the load average now into ``info``, one line to the terminal, and
    ``{"machine": info, **payload, "total_seconds": ...}`` to ``path`` as JSON."""
    total = time.perf_counter() - start
    info["load_average_after"] = round(os.getloadavg()[0], 2)
    print(f"\ntotal {total:.1f} s, load average {info['load_average']:.2f} at the start and "
          f"{info['load_average_after']:.2f} at the end ({info['cpus']} cpus); results in {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"machine": info, **payload, "total_seconds": total}, indent=2))


def print_table(rows):
    header = (f"{'solver':<8} {'method':<10} {'h / tol':>8} {'steps':>6} {'nfev':>7} {'error':>9} "
              f"{'|det-1|':>8} {'seconds':>8} {'us/step':>8} {'us/nfev':>8}")
    print(header)
    print("-" * len(header))
    previous = None
    for r in rows:
        if previous is not None and (r["solver"], r["method"]) != previous:
            print()
        previous = (r["solver"], r["method"])
        print(f"{r['solver']:<8} {r['method']:<10} {r['setting']:>8g} {r['steps']:>6} {r['nfev']:>7} "
              f"{r['error']:>9.2e} {r['det_defect']:>8.1e} {r['seconds']:>8.4f} "
              f"{r['us_per_step']:>8.1f} {r['us_per_nfev']:>8.1f}")


def verdict(ratio, target):
    return f"ratio {ratio:.2f}, target <= {target:g}: {'met' if ratio <= target else 'NOT met'}"


def print_ratios(result):
    per_step = result["per_step"]
    if "skipped" in per_step:
        print(f"(1) lieflow rkmk4 vs lielab RKMK4 us/step: skipped: {per_step['skipped']}")
    else:
        print(f"(1) median us/step over all h: lieflow rkmk4 {per_step['lieflow_rkmk4_us']:.1f}, "
              f"lielab RKMK4 {per_step['lielab_rkmk4_us']:.1f}: "
              f"{verdict(per_step['ratio'], per_step['target'])}")
        print(f"    same ODE check: lielab and lieflow rkmk4 final states differ by at most "
              f"{per_step['max_final_state_difference']:.1e} rad over all h")
    tte = result["time_to_error"]
    print(f"(2) wall time to error {tte['error']:g}, rkmk4_opt / rk4:")
    for label, key in (("measured seconds", "measured"), ("steps x median us/step", "steps_x_median_us")):
        t = tte[key]
        if t["ratio"] is None:
            missing = " and ".join(m for m in ("rkmk4_opt", "rk4") if t[f"{m}_s"] is None)
            print(f"    {label:<23} no two runs of {missing} bracket it; extend HS")
        else:
            print(f"    {label:<23} {t['rkmk4_opt_s']:.4f} s / {t['rk4_s']:.4f} s: "
                  f"{verdict(t['ratio'], tte['target'])}")


def main():
    start = time.perf_counter()
    info = machine()
    print("Example 23 on SO(3), t in [0, 10]; best of", REPEATS, "runs each")
    print(", ".join(f"{k}: {v}" for k, v in info.items()), "\n")
    ex.reference()  # cached: not part of any timing
    lielab, lielab_reason = lielab_jobs(HS)
    rows = measure([lieflow_job(m, h) for m in LIEFLOW_METHODS for h in HS]
                   + [scipy_job(m, tol) for m in SCIPY_METHODS for tol in TOLS] + lielab)
    print_table(rows)
    result = ratios(rows, lielab_reason)
    print()
    print_ratios(result)
    write_results(RESULTS, info, start, {"repeats": REPEATS, "rows": rows, "ratios": result})


if __name__ == "__main__":
    main()
