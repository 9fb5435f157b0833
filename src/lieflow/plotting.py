"""Figures for the examples and the command line, and the check for optional dependencies.

matplotlib comes with the ``plot`` extra (``pip install "lieflow[plot]"``) and is imported
only when a figure is drawn. :func:`require` turns a missing optional module into one
sentence that names the extra; the command line prints it and exits with status 2
before it computes anything.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

import numpy as np

#: The extra that installs matplotlib.
PLOT_EXTRA = "plot"


class MissingDependency(ImportError):
    """An optional dependency is not importable; the message names the extra to install."""


def require(module: str, extra: str):
    """Import ``module`` or say which extra of lieflow installs it.

    Parameters
    ----------
    module : str
        Top-level module name, e.g. ``"matplotlib"``.
    extra : str
        The lieflow extra that brings it, e.g. ``"plot"``.

    Returns
    -------
    module
        The imported module.

    Raises
    ------
    MissingDependency
        ``"{module} is missing; install the {extra} extra: pip install "lieflow[{extra}]""``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependency(f"{module} is missing; install the {extra} extra: "
                                f'pip install "lieflow[{extra}]"') from err


def ensure_plotting(path) -> None:
    """Check, before any computation, that a figure asked for with ``path`` can be drawn.

    Parameters
    ----------
    path : str, path-like or None
        Where the figure will go; ``None`` (no figure) checks nothing.

    Raises
    ------
    MissingDependency
        If ``path`` is given and matplotlib is not importable.
    """
    if path:
        require("matplotlib", PLOT_EXTRA)


def panels(n: int = 1, size: tuple = (11, 4.5), projections=None):
    """A figure (constrained layout) with ``n`` axes side by side.

    Parameters
    ----------
    n : int
        Number of axes in the row.
    size : tuple of float
        ``(width, height)`` in inches.
    projections : sequence of str or None, optional
        One per axes (``None`` for 2-D, ``"3d"`` for a 3-D axes); default all 2-D.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : list of matplotlib.axes.Axes
        Length ``n``, left to right.
    """
    require("matplotlib", PLOT_EXTRA)
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    projections = projections or (None,) * n
    axes = [fig.add_subplot(1, n, i + 1, projection=p) for i, p in enumerate(projections)]
    return fig, axes


def finish(fig, title=None, path=None, dpi: int = 120, announce: bool = False):
    """Grid every 2-D axes of ``fig``, give it a title and save it to ``path`` if given.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    title : str, optional
        The figure's title (``suptitle``).
    path : str or path-like, optional
        File to write; its suffix picks the format (none: ``.png`` is added, as
        matplotlib does, and the path printed is the file written).
    dpi : int
    announce : bool
        Print ``wrote PATH`` after saving.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    for ax in fig.axes:
        if ax.name != "3d":
            ax.grid(True, alpha=0.4)
    if title:
        fig.suptitle(title)
    if path is not None:
        path = Path(path)
        path = path if path.suffix else path.with_suffix(".png")
        fig.savefig(path, dpi=dpi)
        if announce:
            print(f"wrote {path}")
    return fig


def curves(ax, t, ys, labels, **properties) -> None:
    """Plot the columns of ``ys`` against ``t`` with their labels, set ``properties``, add a legend.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    t : array, shape (K,)
    ys : array, shape (K, n)
        Only the first ``len(labels)`` columns are drawn.
    labels : sequence of str
    **properties
        Passed to ``ax.set`` (``xlabel``, ``ylabel``, ``title``, ...).
    """
    for i, label in enumerate(labels):
        ax.plot(t, ys[:, i], label=label)
    ax.set(**properties)
    ax.legend()


def pair(path, title: str, left: Callable, right: Callable, size: tuple = (11, 4.5),
         dpi: int = 120):
    """Save a two-panel figure and print ``wrote PATH``.

    Parameters
    ----------
    path : str or path-like
    title : str
    left, right : callable
        ``left(ax)`` and ``right(ax)`` draw on the left and right axes.
    size : tuple of float
        ``(width, height)`` in inches.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = panels(2, size)
    left(axes[0])
    right(axes[1])
    return finish(fig, title, path, dpi, announce=True)


def few_ticks(ax, n: int = 4):
    """At most ``n`` ticks on each axis of ``ax`` (2-D or 3-D), so labels do not run into
    each other."""
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, getattr(ax, "zaxis", None)):
        if axis is not None:
            axis.set_major_locator(MaxNLocator(n))


def convergence_figure(rows: list, title: str, path=None):
    """Error against step size, log-log, one line per method; saved to ``path`` if given.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`lieflow.examples.studies.convergence` (``method``, ``order``,
        ``h``, ``error``, ``observed``), each method's rows largest step first.
    title : str
    path : str or path-like, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax,) = panels(1, (7, 5))
    runs = {name: [r for r in rows if r["method"] == name]
            for name in dict.fromkeys(r["method"] for r in rows)}
    drawn = {}
    for name, mine in runs.items():
        errors = np.array([r["error"] for r in mine])
        twin = next((other for other, e in drawn.items()
                     if e.shape == errors.shape and np.allclose(e, errors, rtol=0.02)), None)
        ax.loglog([r["h"] for r in mine], errors, marker="o", linestyle="--" if twin else "-",
                  label=_convergence_label(name, mine, twin))
        drawn[name] = errors
    _reference_slopes(ax, runs)
    ax.set(xlabel="step size h", ylabel="error at t1", title=title)
    ax.legend(fontsize="small")
    return finish(fig, path=path)


def _convergence_label(name, mine, twin):
    """``name (order p, observed q)``; the observed order is the last one fitted above
    round-off (none when every error is at it), and a line drawn over another says so."""
    fitted = [r["observed"] for r in mine if np.isfinite(r["observed"])]
    observed = f"observed {fitted[-1]:.2f}" if fitted else "at round-off: no order"
    label = f"{name} (order {mine[0]['order']}, {observed})"
    return label + (f"; on top of {twin}" if twin else "")


def _reference_slopes(ax, runs):
    """A dotted ``h^p`` line for each stated order ``p``, a factor 4 below the first method
    of that order at its largest step (beside its line, not on it), labelled there."""
    first = {}
    for mine in runs.values():
        first.setdefault(mine[0]["order"], mine)
    for p, mine in sorted(first.items()):
        h = np.array([r["h"] for r in mine])
        line = 0.25 * mine[0]["error"] * (h / h[0]) ** p
        ax.loglog(h, line, color="grey", linestyle=":", linewidth=1)
        ax.annotate(f"h^{p}", (h[0], line[0]), color="grey", fontsize="small",
                    xytext=(-4, -4), textcoords="offset points", ha="right", va="top")
