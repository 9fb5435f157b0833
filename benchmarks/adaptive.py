"""Benchmark: adaptive steps, work-precision on Example 23 and the multirotor, in one run.

Two problems, errors at the final time against a SciPy DOP853 reference at
rtol = atol = 1e-13:

* Example 23 on SO(3) (:mod:`lieflow.examples.example23`, t in [0, 10]); error
  ``example23.error``, the angle of ``R_ref^T R``;
* the multirotor on SE(3) (:mod:`lieflow.examples.multirotor`, t in [0, 15], as in
  ``benchmarks.second_order``); error ``max(attitude ||log(R_ref^T R)||, position
  ||p - p_ref||)``.

Each solver runs at rtol = atol in ``TOLS`` (1e-4 .. 1e-12; the low-order ``cf43`` and
``rkmk23`` stop earlier, see ``SKIP_BELOW``, once they are well past error 1e-8 and
their tails would cost most of the run):

* lieflow ``rkmk45``, ``rkmk87`` (DOP853's tableau as RKMK), ``cf43``, ``rkmk23``
  (``lf.solve`` / ``lf.solve_second_order`` with ``h`` left out); on Example 23 also
  ``rkmk45`` and ``rkmk87`` in Cayley coordinates (``coordinates="cayley"``: SO(3)'s
  closed-form ``cay`` and ``dcayinv``, no trigonometry; labels ``... cayley``); on the multirotor
  ``rkmk45`` and ``rkmk87`` on both ``SE(3) x| se(3)`` (``semidirect``, the default) and
  ``SE(3) x R^6`` (``direct``);
* SciPy ``solve_ivp`` RK45 and DOP853 on the embedded system (``example23.vector_field``;
  :func:`lieflow.second_order.solve_embedded`);
* lielab's adaptive RKMK, if ``lielab`` is importable: ``IVPMethod.MuntheKaas`` with
  ``variable_time_step = True`` and the coefficient sets ``RKDP54_7M`` (Dormand-Prince
  5(4)), ``RKF45a`` and ``RKF45b`` (Fehlberg 4(5)), ``reltol = abstol = tol``, other
  ``IVPOptions`` at their defaults. Example 23: the same field
  (``benchmarks._harness.LielabField``). Multirotor: lielab's left action on
  ``CompositeManifold([SE(3), RN(6)])`` (a direct product) with the spatial velocity
  ``Ad_g w`` as generator of ``g`` (``hat(Ad_g w) g = g hat(w)``) and ``accel`` for ``w``.

Columns: accepted steps, rejected steps (lieflow only), generator evaluations ``nfev``
(``accel`` calls on the multirotor), error, distance of the final rotation from SO(3)
(``|det R - 1|`` and ``||R^T R - I||``), best-of-``REPEATS`` wall time (round-robin,
``benchmarks._harness.measure``) and microseconds per evaluation.

Targets, per problem, from this run: at error 1e-8 (log(nfev) linear in log(error)
between the two runs that bracket it), lieflow's best adaptive method needs no more
generator evaluations than SciPy's DOP853 and no more than lielab's best; and (issue 17)
the wall time at 1e-8 (same interpolation on the measured seconds) of lieflow's fastest
method is at most SciPy DOP853's (``WALL_TARGET``, printed as ``target wall``). Also
printed: every solver's wall time at 1e-8 and the largest distance from SO(3) of each
solver's final rotations.

Run ``python -m benchmarks.adaptive [--quick]`` from the repository root; the table is
printed and everything is written to ``benchmarks/results/adaptive.json`` (``--quick``:
every other tolerance, one round, to ``adaptive_quick.json``).
"""

from __future__ import annotations

import numpy as np

import lieflow as lf
from lieflow.examples import example23 as ex
from lieflow.examples import multirotor as mr

from ._harness import (MULTIROTOR_T1 as MR_T1, TARGET_ERROR, Run, cost_at_error, guarded_lielab_jobs,
                       job, lielab_example23, lielab_options, lielab_runner, measure, parse_args,
                       scipy_example23, scipy_example23_final, scipy_multirotor)

TOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
LIEFLOW_METHODS = ("rkmk45", "rkmk87", "cf43", "rkmk23")
#: (problem, method) -> the smallest tolerance run; each still brackets error 1e-8
SKIP_BELOW = {("example23", "cf43"): 1e-10, ("example23", "rkmk23"): 1e-10,
              ("multirotor", "cf43"): 1e-9, ("multirotor", "rkmk23"): 1e-10}
MR_FORMULATIONS = {"rkmk45": ("semidirect", "direct"), "rkmk87": ("semidirect", "direct"),
                   "cf43": ("semidirect",), "rkmk23": ("semidirect",)}
#: also run on Example 23 with coordinates="cayley" (SO(3)'s closed-form Cayley map)
CAYLEY_METHODS = ("rkmk45", "rkmk87")
SCIPY_METHODS = ("RK45", "DOP853")
LIELAB_COEFFICIENTS = ("RKDP54_7M", "RKF45a", "RKF45b")
REPEATS = 3
#: wall time to error 1e-8 of the fastest lieflow method / SciPy DOP853's (issue 17)
WALL_TARGET = 1.0
#: --quick: every other tolerance (still bracketing 1e-8), one round
QUICK = {"tols": TOLS[::2], "repeats": 1}


def tolerances(problem, method, tols):
    """The tolerances of ``tols`` that ``method`` runs on ``problem`` (see ``SKIP_BELOW``)."""
    floor = SKIP_BELOW.get((problem, method), 0.0)
    return [tol for tol in tols if tol >= floor]


def row(problem, solver, method, formulation, tol, steps, rejected, nfev, errors, R, seconds,
        message=""):
    """One run. ``errors``: the error, or ``(attitude, position)`` whose max is the error."""
    if isinstance(errors, tuple):
        attitude, position = (float(e) for e in errors)
        error = max(attitude, position)
    else:
        attitude, position, error = float(errors), None, float(errors)
    det, orth = (float(d) for d in ex.orthogonality(np.asarray(R, dtype=float)))
    return {"problem": problem, "solver": solver, "method": method, "formulation": formulation,
            "tol": tol, "steps": int(steps), "rejected": rejected, "nfev": int(nfev),
            "error": error, "error_attitude": attitude, "error_position": position,
            "det_defect": det, "orth_defect": orth, "seconds": seconds,
            "us_per_nfev": 1e6 * seconds / nfev, "message": message}


# --- Example 23 ------------------------------------------------------------------------

def ex23_row(solver, method, formulation, tol, steps, rejected, nfev, R, seconds):
    """One Example 23 run: the final rotation ``R`` against the reference."""
    return row("example23", solver, method, formulation, tol, steps, rejected, nfev,
               ex.error(ex.reference(), R), R, seconds)


def ex23_lieflow_job(method, tol, coordinates="exp"):
    """``lf.solve`` with adaptive steps at ``rtol = atol = tol`` in ``coordinates``: a job for
    :func:`measure`."""
    return job(lambda: lf.solve(ex.generator, ex.Y0, (0.0, ex.T1), method=method, action=ex.ACTION,
                                rtol=tol, atol=tol, coordinates=coordinates),
               f"lieflow {method} {coordinates} tol={tol}",
               lambda sol, seconds: ex23_row("lieflow", method, f"SO(3) {coordinates}", tol,
                                             sol.n_steps, sol.n_rejected, sol.nfev, sol.y[-1],
                                             seconds))


def ex23_scipy_job(method, tol):
    """SciPy on the embedding at ``rtol = atol = tol``: a job for :func:`measure`."""
    return job(lambda: scipy_example23(method, tol), f"scipy {method} tol={tol}",
               lambda sol, seconds: ex23_row("scipy", method, "embedded", tol, len(sol.t) - 1, None,
                                             sol.nfev, scipy_example23_final(sol), seconds))


# --- multirotor ------------------------------------------------------------------------

