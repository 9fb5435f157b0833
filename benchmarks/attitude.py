"""Benchmark: attitude of the torque-free spacecraft over 1000 s, on S^3 and SO(3), against SciPy.

The tumbling spacecraft of :mod:`lieflow.examples.spacecraft` (``I = diag(10, 20, 30)``,
``w0 = (0.1, 2, 0.05)`` rad/s, 57 periods of the Dzhanibekov flip) over ``t in [0, T1]``.
Error: the attitude angle ``||log(R_ref^T R)||`` (rad) at ``T1`` against SciPy DOP853 at
rtol = atol = 1e-13 on the embedded system (checked against lieflow rkmk87 at 1e-13).

Measured (wall time, best of ``REPEATS`` round-robin for runs under ``LONG_S`` seconds, one
run otherwise):

* lieflow ``solve_second_order`` on ``S3 x R^3`` and ``SO3 x R^3`` (``direct``, the
  example's default) with NumPy and compiled (``backend="jax"``, the first call, which
  compiles, reported apart): fixed steps (``rkmk4``, ``rkmk4_opt``, ``cf4``) and adaptive
  (``rkmk45``, ``rkmk87`` at ``rtol = atol``), and ``semidirect`` rkmk4 (``S3 x| R^3``,
  ``SO3 x| so(3)``) for the per-step comparison;
* SciPy ``solve_ivp`` DOP853 and RK45 on what users write today: the quaternion kinematics
  ``q' = q (w/2, 0)`` (scalar last) with Euler's equations, 7 numbers; rows ``scipy`` read
  the attitude from ``q`` as it is, rows ``scipy+renorm`` from ``q / |q|`` (after the solve).

Columns: steps, ``accel`` calls, error, ``max | |q| - 1 |`` over the run (SO(3) rows:
``max ||R^T R - I||``), seconds, microseconds per step.

Targets, from one run: (a) microseconds per step of S^3 over SO(3), same method, step and
formulation (median over the fixed-step pairs), at most 0.8, on NumPy and on JAX; (b) the
wall time for lieflow's fastest configuration to reach error 1e-8 over SciPy's fastest
(log-log interpolation between the bracketing runs, ``_harness.time_to_error``), below
1, with lieflow's ``| |q| - 1 |`` at round-off.

Run ``python -m benchmarks.attitude [--quick]`` from the repository root; results go to
``benchmarks/results/attitude.json`` (``--quick``: fewer runs, one round, to
``attitude_quick.json``).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from lieflow.examples import spacecraft as sc

from ._harness import (TARGET_ERROR, Run, checked, jax_runtime, measure, parse_args,
                       time_to_error, verdict)

T1 = 1000.0
#: (backend, method, formulation) -> fixed steps; NumPy's reach only 1.5e-5 rad at
#: h = 0.02 (1e-8 needs h ~ 0.004, 2.5e5 steps: minutes per run), JAX's bracket 1e-8
FIXED = {("numpy", m, "direct"): (0.02,) for m in ("rkmk4", "rkmk4_opt", "cf4")}
FIXED.update({("jax", m, "direct"): (0.01, 0.005, 0.0025) for m in ("rkmk4", "rkmk4_opt", "cf4")})
#: semidirect rkmk4 for the per-step comparison only (NumPy: ~0.9 ms a step, so a long h)
FIXED.update({("numpy", "rkmk4", "semidirect"): (0.1,), ("jax", "rkmk4", "semidirect"): (0.01,)})
#: (backend, method) -> rtol = atol; NumPy's rkmk45 would need 3e-13 (~70 s a run)
ADAPTIVE = {("numpy", "rkmk87"): (1e-11, 3e-12, 1e-12),
            ("jax", "rkmk87"): (1e-11, 3e-12, 1e-12, 3e-13),
            ("jax", "rkmk45"): (1e-12, 3e-13, 1e-13)}
SCIPY = {"DOP853": (1e-10, 1e-11, 3e-12, 1e-12, 3e-13), "RK45": (1e-11, 1e-12, 1e-13)}
REPEATS, LONG_S = 3, 2.0
TARGET_PER_STEP, TARGET_TIME = 0.8, 1.0
#: --quick: fewer steps and tolerances (the ends that bracket 1e-8 kept), one round
QUICK = {"fixed": {("numpy", "rkmk4", "direct"): (0.02,), ("jax", "rkmk4", "direct"): (0.005, 0.0025),
                   ("jax", "rkmk4", "semidirect"): (0.01,)},
         "adaptive": {("numpy", "rkmk87"): (1e-11,), ("jax", "rkmk87"): (1e-11, 1e-12, 3e-13)},
         "scipy": {"DOP853": (1e-11, 1e-12, 3e-13), "RK45": (1e-11,)}, "repeats": 1}


def quaternion_rhs(t, z):
    """What a user writes: ``z = (q, w)`` (7,), ``q' = q (w/2, 0)`` (Hamilton, scalar last),
    ``w' = I^{-1} ((I w) x w)``."""
    x, y, s, c = z[:4]
    wx, wy, wz = w = z[4:]
    q_dot = 0.5 * np.array([c * wx + y * wz - s * wy, c * wy + s * wx - x * wz,
                            c * wz + x * wy - y * wx, -x * wx - y * wy - s * wz])
    return np.concatenate([q_dot, np.cross(sc.INERTIA * w, w) / sc.INERTIA])


