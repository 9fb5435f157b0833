"""The ``lieflow`` command line (also ``python -m lieflow``).

Subcommands::

    lieflow figure1 [--out DIR] [--quick]           the seed's Figure 1 on Example 23
    lieflow convergence PROBLEM [--methods M ...] [--out DIR]
    lieflow simulate EXAMPLE [--t1 T] [--method M] [--h H] [--plot FILE]
                                                     (imu: --h is the sample interval)
    lieflow simulate multirotor --monte-carlo N [--scheduler ADDRESS] [--workers K] [--out DIR]
    lieflow methods                                  the table of methods

The subcommands run what the example modules expose (:mod:`lieflow.examples.registry`):
their convergence studies and simulations. Option errors print one line and exit with
status 2, and so does a plotting subcommand run without matplotlib (before it computes);
``--help`` explains each subcommand.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

from . import __version__
from .examples import figure1
from .examples.registry import MONTE_CARLO, SIMULATIONS, STUDIES
from .examples.studies import METHODS as STUDY_METHODS
from .examples.studies import report_convergence
from .methods import METHODS, methods
from .plotting import PLOT_EXTRA, MissingDependency, require

#: Columns of :func:`methods_table`: (header, key of a :func:`lieflow.methods` row).
TABLE_COLUMNS = (("method", "name"), ("order", "order"), ("stages", "stages"),
                 ("f evals", "fevals"), ("exponentials", "exponentials"),
                 ("commutators", "commutators"), ("dexpinv", "dexpinv"),
                 ("dense order", "dense_order"), ("on the manifold", "intrinsic"),
                 ("actions", "actions"))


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


def _folder(text: str) -> str:
    """argparse type: a folder to write into, not an existing file or a path through one;
    created (if missing) and tried for writing before anything is computed."""
    path = Path(text)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                raise argparse.ArgumentTypeError(f"{text!r} is not a folder ({str(part)!r} is a "
                                                 "file)")
            break
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as err:
        raise argparse.ArgumentTypeError(f"cannot write into the folder {text!r}: "
                                         f"{err.strerror or err}") from None
    return text


def _try_writing(path: Path) -> None:
    """Create ``path`` (a file that did not exist) and remove it: ``OSError`` where this
    process cannot write there."""
    with open(path, "x"):
        pass
    path.unlink()


def _figure_file(text: str) -> str:
    """argparse type: a file a figure can be written to (its folder exists and may be
    written into; not a folder; its suffix, if any, one of matplotlib's formats), checked
    before anything is computed."""
    path = Path(text)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give the figure's file name "
                                         "(e.g. run.png)")
    if folder.exists() and not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{str(folder)!r} in {text!r} is a file, not a folder")
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"the folder {str(folder)!r} of {text!r} does not exist "
                                         "(create it first)")
    if not path.exists():
        try:
            _try_writing(path)
        except OSError as err:
            raise argparse.ArgumentTypeError(f"cannot write {text!r}: {err.strerror or err}") from None
    if path.suffix:
        try:
            from matplotlib.backend_bases import FigureCanvasBase
        except ImportError:  # no matplotlib: main names the extra before anything runs
            return text
        formats = FigureCanvasBase.get_supported_filetypes()
        if path.suffix[1:].lower() not in formats:
            raise argparse.ArgumentTypeError(f"{text!r}: matplotlib writes no {path.suffix!r} "
                                             f"files; use one of {', '.join(sorted(formats))}")
    return text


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
# Subcommands: each runs what an example module exposes


def _cmd_figure1(args) -> None:
    figure1.main(args.out, quick=args.quick)


def _cmd_convergence(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report_convergence(STUDIES[args.problem](), args.methods,
                       out / f"convergence_{args.problem}.png", f"convergence: {args.problem}")


def _cmd_simulate(args) -> None:
    options = {"t1": args.t1, "method": args.method, "h": args.h, "plot": args.plot}
    if args.monte_carlo is None:
        given = [f"--{name}" for name in ("workers", "scheduler") if getattr(args, name) is not None]
        if given:
            raise ValueError(f"{' and '.join(given)} {'go' if len(given) > 1 else 'goes'} with "
                             "--monte-carlo N")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be a positive int; got {args.workers}")
    if args.monte_carlo is not None:
        if args.example not in MONTE_CARLO:
            raise ValueError(f"--monte-carlo is a study of {', '.join(MONTE_CARLO)}, not of "
                             f"{args.example}")
        options.update(plot=None, out=args.out, seed=args.seed, scheduler=args.scheduler,
                       workers=args.workers)
        MONTE_CARLO[args.example](args.monte_carlo, **{k: v for k, v in options.items()
                                                       if v is not None})
        return
    SIMULATIONS[args.example](**{k: v for k, v in options.items() if v is not None})


def _cmd_methods(args) -> None:
    print(methods_table())


#: The optional modules a figure needs, as ``(module, extra)``. Each subcommand sets
#: ``needs(args)`` -> such pairs; :func:`main` checks them before the subcommand runs.
PLOTTING = (("matplotlib", PLOT_EXTRA),)


def _add_figure1(sub) -> None:
    """``lieflow figure1 [--out DIR] [--quick]``."""
    p = sub.add_parser("figure1", help="reproduce the seed's Figure 1 (Example 23 on SO(3))",
                       description="Seed Section VII-A, Figure 1: Example 23 (corrected field, "
                       "ERRATA 1) on t in [0, 10] with h in {1/5, 1/10, 1/100, 1/1000, 1/10000} "
                       "by rk4, rkmk4, rkmk4_opt, rkmk6, lie_euler, cg3 and cf4; truth rkmk6 at "
                       "h = 1e-4, cross-checked against DOP853. Writes figure1.png, "
                       "figure1.csv and figure1.json and prints the table.")
    p.add_argument("--out", default=".", type=_folder, metavar="DIR",
                   help="folder for figure1.{png,csv,json} (created if missing; default: .)")
    p.add_argument("--quick", action="store_true",
                   help="drop h = 1e-4 and use DOP853 (rtol = atol = 1e-13) as the truth")
    p.set_defaults(run=_cmd_figure1, needs=lambda args: PLOTTING)


def _add_convergence(sub, method_names) -> None:
    """``lieflow convergence PROBLEM [--methods M ...] [--out DIR]``, PROBLEM from the registry."""
    p = sub.add_parser("convergence", help="order table and log-log plot for an example",
                       description="Errors at t1 for four halving step sizes (0.1 to 0.0125; "
                       "4e-3 to 5e-4 for heavy-top), observed orders, and a log-log plot "
                       "DIR/convergence_PROBLEM.png. The second-order problems run on TG.")
    p.add_argument("problem", choices=tuple(STUDIES), metavar="PROBLEM",
                   help=f"one of: {', '.join(STUDIES)}")
    p.add_argument("--methods", nargs="+", choices=method_names, metavar="M",
                   help=f"methods to compare (default: {' '.join(STUDY_METHODS)})")
    p.add_argument("--out", default=".", type=_folder, metavar="DIR", help="folder for the plot (default: .)")
    p.set_defaults(run=_cmd_convergence, needs=lambda args: PLOTTING)


def _add_simulate(sub, method_names) -> None:
    """``lieflow simulate EXAMPLE [--t1 T] [--method M] [--h H] [--plot FILE]``, EXAMPLE from
    the registry."""
    p = sub.add_parser("simulate", help="run an example, print a summary, draw it",
                       description="Run one of the shipped examples and print a summary; "
                       "with --plot, draw it into FILE. Options left out take the example's "
                       "defaults.")
    p.add_argument("example", choices=tuple(SIMULATIONS), metavar="EXAMPLE",
                   help=f"one of: {', '.join(SIMULATIONS)}")
    p.add_argument("--t1", type=_positive, metavar="T", help="final time (start at t = 0)")
    p.add_argument("--method", choices=method_names, metavar="M",
                   help=f"integrator, one of: {', '.join(method_names)}")
    p.add_argument("--h", type=_positive, metavar="H",
                   help="fixed step size (imu: the IMU's sample interval, one step per sample)")
    p.add_argument("--plot", type=_figure_file, metavar="FILE",
                   help="write a figure of the run (e.g. run.png)")
    p.add_argument("--monte-carlo", type=int, metavar="N",
                   help=f"a dispersion study of N flights with sampled errors ({', '.join(MONTE_CARLO)})"
                   ": figure, CSV and JSON in --out")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --monte-carlo: run on this Dask scheduler (extra lieflow[dask])")
    p.add_argument("--workers", type=int, metavar="K",
                   help="with --monte-carlo: processes on this machine (default: every core)")
    p.add_argument("--seed", type=int, default=0, help="with --monte-carlo: of the draws (default 0)")
    p.add_argument("--out", default=".", type=_folder, metavar="DIR",
                   help="with --monte-carlo: folder for the outputs (default: .)")
    p.set_defaults(run=_cmd_simulate,
                   needs=lambda args: PLOTTING if args.plot or args.monte_carlo else ())


def build_parser() -> argparse.ArgumentParser:
    """The ``lieflow`` argument parser with its four subcommands."""
    parser = _Parser(prog="lieflow", description="Lie group integrators: the seed's experiments "
                     "and examples from the command line.")
    parser.add_argument("--version", action="version", version=f"lieflow {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    method_names = sorted(METHODS)
    _add_figure1(sub)
    _add_convergence(sub, method_names)
    _add_simulate(sub, method_names)
    p = sub.add_parser("methods", help="the table of methods",
                       description="Order, stages, generator evaluations, exponentials, "
                       "commutators and dexpinv evaluations per step, and the actions each "
                       "method accepts.")
    p.set_defaults(run=_cmd_methods, needs=lambda args: ())
    return parser


def main(argv=None) -> int:
    """Entry point of ``lieflow`` and ``python -m lieflow``; returns the exit status.

    Errors that the library reports about the chosen options (``ValueError``, e.g. a
    method that does not accept the example's action) exit with status 2, as option
    errors do. So does a missing optional dependency (matplotlib for a figure): one line
    naming the extra that installs it, checked before anything is computed.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        for module, extra in args.needs(args):
            require(module, extra)
        args.run(args)
        sys.stdout.flush()
    except MissingDependency as err:
        parser.exit(2, f"lieflow {args.command}: {err}\n")
    except ValueError as err:
        parser.exit(2, f"lieflow {args.command}: error: {err}\n")
    except BrokenPipeError:
        # the reader left (lieflow methods | head): end quietly; the rest of the output,
        # flushed at exit, goes nowhere instead of raising again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