def mr_row(solver, method, formulation, tol, sol, rejected, reference, seconds):
    """One multirotor run: the final pose of ``sol`` against the reference's."""
    return row("multirotor", solver, method, formulation, tol, sol.n_steps, rejected, sol.nfev,
               mr.pose_error(reference.g[-1], sol.g[-1]), sol.g[-1, :3, :3], seconds)


def mr_lieflow_job(method, formulation, tol, reference):
    """``lf.solve_second_order`` with adaptive steps: a job for :func:`measure`."""
    return job(lambda: mr.run(method, None, MR_T1, formulation, rtol=tol, atol=tol),
               f"lieflow {method} {formulation} tol={tol}",
               lambda sol, seconds: mr_row("lieflow", method, formulation, tol, sol, sol.n_rejected,
                                           reference, seconds))


def mr_scipy_job(method, tol, reference):
    """SciPy on the embedding at ``rtol = atol = tol``: a job for :func:`measure`."""
    return job(lambda: scipy_multirotor(method, tol, MR_T1), f"scipy {method} tol={tol}",
               lambda sol, seconds: mr_row("scipy", method, "embedded", tol, sol, None, reference, seconds))


# --- lielab ------------------------------------------------------------------------------

class LielabMultirotorField:
    """The multirotor in lielab's convention on ``CompositeManifold([SE(3), RN(6)])``, counting
    its calls. lielab's default action is the left one, ``y <- exp(u) y``: the pose moves by
    the spatial velocity ``Ad_g w`` (``g' = hat(Ad_g w) g = g hat(w)``), the body velocity by
    ``accel`` (``RN``'s group law is addition)."""

    def __init__(self, lielab):
        domain = lielab.domain
        self.se, self.rn, self.algebra = domain.se, domain.rn, domain.CompositeAlgebra
        self.nfev = 0

    def __call__(self, t, y):
        self.nfev += 1
        g = y[0].get_matrix()
        w = np.asarray(y[1].get_matrix())[:6, 6]
        a = mr.accel(t, g, w)
        return self.algebra([self.se.from_vector(mr.SE3.Ad(g, w)), self.rn.from_vector(a)])


def lielab_multirotor(lielab):
    """The multirotor for lielab: ``(field, y0, span)`` (a :class:`LielabMultirotorField`)."""
    domain = lielab.domain
    y0 = domain.CompositeManifold([domain.SE(mr.Q0), domain.RN.from_vector(mr.V0)])
    return LielabMultirotorField(lielab), y0, (0.0, MR_T1)


def lielab_job(lielab, problem, coefficients, tol, reference):
    """lielab's adaptive RKMK with ``coefficients`` at ``reltol = abstol = tol``: a
    ``(run, finish)`` pair."""
    problem_setup = lielab_example23 if problem == "example23" else lielab_multirotor
    field, y0, span = problem_setup(lielab)

    def result(sol, seconds):
        message = str(sol.message)
        if "tolerance" in message.lower():  # lielab accepts steps at dt_min and says so
            raise RuntimeError(f"lielab {problem} {coefficients} tol={tol}: {message}")
        final = np.asarray(sol.y[-1][0].get_matrix())
        steps = len(sol.t) - 1
        if problem == "example23":
            return row(problem, "lielab", coefficients, "SO(3)", tol, steps, None, field.nfev,
                       ex.error(ex.reference(), final), final, seconds, message)
        return row(problem, "lielab", coefficients, "SE(3) x R^6", tol, steps, None, field.nfev,
                   mr.pose_error(reference.g[-1], final), final[:3, :3], seconds, message)

    return job(lielab_runner(lielab, field, y0, span, lielab_options(lielab, coefficients, tol=tol)),
               f"lielab {coefficients} tol={tol}", result)