def row(reference, solver, group, method, formulation, setting, g, w, defect, nfev, seconds):
    """One result: the error of the final attitude ``g[-1]`` and rates ``w[-1]`` against
    ``reference`` (``(g, w)`` at ``T1``) and the cost."""
    steps = len(g) - 1
    return {"solver": solver, "group": group, "method": method, "formulation": formulation,
            "setting": setting, "steps": steps, "nfev": int(nfev),
            "error": sc.attitude_error(reference[0], g[-1]),
            "error_w": float(np.linalg.norm(reference[1] - w[-1])), "unit_defect": defect,
            "seconds": seconds, "us_per_step": 1e6 * seconds / steps}


def lieflow_job(reference, backend, group, method, formulation, h=None, tol=None):
    """One lieflow run: fixed step ``h`` or ``rtol = atol = tol``; a ``(run, finish)`` pair."""
    options = {} if tol is None else {"rtol": tol, "atol": tol}
    solver = "lieflow" if backend == "numpy" else "lieflow-jax"

    def run():
        sol = sc.run(group, method, h, T1, formulation=formulation, backend=backend, **options)
        if backend == "jax":
            sol.g.block_until_ready()  # JAX dispatches lazily
        return sol

    def finish(sol, seconds):
        checked(sol, f"{solver} {group} {method} {h or tol}")
        g, w = np.asarray(sol.g), np.asarray(sol.w)
        return row(reference, solver, group, method, formulation, h or tol, g, w,
                   sc.unit_defect(sol), sol.nfev, seconds)

    return run, finish


def scipy_job(reference, method, tol):
    """SciPy ``solve_ivp`` on :func:`quaternion_rhs` at ``rtol = atol = tol``; its finish
    gives two rows, the attitude from ``q`` (``scipy``) and from ``q / |q|`` (``scipy+renorm``)."""
    z0 = np.concatenate([sc.initial_attitude("S3"), sc.W0])

    def run():
        sol = solve_ivp(quaternion_rhs, (0.0, T1), z0, method=method, rtol=tol, atol=tol)
        q = sol.y[:4].T
        return sol, q / np.linalg.norm(q, axis=-1, keepdims=True)  # the renormalisation, timed

    def finish(out, seconds):
        sol, unit = out
        if not sol.success:
            raise RuntimeError(f"scipy {method} {tol}: {sol.message}")
        q, w = sol.y[:4].T, sol.y[4:].T
        drift = float(np.max(np.abs(np.linalg.norm(q, axis=-1) - 1.0)))
        renorm = float(np.max(np.abs(np.linalg.norm(unit, axis=-1) - 1.0)))
        return [row(reference, solver, "quaternion", method, "embedded", tol, g, w, defect,
                    sol.nfev, seconds)
                for solver, g, defect in (("scipy", q, drift), ("scipy+renorm", unit, renorm))]

    return run, finish


def timed_rows(jobs, repeats):
    """The rows of ``jobs`` (flattened), each timed by its best of ``repeats`` rounds, or
    by one run when that took at least ``LONG_S`` seconds."""
    first = measure(jobs, 1)
    short = [i for i, r in enumerate(first) if _seconds(r) < LONG_S]
    again = measure([jobs[i] for i in short], repeats - 1) if repeats > 1 and short else []
    for i, r in zip(short, again):
        if _seconds(r) < _seconds(first[i]):
            first[i] = r
    return [r for out in first for r in (out if isinstance(out, list) else [out])]


