"""Benchmark: the multirotor of seed Example 2 on SE(3), accuracy and cost, in one run.

The flight of :mod:`lieflow.examples.multirotor` (hover, then a climbing turn) over
``t in [0, T1]``. Errors at ``T1`` against SciPy DOP853 at rtol = atol = 1e-13 on the
embedded system: ``max(attitude error ||log(R_ref^T R)||, position error ||p - p_ref||)``
(the attitude loop damps attitude errors, so the position error dominates).

Measured (best of ``REPEATS`` wall times, taken round-robin by
``benchmarks._harness.measure``):

* lieflow ``solve_second_order`` with ``rkmk4``, ``rkmk4_opt``, ``cf4`` and ``rkmk6`` on
  ``SE(3) x| se(3)`` (``semidirect``) and on ``SE(3) x R^6`` (``direct``), and ``rk4`` on the
  direct product, which is classical RK4 on the embedding, at fixed steps; and the
  embedded pairs ``rkmk87`` (DOP853's tableau as RKMK) and ``rkmk45`` with adaptive steps
  at ``rtol = atol`` (column ``h / tol``);
* the same ``rkmk87`` runs on the compiled path (``backend="jax"``, solver
  ``lieflow-jax``; the example's ``accel`` traces), when JAX is installed: the first
  call compiles (its time is reported as ``compile_s``, once per formulation, as the
  tolerances are run-time arguments), the timed calls reuse it;
* SciPy ``solve_ivp`` DOP853 and RK45 on the embedded system (pose as 16 numbers, body
  velocity as 6; :func:`lieflow.second_order.solve_embedded`, what a user would otherwise
  write) at ``rtol = atol`` in ``TOLS``.

Target: at error 1e-8, the wall time of lieflow's fastest intrinsic method is at most
that of SciPy's fastest (ratio <= 1), each interpolated in log(time) vs log(error)
between its two bracketing runs; stated for the NumPy path and, separately, for the
compiled path (compilation excluded, reported beside it). ``rk4`` and SciPy leave SE(3)
(column ``|RtR-I|``).

Run ``python -m benchmarks.second_order [--quick]`` from the repository root; the table
is printed and everything is written to ``benchmarks/results/second_order.json``
(``--quick``: fewer tolerances, one round, to ``second_order_quick.json``).
"""

from __future__ import annotations

import time

import numpy as np

import lieflow as lf
from lieflow.examples import multirotor as mr

from ._harness import (MULTIROTOR_T1 as T1, jax_runtime, TARGET_ERROR, Run, checked, measure,
                       median_us_per_step, parse_args, scipy_multirotor, time_to_error)

#: (method, formulation) -> fixed steps; each list brackets error 1e-8
LIEFLOW_RUNS = {("rkmk4", "semidirect"): (0.04, 0.02, 0.01), ("rkmk4", "direct"): (0.04, 0.02, 0.01),
                ("rkmk4_opt", "semidirect"): (0.04, 0.02, 0.01), ("rkmk4_opt", "direct"): (0.04, 0.02, 0.01),
                ("cf4", "semidirect"): (0.04, 0.02, 0.01), ("cf4", "direct"): (0.04, 0.02, 0.01),
                ("rkmk6", "semidirect"): (0.2, 0.1, 0.05), ("rkmk6", "direct"): (0.2, 0.1, 0.05),
                ("rk4", "direct"): (0.04, 0.02, 0.01)}
#: (method, formulation) -> rtol = atol of adaptive runs
#: (half-decade steps near the target: error against tolerance is far from a power law
#: there, for every solver, so decade steps would misplace the crossing)
LIEFLOW_ADAPTIVE = {("rkmk87", "semidirect"): (1e-6, 5e-7, 2e-7, 1e-7, 1e-8),
                    ("rkmk87", "direct"): (1e-6, 5e-7, 2e-7, 1e-7, 1e-8),
                    ("rkmk45", "direct"): (1e-8, 5e-9, 2e-9, 1e-9, 1e-10)}
#: the compiled path: (method, formulation) -> rtol = atol (lieflow-jax rows)
JAX_ADAPTIVE = {("rkmk87", "direct"): (1e-6, 5e-7, 2e-7, 1e-7, 1e-8)}
SCIPY_METHODS = ("DOP853", "RK45")
TOLS = (1e-6, 5e-7, 2e-7, 1e-7, 5e-8, 2e-8, 1e-8, 1e-9, 1e-10, 1e-11)
REPEATS = 3
TARGET_RATIO = 1.0