def lielab_jobs(reference, tols):
    """``(jobs, None)``, or ``([], reason)`` when lielab is absent or cannot run the problems."""
    def build(lielab):
        return [lielab_job(lielab, problem, c, tol, reference)
                for problem in ("example23", "multirotor") for c in LIELAB_COEFFICIENTS for tol in tols]

    # a trial run of each problem's first job
    return guarded_lielab_jobs(build, lambda jobs: (jobs[0], jobs[len(LIELAB_COEFFICIENTS) * len(tols)]))


# --- evaluation --------------------------------------------------------------------------

def groups(rows, problem):
    """Rows of ``problem`` by ``"solver method [formulation]"``, in table order."""
    out = {}
    for r in rows:
        if r["problem"] == problem:
            label = f"{r['solver']} {r['method']}"
            if r["solver"] == "lieflow" and r["problem"] == "multirotor":
                label += f" {r['formulation']}"
            elif r["formulation"].endswith("cayley"):
                label += " cayley"
            out.setdefault(label, []).append(r)
    return out


def at_error(runs, key, target=TARGET_ERROR):
    """``key`` (``"nfev"`` or ``"seconds"``) at error ``target``: log-log interpolation between
    the two runs that bracket it (:func:`benchmarks._harness.cost_at_error`); ``None`` if
    none do."""
    return cost_at_error(((r["error"], r[key]) for r in runs), target)


def evaluate(rows, problem, lielab_reason):
    """Cost at ``TARGET_ERROR`` of every solver, and the targets."""
    by_label = groups(rows, problem)
    cost = {label: {"nfev": at_error(rs, "nfev"), "seconds": at_error(rs, "seconds")}
            for label, rs in by_label.items()}

    def best(prefix, key="nfev"):
        found = {k: v for k, v in cost.items() if k.startswith(prefix) and v[key] is not None}
        if not found:
            return None, None
        label = min(found, key=lambda k: found[k][key])
        return label, found[label]

    ours, ours_cost = best("lieflow ")
    fastest, fastest_cost = best("lieflow ", "seconds")
    dop = cost.get("scipy DOP853", {"nfev": None, "seconds": None})
    theirs, theirs_cost = best("lielab ") if lielab_reason is None else (None, None)

    def compare(other_label, other):
        if ours_cost is None or other is None or other["nfev"] is None:
            return {"against": other_label, "ratio": None, "met": None}
        ratio = ours_cost["nfev"] / other["nfev"]
        return {"against": other_label, "nfev": other["nfev"], "seconds": other["seconds"],
                "ratio": ratio, "met": ratio <= 1.0}

    return {"error": TARGET_ERROR, "cost_at_error": cost,
            "best_lieflow": {"label": ours, **(ours_cost or {})},
            "fastest_lieflow": {"label": fastest, **(fastest_cost or {})},
            "vs_dop853": compare("scipy DOP853", dop),
            "wall_vs_dop853": wall_ratio(fastest, fastest_cost, dop),
            "vs_lielab": compare(theirs, theirs_cost) if lielab_reason is None
            else {"skipped": lielab_reason},
            "defects": rotation_defects(rows, problem),
            "defects_at_target": defects_at_target(by_label, (ours, "scipy DOP853", "scipy RK45", theirs))}


def wall_ratio(label, ours, dop):
    """Wall time at ``TARGET_ERROR`` of the fastest lieflow method over SciPy DOP853's, with
    the target ``WALL_TARGET`` (issue 17); ``ratio`` None when either is not bracketed."""
    if ours is None or ours.get("seconds") is None or dop.get("seconds") is None:
        return {"label": label, "ratio": None, "target": WALL_TARGET, "met": None}
    ratio = ours["seconds"] / dop["seconds"]
    return {"label": label, "ratio": ratio, "target": WALL_TARGET, "met": ratio <= WALL_TARGET}


def rotation_defects(rows, problem):
    """The distance from SO(3) of each solver's final rotations over all tolerances."""
    out = {}
    for solver in ("lieflow", "scipy", "lielab"):
        rs = [r for r in rows if r["problem"] == problem and r["solver"] == solver]
        if rs:
            out[solver] = {"max_det_defect": max(r["det_defect"] for r in rs),
                           "max_orth_defect": max(r["orth_defect"] for r in rs),
                           "min_orth_defect": min(r["orth_defect"] for r in rs)}
    return out