def _seconds(out):
    return (out[0] if isinstance(out, list) else out)["seconds"]


def compile_jax(jobs):
    """Call each compiled-path job once (it compiles; untimed) and return
    ``{label: the slowest first call}`` (seconds; a new step count may compile again);
    no jobs without JAX."""
    try:
        jax_runtime()  # JAX with float64 (lieflow leaves x64 to its user)
    except ImportError:
        print("JAX not installed: no compiled-path rows (pip install 'lieflow[jax]')")
        return [], {}
    first = {}
    for label, (run, _) in jobs:
        start = time.perf_counter()
        run()
        first[label] = max(first.get(label, 0.0), time.perf_counter() - start)
    return [j for _, j in jobs], first


def jobs_of(config, reference):
    """``(jobs, jax_jobs)``: the NumPy-path and SciPy jobs, and the compiled-path jobs as
    ``(label, job)`` pairs, for both groups."""
    jobs, jax_jobs = [], []
    specs = [(b, m, f, h, None) for (b, m, f), hs in config["fixed"].items() for h in hs]
    specs += [(b, m, "direct", None, tol) for (b, m), tols in config["adaptive"].items()
              for tol in tols]
    for backend, method, formulation, h, tol in specs:
        for group in sc.GROUPS:
            job = lieflow_job(reference, backend, group, method, formulation, h, tol)
            if backend == "jax":
                jax_jobs.append((f"{group} {method} {formulation}", job))
            else:
                jobs.append(job)
    jobs += [scipy_job(reference, m, tol) for m, tols in config["scipy"].items() for tol in tols]
    return jobs, jax_jobs


def by_config(rows):
    """Rows by ``(solver, group, method, formulation)``, in table order."""
    out = {}
    for r in rows:
        out.setdefault((r["solver"], r["group"], r["method"], r["formulation"]), []).append(r)
    return out


def per_step_ratios(rows):
    """Target (a): us/step of S^3 over SO(3) for each fixed-step pair (same solver, method,
    formulation, h), and their median per solver and formulation."""
    fixed = {(r["solver"], r["group"], r["method"], r["formulation"], r["setting"]): r
             for r in rows if r["method"] in ("rkmk4", "rkmk4_opt", "cf4")}
    pairs = {}
    for (solver, group, method, form, h), r in fixed.items():
        so3 = fixed.get((solver, "SO3", method, form, h))
        if group == "S3" and so3:
            pairs[f"{solver} {method} {form} h={h:g}"] = r["us_per_step"] / so3["us_per_step"]
    medians = {}
    for solver in ("lieflow", "lieflow-jax"):
        for form in ("direct", "semidirect"):
            mine = [v for k, v in pairs.items() if k.startswith(f"{solver} ") and f" {form} " in k]
            if mine:
                medians[f"{solver} {form}"] = float(np.median(mine))
    return {"pairs": pairs, "medians": medians, "target": TARGET_PER_STEP}


def time_targets(rows):
    """Target (b): every configuration's time to ``TARGET_ERROR``, the fastest lieflow one
    (overall and NumPy only) over the fastest SciPy one, and the defects of the fastest."""
    configs = by_config(rows)
    times = {" ".join(k): time_to_error(rs, target=TARGET_ERROR) for k, rs in configs.items()}

    def best(prefixes):
        ok = {k: t for k, t in times.items() if t and k.split()[0] in prefixes}
        return min(ok.items(), key=lambda kv: kv[1], default=(None, None))

    theirs = best(("scipy", "scipy+renorm"))
    out = {"error": TARGET_ERROR, "time_to_error_s": times, "best_scipy": theirs,
           "target": TARGET_TIME}
    for label, prefixes in (("any", ("lieflow", "lieflow-jax")), ("numpy", ("lieflow",))):
        ours = best(prefixes)
        out[f"best_lieflow_{label}"] = ours
        out[f"ratio_{label}"] = ours[1] / theirs[1] if ours[1] and theirs[1] else None
        out[f"defect_{label}"] = (max(r["unit_defect"] for r in configs[tuple(ours[0].split())])
                                  if ours[0] else None)
    return out


