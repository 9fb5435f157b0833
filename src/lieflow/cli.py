"""The ``lieflow`` command line (also ``python -m lieflow``).

Subcommands::

    lieflow figure1 [--out DIR] [--quick]           the seed's Figure 1 on Example 23
    lieflow convergence PROBLEM [--methods M ...] [--out DIR]
    lieflow simulate EXAMPLE [--t1 T] [--method M] [--h H] [--plot FILE]
    lieflow methods                                  the table of methods

Option errors print one line and exit with status 2; ``--help`` explains each subcommand.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .examples import (example23, figure1, free_rigid_body, heavy_top, multirotor, pendulum,
                       pendulum2, rigid_body, suav)
from .groups import SO2, SO3
from .methods import METHODS, get_method, methods
from .second_order import solve_embedded
from .solve import solve

#: Columns of :func:`methods_table`: (header, key of a :func:`lieflow.methods` row).
TABLE_COLUMNS = (("method", "name"), ("order", "order"), ("stages", "stages"),
                 ("f evals", "fevals"), ("exponentials", "exponentials"),
                 ("commutators", "commutators"), ("dexpinv", "dexpinv"),
                 ("on the manifold", "intrinsic"), ("actions", "actions"))


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (and exit with status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _positive(text: str) -> float:
    """argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _cell(value) -> str:
    """A :func:`lieflow.methods` entry as table text."""
    if isinstance(value, bool):
        return "yes" if value else "no (extrinsic)"
    if isinstance(value, tuple):
        return ", ".join(value)
    return "-" if value is None else str(value)


