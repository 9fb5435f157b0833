"""What the examples share: convergence studies, summaries and their command-line options.

Each example module exposes ``study()``, a :class:`Study` (how to get the state at
``t1`` for a method and a step, the truth, the error), and ``simulate(t1=..., method=...,
h=..., plot=None)``, which prints its summary and, given a file, draws its figure.
:func:`convergence` runs a study into an error and observed-order table;
:mod:`lieflow.examples.registry` names them for the command line.
"""

from __future__ import annotations

import argparse
import inspect
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..methods import get_method
from ..plotting import convergence_figure, ensure_plotting

#: The methods every example compares by default.
METHODS = ("lie_euler", "cg3", "rkmk4", "rkmk4_opt", "cf4", "rkmk6", "rk4")
#: The step sizes of a convergence study (four halvings), largest first.
HS = (0.1, 0.05, 0.025, 0.0125)
#: The two ways :func:`lieflow.second_order.solve_second_order` writes ``TG``.
FORMULATIONS = ("semidirect", "direct")


@dataclass(frozen=True)
class Study:
    """A convergence study: final states by method and step, the truth, the error.

    Attributes
    ----------
    final : callable
        ``final(method, h)`` -> the state at ``t1`` (an array, or a tuple of arrays).
    truth : callable
        ``truth()`` -> the reference state at ``t1``, of the same form.
    error : callable
        ``error(truth, state)`` -> float.
    methods : tuple of str
        Default methods.
    hs : tuple of float
        Step sizes, largest first.
    description : str
        One line: the problem, its interval, the error and the reference.
    """

    final: Callable
    truth: Callable
    error: Callable
    methods: tuple
    hs: tuple
    description: str