#: the table's columns: (row key, title, alignment and width, number format)
COLUMNS = (("solver", "solver", "<12", ""), ("group", "group", "<10", ""),
           ("method", "method", "<9", ""), ("formulation", "form", "<10", ""),
           ("setting", "h / tol", ">8", "g"), ("steps", "steps", ">7", ""),
           ("nfev", "nfev", ">8", ""), ("error", "error", ">9", ".2e"),
           ("unit_defect", "defect", ">8", ".1e"), ("seconds", "seconds", ">8", ".3f"),
           ("us_per_step", "us/step", ">8", ".1f"))


def print_table(rows):
    """All runs, one block per configuration, in :data:`COLUMNS`."""
    header = " ".join(f"{title:{width}}" for _, title, width, _ in COLUMNS)
    print(header + "\n" + "-" * len(header))
    for rs in by_config(rows).values():
        for r in rs:
            print(" ".join(f"{r[key]:{width}{fmt}}" for key, _, width, fmt in COLUMNS))
        print()
    print("defect: max | |q| - 1 | over the run (S3, SciPy), max ||R^T R - I|| (SO3)\n")


def print_targets(per_step, timing, compile_s):
    """Both targets, with the figures they come from."""
    print("(a) us/step on S^3 / on SO(3), same method, h and formulation:")
    for key, ratio in per_step["pairs"].items():
        print(f"  {key:<38} {ratio:.2f}")
    for key, ratio in per_step["medians"].items():
        print(f"  median {key:<31} {verdict(ratio, per_step['target'])}")
    print(f"\n(b) time to attitude error {timing['error']:g} rad at t = {T1:g} s:")
    for key, seconds in timing["time_to_error_s"].items():
        print(f"  {key:<38} {'not bracketed' if seconds is None else f'{seconds:.3f} s':>14}")
    theirs, t_theirs = timing["best_scipy"]
    for label in ("any", "numpy"):
        ours, t_ours, ratio = (*timing[f"best_lieflow_{label}"], timing[f"ratio_{label}"])
        if ratio is None:
            print(f"  lieflow ({label} backend): no ratio (no pair of runs brackets the target)")
            continue
        print(f"  lieflow best ({label} backend: {ours}) {t_ours:.3f} s / SciPy best ({theirs}) "
              f"{t_theirs:.3f} s: {verdict(ratio, timing['target'])}; "
              f"its max defect {timing[f'defect_{label}']:.1e}")
    for key, seconds in compile_s.items():
        print(f"compiled path, first call (compiles): {key}: {seconds:.2f} s")


def reference_state():
    """``(q, w)`` at ``T1`` from DOP853 at 1e-13, and its distance (rad) from lieflow
    rkmk87 at 1e-13 (compiled path when JAX is there: seconds instead of a minute)."""
    ref = sc.reference_solution(T1)
    try:
        jax_runtime()  # JAX with float64 (lieflow leaves x64 to its user)
        backend = "jax"
    except ImportError:
        backend = "numpy"
    check = sc.run("S3", "rkmk87", None, T1, rtol=1e-13, atol=1e-13, backend=backend)
    return (ref.g[-1], ref.w[-1]), sc.attitude_error(ref.g[-1], np.asarray(check.g[-1]))


def main(argv=None):
    """Run the benchmark: the table, both targets and the results file."""
    args = parse_args("attitude", __doc__, argv)
    config = QUICK if args.quick else {"fixed": FIXED, "adaptive": ADAPTIVE, "scipy": SCIPY,
                                       "repeats": REPEATS}
    run = Run("attitude", f"torque-free spacecraft, t in [0, {T1:g}] s, attitude error against "
              f"DOP853 (1e-13); best of {config['repeats']} (runs under {LONG_S:g} s)", args.quick)
    reference, check = reference_state()
    print(f"reference: DOP853 at 1e-13 on the embedding; lieflow rkmk87 at 1e-13 is {check:.1e} "
          "rad from it\n")
    jobs, jax_jobs = jobs_of(config, reference)
    compiled, compile_s = compile_jax(jax_jobs)
    rows = timed_rows(jobs + compiled, config["repeats"])
    print_table(rows)
    per_step, timing = per_step_ratios(rows), time_targets(rows)
    print_targets(per_step, timing, compile_s)
    run.finish({"t1": T1, "repeats": config["repeats"], "long_s": LONG_S, "reference_check": check,
                "rows": rows, "per_step": per_step, "time_to_error": timing, "compile_s": compile_s})


if __name__ == "__main__":
    main()
