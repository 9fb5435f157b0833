"""The seed's Figure 1 (Section VII-A): Example 23 on SO(3), accuracy against cost.

Example 23 with the corrected field (ERRATA 1; :mod:`lieflow.examples.example23`) is
integrated over t in [0, 10] with fixed steps ``h`` in ``STEPS`` by every method in
``METHODS``: the seed's rk4, rkmk4, rkmk4_opt and rkmk6, plus lie_euler, cg3 and cf4.
Each run records its error ``e = ||log(R_T^T R_E)||`` against the truth ``R_T``, its
wall time (runs under 0.1 s are repeated and timed by the fastest) and
``|det R_E - 1|``. The truth is rkmk6 at h = 1e-4, as in the seed, cross-checked
against SciPy DOP853 at rtol = atol = 1e-13; the quick variant drops h = 1e-4 and
takes DOP853 as the truth.

Figure: error against computation time (log-log, one line per method) and the
determinant error against the step size (rk4 drifts off SO(3), the Lie group methods
stay on it to round-off). Run ``lieflow figure1`` or ``python -m lieflow figure1``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from ..groups import SO3
from ..plotting import PLOT_EXTRA, finish, panels, require
from ..grid import step_times
from . import example23

STEPS = (1 / 5, 1 / 10, 1 / 100, 1 / 1000, 1 / 10000)
METHODS = ("rk4", "rkmk4", "rkmk4_opt", "rkmk6", "lie_euler", "cg3", "cf4")
TRUTH = ("rkmk6", 1e-4)
TARGET_ERROR = 1e-8
#: runs shorter than this many seconds in all are repeated (at most ``REPEATS`` times)
#: and timed by the fastest, so that a burst of load elsewhere does not dominate them
TIME_BUDGET, REPEATS = 0.1, 5
COLUMNS = ("method", "h", "steps", "error", "seconds", "det_error")


def runs(hs, methods=METHODS, progress=True) -> dict:
    """Final states and wall times, ``{(method, h): (R, seconds)}``.

    Parameters
    ----------
    hs : sequence of float
        Step sizes.
    methods : sequence of str
    progress : bool
        Show a tqdm bar over the runs when stderr is a terminal.
    """
    from tqdm import tqdm

    jobs = [(method, h) for method in methods for h in hs]
    bar = tqdm(jobs, desc="figure1", unit="run", disable=None if progress else True)
    out = {}
    for method, h in bar:
        bar.set_postfix_str(f"{method} h={h:g}")
        out[method, h] = timed_run(method, h)
    return out


def timed_run(method: str, h: float):
    """:func:`example23.run`, repeated while all its runs take under ``TIME_BUDGET`` s
    (at most ``REPEATS`` times); returns ``(R(t1), fastest seconds)``."""
    R, best = example23.run(method, h)
    spent = best
    for _ in range(REPEATS - 1):
        if spent >= TIME_BUDGET:
            break
        R, seconds = example23.run(method, h)
        spent += seconds
        best = min(best, seconds)
    return R, best


def truth(results: dict, quick: bool) -> dict:
    """The reference ``R_T``: rkmk6 at h = 1e-4 from ``results`` or, if ``quick``, DOP853.

    Returns
    -------
    dict
        ``source`` (a description), ``R`` (3, 3) and, for the rkmk6 truth, ``run``
        (its key in ``results``) and ``distance_to_dop853`` (``example23.error``
        between the two).
    """
    dop853 = example23.reference()
    if quick:
        return {"source": "DOP853, rtol = atol = 1e-13", "R": dop853}
    R = results[TRUTH][0]
    return {"source": f"{TRUTH[0]}, h = {TRUTH[1]:g}", "R": R, "run": TRUTH,
            "distance_to_dop853": example23.error(dop853, R)}


def rows(results: dict, ref: dict) -> list[dict]:
    """One row per run, with the columns of ``COLUMNS``; the truth's own run has error 0."""
    return [{"method": method, "h": h, "steps": len(step_times(0.0, example23.T1, h)) - 1,
             "error": 0.0 if (method, h) == ref.get("run") else example23.error(ref["R"], R),
             "seconds": seconds, "det_error": example23.orthogonality(R)[0]}
            for (method, h), (R, seconds) in results.items()]


def time_to_error(table: list[dict], method: str, target: float = TARGET_ERROR) -> float:
    """Seconds ``method`` needs to reach error ``target``, interpolated in log-log between
    the two runs that bracket it; NaN if no pair of runs brackets it."""
    points = sorted((r["error"], r["seconds"]) for r in table
                    if r["method"] == method and r["error"] > 0)
    for (e_lo, s_lo), (e_hi, s_hi) in zip(points, points[1:]):
        if e_lo <= target <= e_hi:
            w = math.log(target / e_hi) / math.log(e_lo / e_hi)
            return math.exp((1 - w) * math.log(s_hi) + w * math.log(s_lo))
    return math.nan