def defects_at_target(by_label, labels):
    """The distance from SO(3) where it matters: per label, the cheapest run that reaches
    ``TARGET_ERROR``."""
    out = {}
    for label in labels:
        reached = [r for r in by_label.get(label, []) if r["error"] <= TARGET_ERROR]
        if reached:
            r = min(reached, key=lambda r: r["nfev"])
            out[label] = {"tol": r["tol"], "error": r["error"], "nfev": r["nfev"],
                          "det_defect": r["det_defect"], "orth_defect": r["orth_defect"]}
    return out


def lielab_check(rows, problem):
    """lielab's final state against the reference at the tightest tolerance, per tableau."""
    out = {}
    for c in LIELAB_COEFFICIENTS:
        rs = [r for r in rows if r["problem"] == problem and r["solver"] == "lielab" and r["method"] == c]
        if rs:
            tightest = min(rs, key=lambda r: r["tol"])
            out[c] = {"tol": tightest["tol"], "error": tightest["error"]}
    return out


# --- output --------------------------------------------------------------------------------

def print_table(rows, problem):
    """All runs of ``problem``, one block per solver, method and formulation."""
    header = (f"{'solver':<8} {'method':<10} {'formulation':<11} {'tol':>6} {'steps':>6} {'rej':>4} "
              f"{'nfev':>6} {'error':>9} {'|det-1|':>8} {'|RtR-I|':>8} {'seconds':>8} {'us/nfev':>8}")
    print(header + "\n" + "-" * len(header))
    for rs in groups(rows, problem).values():
        for r in rs:
            rej = "" if r["rejected"] is None else r["rejected"]
            print(f"{r['solver']:<8} {r['method']:<10} {r['formulation']:<11} {r['tol']:>6.0e} "
                  f"{r['steps']:>6} {rej:>4} {r['nfev']:>6} {r['error']:>9.2e} {r['det_defect']:>8.1e} "
                  f"{r['orth_defect']:>8.1e} {r['seconds']:>8.4f} {r['us_per_nfev']:>8.1f}")
        print()


def fmt(value, spec):
    """``value`` formatted, or ``"not bracketed"`` for ``None``."""
    return "not bracketed" if value is None else format(value, spec)


def print_targets(problem, result, check):
    """The cost of every solver at ``TARGET_ERROR``, the targets and the defects."""
    print(f"[{problem}] cost at error {result['error']:g} (log-log interpolation between bracketing runs):")
    for label, c in result["cost_at_error"].items():
        nfev = fmt(c["nfev"], ".0f")
        wall = "not bracketed" if c["seconds"] is None else f"{c['seconds']:.4f} s"
        print(f"  {label:<28} nfev {nfev:>13}   wall {wall}")
    ours = result["best_lieflow"]
    if ours["label"] is None:
        print("  no lieflow method brackets the target; extend TOLS")
        return
    for key in ("vs_dop853", "vs_lielab"):
        v = result[key]
        if "skipped" in v:
            print(f"  target nfev: best lieflow vs lielab: skipped: {v['skipped']}")
        elif v["ratio"] is None:
            print(f"  target nfev: best lieflow vs {v['against']}: not bracketed")
        else:
            print(f"  target nfev: best lieflow ({ours['label']}) {ours['nfev']:.0f} <= {v['against']} "
                  f"{v['nfev']:.0f}: ratio {v['ratio']:.2f}, {'met' if v['met'] else 'NOT met'}")
    fast, dop = result["fastest_lieflow"], result["cost_at_error"].get("scipy DOP853", {})
    line = (f"  wall time at {result['error']:g}: best-by-nfev lieflow ({ours['label']}) "
            f"{fmt(ours['seconds'], '.4f')} s, fastest lieflow ({fast['label']}) "
            f"{fmt(fast['seconds'], '.4f')} s, SciPy DOP853 {fmt(dop.get('seconds'), '.4f')} s")
    if "skipped" not in result["vs_lielab"] and result["vs_lielab"].get("seconds") is not None:
        line += f", {result['vs_lielab']['against']} {result['vs_lielab']['seconds']:.4f} s"
    print(line)
    wall = result["wall_vs_dop853"]
    if wall["ratio"] is None:
        print("  target wall: fastest lieflow vs SciPy DOP853: not bracketed")
    else:
        print(f"  target wall: fastest lieflow ({wall['label']}) / SciPy DOP853 at {result['error']:g}: "
              f"ratio {wall['ratio']:.2f}, target <= {wall['target']:g}: {'met' if wall['met'] else 'NOT met'}")
    print_defects(result, check)