def quick(runs):
    """--quick: every other tolerance of each adaptive solver, the first and last kept (so
    the runs still bracket 1e-8)."""
    return {key: tols[:-1:2] + tols[-1:] for key, tols in runs.items()}


#: --quick: fewer tolerances, the fixed steps as they are (3 each, all needed to bracket
#: 1e-8), one round
QUICK = {"adaptive": quick(LIEFLOW_ADAPTIVE), "jax": quick(JAX_ADAPTIVE),
         "tols": TOLS[:-1:2] + TOLS[-1:], "repeats": 1}


def row(solver, method, formulation, setting, sol, reference, seconds):
    """One result: errors at T1, distance from SE(3), cost."""
    checked(sol, f"{solver} {method} {setting}")
    g = np.asarray(sol.g)  # JAX arrays on the compiled path
    angle, distance = mr.pose_error(reference.g[-1], g[-1])
    R = g[-1, :3, :3]
    steps = len(sol.t) - 1
    return {"solver": solver, "method": method, "formulation": formulation, "setting": setting,
            "steps": steps, "nfev": int(sol.nfev), "error_attitude": float(angle),
            "error_position": float(distance), "error": float(max(angle, distance)),
            "so3_defect": float(np.linalg.norm(R.T @ R - np.eye(3))), "seconds": seconds,
            "us_per_step": 1e6 * seconds / steps}


def lieflow_job(method, formulation, h, reference, tol=None):
    """Fixed step ``h``, or adaptive steps at ``rtol = atol = tol`` when ``h`` is None."""
    options = {} if tol is None else {"rtol": tol, "atol": tol}
    return (lambda: mr.run(method, h, T1, formulation, **options),
            lambda sol, seconds: row("lieflow", method, formulation, h or tol, sol, reference, seconds))


def jax_run(method, formulation, tol):
    """One adaptive solve on the compiled path, its result ready (JAX dispatches lazily)."""
    sol = lf.solve_second_order(mr.accel, mr.Q0, mr.V0, (0.0, T1), group=mr.SE3, method=method,
                             formulation=formulation, rtol=tol, atol=tol, backend="jax")
    sol.g.block_until_ready()
    return sol


def jax_jobs(reference, runs):
    """The compiled-path jobs of ``runs`` (``(method, formulation) -> tolerances``) and
    ``{"method formulation": compile seconds}``; none without JAX."""
    try:
        jax_runtime()  # JAX with float64 (lieflow leaves x64 to its user)
    except ImportError:
        print("JAX not installed: no compiled-path rows (pip install 'lieflow[jax]')")
        return [], {}
    jobs, compile_s = [], {}
    for (method, formulation), tols in runs.items():
        start = time.perf_counter()
        jax_run(method, formulation, tols[0])  # compiles; the tolerances reuse it
        compile_s[f"{method} {formulation}"] = time.perf_counter() - start
        jobs += [(lambda m=method, f=formulation, tol=tol: jax_run(m, f, tol),
                  lambda sol, seconds, m=method, f=formulation, tol=tol:
                  row("lieflow-jax", m, f, tol, sol, reference, seconds)) for tol in tols]
    return jobs, compile_s


def scipy_job(method, tol, reference):
    """SciPy on the embedding at ``rtol = atol = tol``: a ``(run, finish)`` pair."""
    return (lambda: scipy_multirotor(method, tol, T1),
            lambda sol, seconds: row("scipy", method, "embedded", tol, sol, reference, seconds))


def groups(rows):
    """Rows by ``(solver, method, formulation)``, in table order."""
    out = {}
    for r in rows:
        out.setdefault((r["solver"], r["method"], r["formulation"]), []).append(r)
    return out


