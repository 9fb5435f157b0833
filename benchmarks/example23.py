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

Run ``python -m benchmarks.example23 [--quick]`` from the repository root (or ``make
bench``); the table is printed and everything is written to
``benchmarks/results/example23.json`` (``--quick``: every other ``h`` and tolerance, one
round, to ``example23_quick.json``).
"""

from __future__ import annotations

import math

import numpy as np

import lieflow as lf
from lieflow.examples import example23 as ex

from ._harness import (TARGET_ERROR, Run, guarded_lielab_jobs, job, lielab_example23, lielab_options,
                       lielab_runner, measure, median_us_per_step, parse_args, scipy_example23,
                       scipy_example23_final, time_to_error, verdict)

HS = (0.1, 0.05, 0.025, 0.0125, 0.005, 0.0025, 0.00125)  # rk4 needs 0.00125 to pass 1e-8
TOLS = (1e-3, 1e-5, 1e-7, 1e-9, 1e-11)
LIEFLOW_METHODS = ("rkmk4", "rkmk4_opt", "cf4", "rk4")
SCIPY_METHODS = ("RK45", "DOP853")
REPEATS = 3
#: --quick: every other size, both ends kept (so the runs still bracket 1e-8), one round
QUICK = {"hs": HS[::2], "tols": TOLS[::2], "repeats": 1}
TARGET_PER_STEP = 1.0   # lieflow rkmk4 / lielab RKMK4, microseconds per step
TARGET_TIME = 1.5       # rkmk4_opt / rk4, wall time to TARGET_ERROR


def row(solver, method, setting, R, steps, nfev, seconds):
    """One result: error against the reference, cost per step and per generator call."""
    return {"solver": solver, "method": method, "setting": setting, "steps": steps, "nfev": nfev,
            "error": ex.error(ex.reference(), R), "det_defect": ex.orthogonality(R)[0],
            "seconds": seconds, "us_per_step": 1e6 * seconds / steps,
            "us_per_nfev": 1e6 * seconds / nfev if nfev else math.nan, "final_state": R.tolist()}


def lieflow_job(method, h):
    """``lf.solve`` at fixed step ``h``: a job for :func:`measure`."""
    return job(lambda: lf.solve(ex.generator, ex.Y0, (0.0, ex.T1), h=h, method=method, action=ex.ACTION),
               f"lieflow {method} h={h}",
               lambda sol, seconds: row("lieflow", method, h, sol.y[-1], len(sol.t) - 1, sol.nfev, seconds))


def scipy_job(method, tol):
    """SciPy on the embedding at ``rtol = atol = tol``: a job for :func:`measure`."""
    return job(lambda: scipy_example23(method, tol), f"scipy {method} tol={tol}",
               lambda sol, seconds: row("scipy", method, tol, scipy_example23_final(sol), len(sol.t) - 1,
                                        sol.nfev, seconds))


def lielab_job(lielab, h):
    """lielab's RKMK4: ``MuntheKaas`` with the classical RK4 tableau, fixed step ``h``."""
    field, y0, span = lielab_example23(lielab)

    def result(sol, seconds):
        R = np.asarray(sol.y[-1][0].get_matrix())
        return row("lielab", "RKMK4", h, R, len(sol.t) - 1, field.nfev, seconds)

    return job(lielab_runner(lielab, field, y0, span, lielab_options(lielab, "RK4a", dt=h)),
               f"lielab RKMK4 h={h}", result)


def lielab_jobs(hs):
    """``(jobs, None)``, or ``([], reason)`` when lielab is absent or cannot run the problem."""
    return guarded_lielab_jobs(lambda lielab: [lielab_job(lielab, h) for h in hs],
                               lambda jobs: jobs[:1])


def select(rows, solver, method):
    """The rows of one solver's method."""
    return [r for r in rows if r["solver"] == solver and r["method"] == method]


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


def print_table(rows):
    """All runs, one block per solver and method."""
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


def print_ratios(result):
    """The two targets of :func:`ratios`, met or not."""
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


def main(argv=None):
    """Run the benchmark: the table, the two target ratios and the results file."""
    args = parse_args("example23", __doc__, argv)
    hs, tols, repeats = (QUICK["hs"], QUICK["tols"], QUICK["repeats"]) if args.quick else (HS, TOLS, REPEATS)
    run = Run("example23", f"Example 23 on SO(3), t in [0, {ex.T1:g}]; best of {repeats} runs each",
              args.quick)
    ex.reference()  # cached: not part of any timing
    lielab, lielab_reason = lielab_jobs(hs)
    rows = measure([lieflow_job(m, h) for m in LIEFLOW_METHODS for h in hs]
                   + [scipy_job(m, tol) for m in SCIPY_METHODS for tol in tols] + lielab, repeats)
    print_table(rows)
    result = ratios(rows, lielab_reason)
    print()
    print_ratios(result)
    run.finish({"repeats": repeats, "rows": rows, "ratios": result})


if __name__ == "__main__":
    main()
