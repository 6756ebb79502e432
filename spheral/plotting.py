"""Plots of profiles against analytic solutions (matplotlib, imported only when plotting).

The figures are drawn on matplotlib's Agg canvas directly, so plotting works without a
display and never changes the backend of the caller's pyplot session.
"""

import os

import numpy as np

from .errors import SpheralError

__all__ = ["plot_profiles", "plot_history"]


def _save(fig, path):
    """``fig`` as a PNG file at ``path``, written atomically (a reader never sees half a
    picture)."""
    from .io._tree import write_atomically

    write_atomically(path, lambda fh: fig.savefig(fh, dpi=110, format="png"))


def _figure(n_panels, width=4.2, height=3.2):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise SpheralError(
            "plotting needs matplotlib: pip install 'pyspheral[plot]' (or matplotlib)") from exc
    cols = 2 if n_panels == 4 else (min(n_panels, 3) or 1)
    rows = -(-n_panels // cols) or 1
    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n_panels)]
    return fig, axes


def plot_profiles(profiles, path, title=None, xlabel="x"):
    """Plot numerical profiles (points) against exact ones (lines) into a PNG file.

    Parameters
    ----------
    profiles : mapping
        ``{"x": coordinates (n,), field name: (numerical (n,), exact (n,) or None), ...}``,
        as returned by a scene's ``Problem.profiles(db, t)``.
    path : str or os.PathLike
        PNG file to write (parent directories are created).
    title : str, optional
        Figure title (e.g. scene, resolution and time).
    xlabel : str, optional
        Label of the coordinate axis (default ``"x"``; ``"r"`` for radial profiles).

    Returns
    -------
    str
        ``path``.

    Raises
    ------
    SpheralError
        matplotlib is missing, or ``profiles`` has no ``"x"`` or no field.
    """
    if "x" not in profiles:
        raise SpheralError("plot_profiles: the profiles have no 'x' coordinates")
    x = np.asarray(profiles["x"], dtype=float).ravel()
    fields = [k for k in profiles if k != "x"]
    if not fields:
        raise SpheralError("plot_profiles: the profiles hold no field to plot")
    order = np.argsort(x, kind="stable")
    fig, axes = _figure(len(fields))
    for ax, name in zip(axes, fields):
        entry = profiles[name]
        num, exact = entry if isinstance(entry, tuple) else (entry, None)
        num = np.asarray(num, dtype=float).ravel()
        ax.plot(x[order], num[order], ".", ms=3, color="C0", label="spheral")
        if exact is not None:
            ex = np.asarray(exact, dtype=float).ravel()
            ax.plot(x[order], ex[order], "-", lw=1.2, color="k", label="exact")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    _save(fig, path)
    return path


def plot_history(history, path, title=None):
    """Plot conserved totals against time (``Controller.history``) into a PNG file.

    Parameters
    ----------
    history : mapping
        At least ``time``, ``mass``, ``total_energy`` and ``dt`` arrays.
    path : str or os.PathLike
    title : str, optional

    Returns
    -------
    str
    """
    t = np.asarray(history["time"], dtype=float)
    panels = [("mass", "mass"), ("total_energy", "total energy"), ("dt", "dt")]
    fig, axes = _figure(len(panels))
    for ax, (key, label) in zip(axes, panels):
        ax.plot(t, np.asarray(history[key], dtype=float), "-", lw=1)
        ax.set_xlabel("t")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    _save(fig, path)
    return path