def distance(a, b) -> float:
    """Euclidean (Frobenius) norm of ``a - b``; arrays of one shape, any shape."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def bundle_end(sol) -> tuple:
    """``(g, w)`` at the last time of a second-order solution: shapes ``(n, n)``, ``(d,)``."""
    return sol.g[-1], sol.w[-1]


def bundle_error(ref: tuple, state: tuple) -> float:
    """``||g - g_ref|| + ||w - w_ref||`` (Frobenius and Euclidean) of two ``(g, w)`` pairs."""
    return distance(ref[0], state[0]) + distance(ref[1], state[1])


def second_order_study(run: Callable, reference: Callable, t1: float, what: str,
                       hs: tuple = HS) -> Study:
    """A study of a second-order example on ``TG`` against a reference solution.

    Parameters
    ----------
    run : callable
        ``run(method, h, t1)`` -> :class:`lieflow.second_order.SecondOrderSolution`.
    reference : callable
        ``reference(t1)`` -> a solution with ``g`` ``(K, n, n)`` and ``w`` ``(K, d)``.
    t1 : float
        Final time.
    what : str
        The problem and its interval, for the description.
    hs : tuple of float
        Step sizes, largest first.

    Returns
    -------
    Study
        With error :func:`bundle_error` at ``t1`` and the default :data:`METHODS`.
    """
    return Study(lambda m, h: bundle_end(run(m, h, t1)), lambda: bundle_end(reference(t1)),
                 bundle_error, METHODS, hs,
                 f"{what}; error ||g - g_ref|| + ||w - w_ref|| at t1, "
                 "reference DOP853 (rtol = atol = 1e-13) on the embedding")


#: Errors below this measure round-off and the reference, not the method: no order is
#: fitted to them (the references here are accurate to about 1e-13).
ROUND_OFF = 1e-12


def slopes(hs, errors, floor: float = ROUND_OFF) -> list:
    """Observed orders ``log(e_prev / e) / log(h_prev / h)``, NaN first, and NaN where
    either error is below ``floor`` (round-off has no order).

    Parameters
    ----------
    hs, errors : sequence of float
        Step sizes and their errors, of one length ``K``.
    floor : float

    Returns
    -------
    list of float
        Length ``K``.
    """
    return [math.nan] + [math.log(e0 / e1) / math.log(h0 / h1) if min(e0, e1) >= floor
                         else math.nan
                         for h0, h1, e0, e1 in zip(hs, hs[1:], errors, errors[1:])]


def convergence(study: Study, methods=None) -> list[dict]:
    """Errors and observed orders of ``methods`` on ``study``.

    Parameters
    ----------
    study : Study
    methods : sequence of str, optional
        Default ``study.methods``.

    Returns
    -------
    list of dict
        One per method and step (``len(methods) * len(study.hs)``, by method, largest
        step first): ``method``, ``order`` (stated), ``h``, ``error``, ``observed``
        (see :func:`slopes`; NaN on the first row of a method).
    """
    truth = study.truth()
    rows = []
    for name in methods or study.methods:
        order = get_method(name).order
        errors = [study.error(truth, study.final(name, h)) for h in study.hs]
        rows += [{"method": name, "order": order, "h": h, "error": e, "observed": p}
                 for h, e, p in zip(study.hs, errors, slopes(study.hs, errors))]
    return rows


def format_convergence(study: Study, rows: list[dict]) -> str:
    """The description of ``study`` and its rows (:func:`convergence`) as a text table."""
    header = f"{'method':<10} {'order':>5} {'h':>8} {'error':>10} {'observed':>8}"
    lines = [study.description, header, "-" * len(header)]
    for r in rows:
        observed = "" if math.isnan(r["observed"]) else f"{r['observed']:8.2f}"
        lines.append(f"{r['method']:<10} {r['order']:>5} {r['h']:>8g} {r['error']:>10.2e} "
                     f"{observed:>8}")
    return "\n".join(lines)


def report_convergence(study: Study, methods=None, plot=None, title: str = "convergence"):
    """Run :func:`convergence`, print :func:`format_convergence`, draw it into ``plot``.

    matplotlib is checked before the study runs when ``plot`` is given.

    Returns
    -------
    list of dict
        The rows of :func:`convergence`.
    """
    ensure_plotting(plot)
    rows = convergence(study, methods)
    print(format_convergence(study, rows))
    if plot:
        convergence_figure(rows, title, plot)
        print(f"wrote {plot}")
    return rows


def steps_text(count: int) -> str:
    """``"1 step"``, ``"12 steps"``: a count of steps for a summary line."""
    return f"{count} step" if count == 1 else f"{count} steps"


def timed(function: Callable, *args, **kwargs) -> tuple:
    """``(function(*args, **kwargs), wall seconds)``."""
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - start


def headline(doc: str) -> str:
    """The first paragraph of a docstring (an example's one-line title)."""
    return doc.split("\n\n")[0]


def begin_simulation(doc: str, plot=None) -> None:
    """The head of an example's ``simulate``: check matplotlib if a figure is asked for
    (before anything is computed), then print the example's title (:func:`headline`)."""
    ensure_plotting(plot)
    print(headline(doc))


def print_lines(lines: dict) -> None:
    """Print ``key: value`` per entry, indented by two spaces."""
    for key, value in lines.items():
        print(f"  {key}: {value}")


def report(title: str, sol, seconds: float, lines: dict) -> None:
    """Print a simulation's summary: cost, the message of a failed solve, then ``lines``.

    Parameters
    ----------
    title : str
    sol : lieflow.solve.Solution
        Its ``t`` ``(K,)``, ``method``, ``nfev``, ``success`` and ``message`` are reported.
    seconds : float
        Wall time of the solve.
    lines : dict
        Further ``key: value`` lines.
    """
    print(title)
    print(f"  method {sol.method}, {steps_text(len(sol.t) - 1)} to t = {sol.t[-1]:g}, "
          f"{sol.nfev} generator calls, {seconds:.3f} s")
    if not sol.success:
        print(f"  {sol.message}")
    print_lines(lines)


def formulation_table(run: Callable, methods, h: float, t1: float, header: str,
                      row: Callable) -> dict:
    """Run each method in both :data:`FORMULATIONS` and print one row per run.

    Parameters
    ----------
    run : callable
        ``run(method, h, t1, formulation)`` -> a second-order solution.
    methods : sequence of str
    h, t1 : float
        Step and final time.
    header : str
        The table's header; its first 21 characters name the method and formulation.
    row : callable
        ``row(sol, seconds)`` -> the rest of a row (str).

    Returns
    -------
    dict
        ``{(method, formulation): solution}``.
    """
    print(header + "\n" + "-" * len(header))
    runs = {}
    for name in methods:
        for form in FORMULATIONS:
            sol, seconds = timed(run, name, h, t1, form)
            runs[name, form] = sol
            print(f"{name:<10} {form:<10} {row(sol, seconds)}")
    return runs


def example_main(argv, simulate: Callable, doc: str, plot_help: str = "write a figure of "
                 "the run (PNG)") -> None:
    """``python -m lieflow.examples.NAME``: parse ``--t1 --method --h --plot``, simulate.

    The defaults are those of ``simulate``'s signature (a method or step of ``None``:
    the example's comparison of several).

    Parameters
    ----------
    argv : list of str or None
        Arguments (``None``: ``sys.argv[1:]``).
    simulate : callable
        ``simulate(t1=..., method=..., h=..., plot=...)``.
    doc : str
        The example's docstring; its first paragraph describes the command.
    plot_help : str
        Help for ``--plot``.
    """
    defaults = {k: p.default for k, p in inspect.signature(simulate).parameters.items()}
    parser = argparse.ArgumentParser(description=headline(doc))
    parser.add_argument("--t1", type=float, default=defaults["t1"],
                        help=f"final time (default {defaults['t1']:g})")
    parser.add_argument("--method", default=defaults["method"],
                        help=f"lieflow method name (default: {defaults['method'] or 'a comparison'})")
    parser.add_argument("--h", type=float, default=defaults["h"],
                        help=f"fixed step (default: {defaults['h'] or 'several'})")
    parser.add_argument("--plot", metavar="FILE", help=plot_help)
    simulate(**vars(parser.parse_args(argv)))