def print_defects(result, check):
    """The distance from SO(3) of the final rotations, and lielab's check."""
    for label, d in result["defects_at_target"].items():
        print(f"  on SO(3), cheapest run with error <= {result['error']:g}: {label:<26} tol {d['tol']:.0e}: "
              f"|det R - 1| {d['det_defect']:.1e}, ||R^T R - I|| {d['orth_defect']:.1e}")
    for solver, d in result["defects"].items():
        print(f"  on SO(3), final rotations over all tolerances: {solver:<7} max |det R - 1| "
              f"{d['max_det_defect']:.1e}, ||R^T R - I|| {d['min_orth_defect']:.1e} .. {d['max_orth_defect']:.1e}")
    for c, v in check.items():
        print(f"  lielab {c} final state vs reference at tol {v['tol']:g}: error {v['error']:.1e}")


def jobs(tols, mr_reference):
    """lieflow's and SciPy's jobs on both problems at the tolerances ``tols``."""
    out = [ex23_lieflow_job(m, tol) for m in LIEFLOW_METHODS for tol in tolerances("example23", m, tols)]
    out += [ex23_lieflow_job(m, tol, "cayley") for m in CAYLEY_METHODS for tol in tols]
    out += [ex23_scipy_job(m, tol) for m in SCIPY_METHODS for tol in tols]
    out += [mr_lieflow_job(m, f, tol, mr_reference) for m in LIEFLOW_METHODS for f in MR_FORMULATIONS[m]
            for tol in tolerances("multirotor", m, tols)]
    out += [mr_scipy_job(m, tol, mr_reference) for m in SCIPY_METHODS for tol in tols]
    return out


def main(argv=None):
    """Run the benchmark: both tables, the targets per problem and the results file."""
    args = parse_args("adaptive", __doc__, argv)
    tols, repeats = (QUICK["tols"], QUICK["repeats"]) if args.quick else (TOLS, REPEATS)
    run = Run("adaptive", f"adaptive steps, work-precision: Example 23 (SO(3), t in [0, {ex.T1:g}]) and "
              f"the multirotor (SE(3), t in [0, {MR_T1:g}]); best of {repeats} runs each", args.quick)
    ex.reference()  # cached: not part of any timing
    mr_reference = mr.reference_solution(MR_T1)
    lielab, lielab_reason = lielab_jobs(mr_reference, tols)
    rows = measure(jobs(tols, mr_reference) + lielab, repeats)
    rows.sort(key=lambda r: r["problem"] != "example23")  # stable: table order within a problem
    for problem in ("example23", "multirotor"):
        print(f"== {problem} ==")
        print_table(rows, problem)
    if lielab_reason is not None:
        print(f"lielab: skipped: {lielab_reason}\n")
    results = {}
    for problem in ("example23", "multirotor"):
        results[problem] = evaluate(rows, problem, lielab_reason)
        check = lielab_check(rows, problem)
        results[problem]["lielab_check"] = check
        print_targets(problem, results[problem], check)
        print()
    run.finish({"repeats": repeats, "tols": tols,
                "skip_below": {f"{p} {m}": t for (p, m), t in SKIP_BELOW.items()},
                "multirotor_t1": MR_T1, "rows": rows, "targets": results})


if __name__ == "__main__":
    main()