def methods_table() -> str:
    """The rows of :func:`lieflow.methods` as a Markdown table (also used in README.md).

    Counts are per step; ``dexpinv`` is the number of ``dexpinv`` evaluations of the RKMK
    methods (``-``: the method uses none).
    """
    rows = [[_cell(row.get(key)) for _, key in TABLE_COLUMNS] for row in methods()]
    headers = [header for header, _ in TABLE_COLUMNS]
    widths = [max(len(x) for x in column) for column in zip(headers, *rows)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    return "\n".join([line(headers), line(["-" * w for w in widths])] + [line(r) for r in rows])


# ----------------------------------------------------------------------------------------
# Examples: convergence studies and simulations


def _distance(a, b) -> float:
    """Euclidean (Frobenius) norm of ``a - b``."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def _pendulum(method: str, h: float, t1: float):
    """Seed Example 1 with the varying speed: the solution from ``pendulum.S0``."""
    return solve(pendulum.varying_speed, pendulum.S0, (0.0, t1), h=h, method=method,
                 action=pendulum.ACTION)


@dataclass(frozen=True)
class Study:
    """A convergence study: final states by method and step, the truth, the error.

    Attributes
    ----------
    final : callable
        ``final(method, h)`` -> the state at ``t1``.
    truth : callable
        ``truth()`` -> the reference state at ``t1``.
    error : callable
        ``error(truth, state)`` -> float.
    methods : tuple of str
        Default methods.
    hs : tuple of float
        Step sizes, largest first.
    description : str
    """

    final: Callable
    truth: Callable
    error: Callable
    methods: tuple
    hs: tuple
    description: str


def _end(sol):
    """``(g, w)`` at the last time of a second-order solution."""
    return sol.g[-1], sol.w[-1]


def _bundle_error(ref, state) -> float:
    """``||g - g_ref|| + ||w - w_ref||`` (Frobenius and Euclidean) at ``t1``."""
    return _distance(ref[0], state[0]) + _distance(ref[1], state[1])


def _second_order(module, t1: float, hs: tuple, reference: Callable, what: str) -> Study:
    """A study of ``module.run(method, h, t1)`` against ``reference() -> solution``."""
    return Study(lambda m, h: _end(module.run(m, h, t1)), lambda: _end(reference()), _bundle_error,
                 example23.METHODS, hs, f"{what}; error ||g - g_ref|| + ||w - w_ref|| at t1, "
                 "reference DOP853 (rtol = atol = 1e-13) on the embedding")


HS = (0.1, 0.05, 0.025, 0.0125)
#: Short flights: the hover and the first half of the blend into the turn (centred at
#: multirotor.T_TURN), which keeps the convergence study quick.
FLIGHT = multirotor.T_TURN

STUDIES = {
    "example23": Study(lambda m, h: example23.run(m, h)[0], example23.reference, example23.error,
                       example23.METHODS, HS,
                       "seed Example 23 on SO(3), t in [0, 10]; error ||log(R_ref^T R)||, "
                       "reference DOP853 (rtol = atol = 1e-13)"),
    "pendulum": Study(lambda m, h: _pendulum(m, h, 10.0).y[-1], lambda: pendulum.reference(10.0),
                      _distance, example23.METHODS, HS,
                      "seed Example 1 on S^1, omega = 1 + 0.5 x + 0.3 sin t, t in [0, 10]; "
                      "reference DOP853 (rtol = atol = 1e-13)"),
    "rigid-body": Study(lambda m, h: rigid_body.run(m, h).y[-1], lambda: rigid_body.M_AT_10,
                        _distance, example23.METHODS, HS,
                        "free rigid body on S^2, t in [0, 10]; reference: the published m(10)"),
    "multirotor": _second_order(multirotor, FLIGHT, HS, lambda: multirotor.reference_solution(FLIGHT),
                                f"multirotor on SE(3) x| se(3) (seed Example 2), t in [0, {FLIGHT:g}]"),
    "suav": _second_order(suav, FLIGHT, HS, lambda: multirotor.reference_solution(FLIGHT),
                          f"sUAV in momentum form (seed Example 24), t in [0, {FLIGHT:g}]"),
    "pendulum2": _second_order(pendulum2, pendulum2.T1, HS, lambda: solve_embedded(
        pendulum2.accel, SO2.exp(np.array([pendulum2.THETA0])), np.zeros(1), (0.0, pendulum2.T1), SO2),
        f"pendulum on TSO(2), theta0 = {pendulum2.THETA0:g}, t in [0, {pendulum2.T1:g}]"),
    "heavy-top": _second_order(heavy_top, heavy_top.T1, (4e-3, 2e-3, 1e-3, 5e-4),
                               heavy_top.reference_solution,
                               f"heavy top on TSO(3), t in [0, {heavy_top.T1:g}]"),
    "free-rigid-body": _second_order(free_rigid_body, free_rigid_body.PERIOD, HS, lambda: solve_embedded(
        free_rigid_body.accel, free_rigid_body.R0, free_rigid_body.W0, (0.0, free_rigid_body.PERIOD),
        SO3),
        f"free rigid body on TSO(3), one period t in [0, {free_rigid_body.PERIOD:.4g}]"),
}


def convergence(problem: str, method_names=None) -> list[dict]:
    """Errors and observed orders of ``method_names`` on the study ``problem``.

    Returns
    -------
    list of dict
        ``method``, ``order`` (stated), ``h``, ``error``, ``observed`` (the slope
        ``log(e_prev / e) / log(h_prev / h)``; NaN on the first row of a method).
    """
    study = STUDIES[problem]
    truth = study.truth()
    rows = []
    for name in method_names or study.methods:
        order = get_method(name).order
        previous = None
        for h in study.hs:
            e = study.error(truth, study.final(name, h))
            observed = (math.nan if previous is None
                        else math.log(previous[1] / e) / math.log(previous[0] / h))
            rows.append({"method": name, "order": order, "h": h, "error": e, "observed": observed})
            previous = (h, e)
    return rows


def plot_convergence(rows: list[dict], title: str, path) -> None:
    """Error against step size, log-log, one line per method; saved to ``path``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    for name in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == name]
        ax.loglog([r["h"] for r in mine], [r["error"] for r in mine], marker="o",
                  label=f"{name} (order {mine[0]['order']}, observed {mine[-1]['observed']:.2f})")
    ax.set(xlabel="step size h", ylabel="error at t1", title=title)
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=120)


def _figure_pair(path, title, left, right):
    """Save a two-panel figure; ``left`` and ``right`` draw on their axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    left(axes[0])
    right(axes[1])
    for ax in axes:
        ax.grid(True, alpha=0.4)
    fig.suptitle(title)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def _report(title: str, sol, seconds: float, lines: dict) -> None:
    """Print a simulation's summary: cost, the message of a failed solve, then ``lines``."""
    print(title)
    print(f"  method {sol.method}, {len(sol.t) - 1} steps to t = {sol.t[-1]:g}, "
          f"{sol.nfev} generator calls, {seconds:.3f} s")
    if not sol.success:
        print(f"  {sol.message}")
    for key, value in lines.items():
        print(f"  {key}: {value}")