def experiment(quick: bool = False, progress: bool = True) -> dict:
    """Run Figure 1's experiment; the result is what ``figure1.json`` stores.

    Parameters
    ----------
    quick : bool
        Drop h = 1e-4 and use DOP853 as the truth (seconds instead of minutes).
    progress : bool
        Show a progress bar over the runs on a terminal.

    Returns
    -------
    dict
        ``problem``, ``t_span``, ``y0`` (3, 3), ``truth`` (see :func:`truth`), ``rows``
        (see :func:`rows`), ``time_to_error`` (seconds per method to reach
        ``TARGET_ERROR``) and ``total_seconds``.
    """
    start = time.perf_counter()
    hs = STEPS[:-1] if quick else STEPS
    results = runs(hs, progress=progress)
    ref = truth(results, quick)
    table = rows(results, ref)
    return {"problem": "seed Example 23, corrected field X(y) = (B - B^T) y, "
                       "B = 3 sin(y - y^T) y (ERRATA 1)",
            "t_span": [0.0, example23.T1], "y0": example23.Y0, "truth": ref, "rows": table,
            "time_to_error": {"target": TARGET_ERROR,
                              **{m: time_to_error(table, m) for m in METHODS}},
            "total_seconds": time.perf_counter() - start}


def _jsonable(value):
    """``value`` with arrays as lists and NaN/inf as None, for ``json.dumps``."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    return value


def write_csv(result: dict, path) -> None:
    """The runs of ``result``, one line each, with a header of ``COLUMNS``."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(result["rows"])


def write_json(result: dict, path) -> None:
    """All of ``result`` (runs, initial value, truth) as JSON; NaN is written as null."""
    Path(path).write_text(json.dumps(_jsonable(result), indent=1) + "\n")


def plot(result: dict, path=None):
    """The two panels of the seed's Figure 1; saved to ``path`` if given.

    Returns
    -------
    matplotlib.figure.Figure
        Left: error against computation time, log-log, one line per method (the run
        that is the truth has error 0 and is left out). Right: ``|det R - 1|`` against
        ``h`` for rk4 and, for contrast, the largest over the Lie group methods.
    """
    table = result["rows"]
    fig, (left, right) = panels(2, (12, 4.8))
    for method in METHODS:
        runs_ = [r for r in table if r["method"] == method and r["error"] > 0]
        style = dict(color="black", linestyle="--") if method == "rk4" else {}
        left.loglog([r["seconds"] for r in runs_], [r["error"] for r in runs_], marker="o",
                    label=method, **style)
    left.set(xlabel="computation time [s]", ylabel=r"error $\|\log(R_T^\top R_E)\|$",
             title="Error against computation time")
    left.legend(title=f"truth: {result['truth']['source']}", fontsize="small")
    hs = sorted({r["h"] for r in table})
    rk4 = [next(r["det_error"] for r in table if r["method"] == "rk4" and r["h"] == h) for h in hs]
    lie = [max(r["det_error"] for r in table if r["method"] != "rk4" and r["h"] == h) for h in hs]
    right.loglog(hs, rk4, "k--o", label="rk4 (on the embedding)")
    right.loglog(hs, np.where(np.array(lie) > 0, lie, np.nan), "-s", color="tab:gray",
                 label="Lie group methods (largest)")
    right.set(xlabel="step size h", ylabel=r"$|\det R - 1|$ at t = 10",
              title="Determinant error against step size")
    right.legend(fontsize="small")
    return finish(fig, "Seed Figure 1: Example 23 on SO(3) (corrected field, ERRATA 1), "
                  "t in [0, 10]", path)


def format_table(result: dict) -> str:
    """The runs as a text table, with the truth and the time to ``TARGET_ERROR``."""
    ref = result["truth"]
    w = SO3.log(np.asarray(result["y0"]))
    lines = [f"Example 23 (corrected field), t in [0, {example23.T1:g}], "
             f"y0 = exp(({w[0]:g}, {w[1]:g}, {w[2]:g}))",
             f"truth: {ref['source']}"]
    if "distance_to_dop853" in ref:
        lines.append(f"distance between the truth and DOP853 (rtol = atol = 1e-13): "
                     f"{ref['distance_to_dop853']:.2e}")
    header = f"{'method':<10} {'h':>7} {'steps':>7} {'error':>10} {'seconds':>8} {'|det R-1|':>10}"
    lines += ["", header, "-" * len(header)]
    for r in result["rows"]:
        error = f"{r['error']:10.2e}" if r["error"] > 0 else f"{'(truth)':>10}"
        lines.append(f"{r['method']:<10} {r['h']:>7g} {r['steps']:>7} {error} "
                     f"{r['seconds']:>8.3f} {r['det_error']:>10.1e}")
    tte = result["time_to_error"]
    lines += ["", f"seconds to reach error {tte['target']:g} "
                  "(log-log interpolation; nan: not bracketed):",
              "  " + ", ".join(f"{m} {tte[m]:.3g}" for m in METHODS),
              f"total {result['total_seconds']:.1f} s"]
    return "\n".join(lines)


def main(out=".", quick: bool = False, progress: bool = True) -> dict:
    """Run the experiment, write ``figure1.{png,csv,json}`` to ``out``, print the table.

    Returns
    -------
    dict
        The experiment's result (see :func:`experiment`).

    Raises
    ------
    lieflow.plotting.MissingDependency
        Before any run, if matplotlib is not importable.
    """
    require("matplotlib", PLOT_EXTRA)  # before minutes of computing, not after
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = experiment(quick, progress)
    paths = [out / f"figure1.{ext}" for ext in ("png", "csv", "json")]
    plot(result, paths[0])
    write_csv(result, paths[1])
    write_json(result, paths[2])
    print(format_table(result))
    print("wrote " + ", ".join(str(p) for p in paths))
    return result


if __name__ == "__main__":
    main()
