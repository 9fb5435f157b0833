"""Figures for the examples and the command line, and the check for optional dependencies.

matplotlib comes with the ``plot`` extra (``pip install "lieflow[plot]"``) and is imported
only when a figure is drawn. :func:`require` turns a missing optional module into one
sentence that names the extra; the command line prints it and exits with status 2
before it computes anything.
"""

from __future__ import annotations

import importlib
from typing import Callable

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
        File to write; its suffix picks the format.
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
    for name in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == name]
        ax.loglog([r["h"] for r in mine], [r["error"] for r in mine], marker="o",
                  label=f"{name} (order {mine[0]['order']}, observed {mine[-1]['observed']:.2f})")
    ax.set(xlabel="step size h", ylabel="error at t1", title=title)
    ax.legend(fontsize="small")
    return finish(fig, path=path)