def simulate_pendulum(t1: float = 10.0, method: str = "rkmk4", h: float = 0.05, plot=None) -> None:
    """Seed Example 1, ``omega = 1 + 0.5 x + 0.3 sin t`` on S^1: summary and plot."""
    start = time.perf_counter()
    sol = _pendulum(method, h, t1)
    seconds = time.perf_counter() - start
    radius = np.linalg.norm(sol.y, axis=1)
    _report("pendulum on S^1 (seed Example 1), SO(2) acting on s = (x, y)", sol, seconds, {
        "s(t1)": np.array2string(sol.y[-1], precision=6),
        "error against DOP853": f"{_distance(pendulum.reference(t1), sol.y[-1]):.2e}",
        "max | |s| - 1 |": f"{np.max(np.abs(radius - 1)):.1e}"})
    if plot:
        def components(ax):
            ax.plot(sol.t, sol.y[:, 0], label="x")
            ax.plot(sol.t, sol.y[:, 1], label="y")
            ax.set(xlabel="t", ylabel="s(t)", title="position on the circle")
            ax.legend()

        def defect(ax):
            ax.plot(sol.t, radius - 1)
            ax.set(xlabel="t", ylabel="|s| - 1", title="distance from S^1")

        _figure_pair(plot, f"pendulum, {sol.method}, h = {h:g}", components, defect)


def simulate_rigid_body(t1: float = 10.0, method: str = "rkmk4", h: float = 0.05, plot=None) -> None:
    """The free rigid body on S^2: summary (energy, Casimir) and plot."""
    start = time.perf_counter()
    sol = rigid_body.run(method, h, t1)
    seconds = time.perf_counter() - start
    dH = rigid_body.energy(sol.y) - rigid_body.energy(rigid_body.M0)
    lines = {"m(t1)": np.array2string(sol.y[-1], precision=6),
             "max |H - H0|": f"{np.max(np.abs(dH)):.2e}",
             "max | |m| - 1 |": f"{np.max(np.abs(np.linalg.norm(sol.y, axis=1) - 1)):.1e}"}
    if t1 == 10.0:
        lines["error against the published m(10)"] = f"{_distance(rigid_body.M_AT_10, sol.y[-1]):.2e}"
    _report("free rigid body on S^2, SO(3) acting on the body angular momentum m", sol, seconds, lines)
    if plot:
        def components(ax):
            for i in range(3):
                ax.plot(sol.t, sol.y[:, i], label=f"m{i + 1}")
            ax.set(xlabel="t", ylabel="m(t)", title="body angular momentum")
            ax.legend()

        def energy(ax):
            ax.plot(sol.t, dH)
            ax.set(xlabel="t", ylabel="H - H0", title="energy error")

        _figure_pair(plot, f"free rigid body, {sol.method}, h = {h:g}", components, energy)


def _delegate(module) -> Callable:
    """A simulation run by ``module.main(argv)`` with the options given."""
    def simulate(**options):
        module.main([item for key, value in options.items() for item in (f"--{key}", str(value))])

    simulate.__doc__ = f"``{module.__name__}.main`` with the options given."
    return simulate


SIMULATIONS = {"multirotor": _delegate(multirotor), "suav": _delegate(suav),
               "pendulum": simulate_pendulum, "rigid-body": simulate_rigid_body,
               "pendulum2": _delegate(pendulum2), "heavy-top": _delegate(heavy_top),
               "free-rigid-body": _delegate(free_rigid_body)}


# ----------------------------------------------------------------------------------------
# Subcommands


def _cmd_figure1(args) -> None:
    figure1.main(args.out, quick=args.quick)