def verdict(rows, steady):
    """Time to ``TARGET_ERROR`` of every solver, the best of each side and their ratio.

    ``steady``: a run costs its steps times the solver's median microseconds per step
    (less noise) instead of its measured seconds.
    """
    times = {" ".join(key): time_to_error(rs, median_us_per_step(rs) if steady else None,
                                          target=TARGET_ERROR)
             for key, rs in groups(rows).items()}

    def best(solver):
        ok = {k: t for k, t in times.items() if k.split()[0] == solver and " rk4 " not in k and t}
        return min(ok.items(), key=lambda kv: kv[1], default=(None, None))

    best_theirs = best("scipy")
    out = {"error": TARGET_ERROR, "time_to_error_s": times, "best_scipy": best_theirs,
           "target": TARGET_RATIO}
    for solver, label in (("lieflow", "numpy"), ("lieflow-jax", "jax")):
        ours = best(solver)
        out[f"best_lieflow_{label}"] = ours
        out[f"ratio_{label}"] = ours[1] / best_theirs[1] if ours[1] and best_theirs[1] else None
    return out


def print_table(rows):
    """All runs, one block per solver, method and formulation."""
    header = (f"{'solver':<11} {'method':<10} {'formulation':<11} {'h / tol':>8} {'steps':>6} {'nfev':>7} "
              f"{'attitude':>9} {'position':>9} {'|RtR-I|':>8} {'seconds':>8} {'us/step':>8}")
    print(header + "\n" + "-" * len(header))
    for rs in groups(rows).values():
        for r in rs:
            print(f"{r['solver']:<11} {r['method']:<10} {r['formulation']:<11} {r['setting']:>8g} "
                  f"{r['steps']:>6} {r['nfev']:>7} {r['error_attitude']:>9.2e} {r['error_position']:>9.2e} "
                  f"{r['so3_defect']:>8.1e} {r['seconds']:>8.3f} {r['us_per_step']:>8.0f}")
        print()


def print_verdict(results):
    """Every solver's time to ``TARGET_ERROR`` and the target ratios of both paths."""
    measured, steady = results["measured"], results["steps_x_median_us"]
    print(f"time to error {measured['error']:g} (attitude and position): measured seconds, "
          "and steps x median us/step")
    for key, seconds in measured["time_to_error_s"].items():
        other = steady["time_to_error_s"][key]
        cells = ["not bracketed" if x is None else f"{x:.3f} s" for x in (seconds, other)]
        print(f"  {key:<32} {cells[0]:>14} {cells[1]:>14}")
    for label, result in (("measured", measured), ("steps x median us/step", steady)):
        theirs, t_theirs = result["best_scipy"]
        for path in ("numpy", "jax"):
            ours, t_ours = result[f"best_lieflow_{path}"]
            ratio = result[f"ratio_{path}"]
            if ratio is None:
                print(f"{label}, {path} path: no ratio (no pair of runs brackets the target)")
                continue
            met = "met" if ratio <= result["target"] else "NOT met"
            print(f"{label}, {path} path: best lieflow ({ours}) {t_ours:.4f} s / best SciPy ({theirs}) "
                  f"{t_theirs:.4f} s = {ratio:.2f} (target <= {result['target']:g}: {met})")
    for key, seconds in results["compile_s"].items():
        print(f"compiled path: first call (compiles) {key}: {seconds:.1f} s")


def main(argv=None):
    """Run the benchmark: the table, the verdict on both paths and the results file."""
    args = parse_args("second_order", __doc__, argv)
    config = QUICK if args.quick else {"adaptive": LIEFLOW_ADAPTIVE, "jax": JAX_ADAPTIVE,
                                       "tols": TOLS, "repeats": REPEATS}
    run = Run("second_order", f"multirotor (seed Example 2) on SE(3), t in [0, {T1:g}]; best of "
              f"{config['repeats']} runs each", args.quick)
    reference = mr.reference_solution(T1)  # not part of any timing
    jobs = [lieflow_job(m, f, h, reference) for (m, f), hs in LIEFLOW_RUNS.items() for h in hs]
    jobs += [lieflow_job(m, f, None, reference, tol) for (m, f), tols in config["adaptive"].items()
             for tol in tols]
    jobs += [scipy_job(m, tol, reference) for m in SCIPY_METHODS for tol in config["tols"]]
    compiled, compile_s = jax_jobs(reference, config["jax"])
    rows = measure(jobs + compiled, config["repeats"])
    print_table(rows)
    result = {"measured": verdict(rows, steady=False), "steps_x_median_us": verdict(rows, steady=True),
              "compile_s": compile_s}
    print_verdict(result)
    run.finish({"t1": T1, "repeats": config["repeats"], "rows": rows, "verdict": result})


if __name__ == "__main__":
    main()