def _cmd_convergence(args) -> None:
    study = STUDIES[args.problem]
    rows = convergence(args.problem, args.methods)
    print(study.description)
    header = f"{'method':<10} {'order':>5} {'h':>8} {'error':>10} {'observed':>8}"
    print(header + "\n" + "-" * len(header))
    for r in rows:
        observed = "" if math.isnan(r["observed"]) else f"{r['observed']:8.2f}"
        print(f"{r['method']:<10} {r['order']:>5} {r['h']:>8g} {r['error']:>10.2e} {observed:>8}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"convergence_{args.problem}.png"
    plot_convergence(rows, f"convergence: {args.problem}", path)
    print(f"wrote {path}")


def _cmd_simulate(args) -> None:
    options = {"t1": args.t1, "method": args.method, "h": args.h, "plot": args.plot}
    SIMULATIONS[args.example](**{k: v for k, v in options.items() if v is not None})


def _cmd_methods(args) -> None:
    print(methods_table())


def build_parser() -> argparse.ArgumentParser:
    """The ``lieflow`` argument parser with its four subcommands."""
    parser = _Parser(prog="lieflow", description="Lie group integrators: the seed's experiments "
                     "and examples from the command line.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    method_names = sorted(METHODS)

    p = sub.add_parser("figure1", help="reproduce the seed's Figure 1 (Example 23 on SO(3))",
                       description="Seed Section VII-A, Figure 1: Example 23 (corrected field, "
                       "ERRATA 1) on t in [0, 10] with h in {1/5, 1/10, 1/100, 1/1000, 1/10000} "
                       "by rk4, rkmk4, rkmk4_opt, rkmk6, lie_euler, cg3 and cf4; truth rkmk6 at "
                       "h = 1e-4, cross-checked against DOP853. Writes figure1.png, "
                       "figure1.csv and figure1.json and prints the table.")
    p.add_argument("--out", default=".", metavar="DIR",
                   help="folder for figure1.{png,csv,json} (created if missing; default: .)")
    p.add_argument("--quick", action="store_true",
                   help="drop h = 1e-4 and use DOP853 (rtol = atol = 1e-13) as the truth")
    p.set_defaults(run=_cmd_figure1)

    p = sub.add_parser("convergence", help="order table and log-log plot for an example",
                       description="Errors at t1 for four halving step sizes (0.1 to 0.0125; "
                       "4e-3 to 5e-4 for heavy-top), observed orders, and a log-log plot "
                       "DIR/convergence_PROBLEM.png. The second-order problems run on TG.")
    p.add_argument("problem", choices=tuple(STUDIES), metavar="PROBLEM",
                   help=f"one of: {', '.join(STUDIES)}")
    p.add_argument("--methods", nargs="+", choices=method_names, metavar="M",
                   help=f"methods to compare (default: {' '.join(example23.METHODS)})")
    p.add_argument("--out", default=".", metavar="DIR", help="folder for the plot (default: .)")
    p.set_defaults(run=_cmd_convergence)

    p = sub.add_parser("simulate", help="run an example, print a summary, draw it",
                       description="Run one of the shipped examples and print a summary; "
                       "with --plot, draw it into FILE. Options left out take the example's "
                       "defaults.")
    p.add_argument("example", choices=tuple(SIMULATIONS), metavar="EXAMPLE",
                   help=f"one of: {', '.join(SIMULATIONS)}")
    p.add_argument("--t1", type=_positive, metavar="T", help="final time (start at t = 0)")
    p.add_argument("--method", choices=method_names, metavar="M",
                   help=f"integrator, one of: {', '.join(method_names)}")
    p.add_argument("--h", type=_positive, metavar="H", help="fixed step size")
    p.add_argument("--plot", metavar="FILE", help="write a figure of the run (e.g. run.png)")
    p.set_defaults(run=_cmd_simulate)

    p = sub.add_parser("methods", help="the table of methods",
                       description="Order, stages, generator evaluations, exponentials, "
                       "commutators and dexpinv evaluations per step, and the actions each "
                       "method accepts.")
    p.set_defaults(run=_cmd_methods)
    return parser


def main(argv=None) -> int:
    """Entry point of ``lieflow`` and ``python -m lieflow``; returns the exit status.

    Errors that the library reports about the chosen options (``ValueError``, e.g. a
    method that does not accept the example's action) exit with status 2, as option
    errors do.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except ValueError as err:
        parser.exit(2, f"lieflow {args.command}: error: {err}\n")
    return 0
