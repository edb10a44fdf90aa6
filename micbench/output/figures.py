"""Figures (matplotlib, Agg backend). Functions return a Figure; nothing is shown.

Each Figure is built with an Agg canvas of its own: pyplot is never
imported and the process's backend is never changed (``matplotlib.use``
would close every pyplot figure of a caller's session), so no display and no
interactive backend is needed. An ``MPLBACKEND`` that matplotlib does not
know (which fails its import) is set aside while this module imports it.
"""

from __future__ import annotations

import os
import sys

try:
    import matplotlib  # (alone and first: an MPLBACKEND that matplotlib does not know fails this import)
except ValueError:  # (an unknown MPLBACKEND, which matplotlib's import validates; these figures never use it)
    if not os.environ.get("MPLBACKEND"):
        raise
    for _name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:  # (the failed import's half)
        del sys.modules[_name]
    _backend = os.environ.pop("MPLBACKEND")
    try:
        import matplotlib  # noqa: F401
    finally:
        os.environ["MPLBACKEND"] = _backend
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["plot_result", "plot_stability_map", "decimate", "Figure", "FigureCanvasAgg", "matplotlib"]

#: pixel columns a panel of :func:`plot_result` is drawn at (more than its width at the saved 110 dpi: about 520)
PANEL_COLUMNS = 700


def decimate(t, y, columns=PANEL_COLUMNS):
    """``(t, y)`` reduced to the points that draw the same line at ``columns`` pixel columns, every extreme kept.

    The samples are cut into ``columns`` runs of consecutive samples (one
    per pixel column, ``t`` being uniform); each run keeps its minimum and
    its maximum, in the order they occur, and the first and last samples
    are kept. A line through the kept points reaches every extreme of every
    column, so the picture is the one of all the samples; at most
    ``2 * columns + 2`` points remain. A signal with a non-finite value (a
    gap in the line) or short enough already is returned whole.

    Parameters
    ----------
    t, y : ndarray, shape (n,)
    columns : int

    Returns
    -------
    t, y : ndarray, shape (m,)
    """
    n = len(y)
    if n <= 2 * columns + 2 or not np.isfinite(y).all():
        return t, y
    per = -(-n // columns)  # samples per column (the last column may hold fewer)
    padded = np.concatenate([y, np.full(per * columns - n, y[-1])]).reshape(columns, per)  # (repeats the last sample)
    start = np.arange(columns) * per
    keep = np.concatenate([[0, n - 1], start + padded.argmin(axis=1), start + padded.argmax(axis=1)])
    keep = np.unique(np.minimum(keep, n - 1))  # (sorted: the order in time)
    return t[keep], y[keep]


def plot_result(result):
    """The paper's Figure 4 layout for one run.

    Panels: (a) object tracking errors, (b) velocity errors, (c) arm 1 joint
    torques, (d) arm 2 joint torques, (e) real contact force, (f) real minus
    estimated contact force. Each line is drawn from :func:`decimate`'s
    points (every extreme of every pixel column), which draws the same
    picture as all the samples in a fraction of the time.

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = result.signals
    t = s["t"]

    def line(ax, y, label):
        ax.plot(*decimate(t, y), label=label)

    # fixed margins, not the constrained layout: the panels and their labels are always the same, and the layout's
    # passes over every tick label took half the figure's time
    fig = Figure(figsize=(11, 10))
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.05, top=0.94, wspace=0.18, hspace=0.22)
    axes = fig.subplots(3, 2, sharex=True)
    spatial = "err_z" in s
    lin = ("x", "y", "z") if spatial else ("x", "y")
    ax = axes[0, 0]
    for c in lin:
        line(ax, s[f"err_{c}"], f"$e_{c}$ (m)")
    # spatial: the angle of R_des R^T (>= 0), a representation-free orientation error
    line(ax, s["err_theta"], r"$|e_R|$ (rad)" if spatial else r"$e_\theta$ (rad)")
    ax.set_title("(a) object tracking errors", y=1.0)  # (y given: a fixed place; the automatic one measures every tick label)
    ax = axes[0, 1]
    for c in lin:
        line(ax, s[f"derr_{c}"], rf"$\dot e_{c}$ (m/s)")
    for c in (("roll", "pitch", "yaw") if spatial else ("theta",)):
        line(ax, s[f"derr_{c}"], rf"$\dot e_{{\{c}}}$ (rad/s)" if c == "theta" else rf"$\dot e_{{{c}}}$ (rad/s)")
    ax.set_title("(b) velocity errors", y=1.0)
    names = result.extras["tau_names"]
    for a, ax in zip((1, 2), (axes[1, 0], axes[1, 1])):
        for nm in names:
            if nm.startswith(f"tau_{a}_"):
                line(ax, s[nm], rf"$\tau_{{{nm.split('_')[2]}}}$ (N m)")
        ax.set_title(f"({'c' if a == 1 else 'd'}) arm {a} joint torques", y=1.0)
    ax = axes[2, 0]
    for c in lin:
        line(ax, s[f"fc_{c}"], f"$f_{{c{c}}}$ (N)")
    ax.set_title("(e) contact force (real)", y=1.0)
    ax = axes[2, 1]
    for c in lin:
        line(ax, s[f"fc_{c}"] - s[f"fc_est_{c}"], rf"$f_{{c{c}}} - \hat f_{{c{c}}}$ (N)")
    ax.set_title("(f) real minus estimated contact force", y=1.0)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize=8)
    for ax in axes[2]:
        ax.set_xlabel("t (s)")
    status = "" if result.status == "ok" else f" -- {result.message}"
    fig.suptitle(f"{result.scenario.name}: {result.controller}{status}")
    return fig


def plot_stability_map(table, keys, *, value="spectral_radius"):
    """``value`` over two swept keys, with the stability boundary drawn. Returns a Figure.

    ``value`` is ``spectral_radius`` (sampled loops: boundary at 1) or
    ``spectral_abscissa`` (continuous, 1/s: boundary at 0).
    """
    x, y = keys
    level = 1.0 if value == "spectral_radius" else 0.0
    piv = table.pivot(index=y, columns=x, values=value)
    values = np.where(np.isfinite(piv.values), piv.values, np.nan)
    fig = Figure(figsize=(7, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    mesh = ax.pcolormesh(piv.columns.values, piv.index.values, values, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=value.replace("_", " ") + (" (1/s)" if level == 0 else ""))
    if np.nanmin(values) < level < np.nanmax(values):
        ax.contour(piv.columns.values, piv.index.values, values, levels=[level], colors="red", linewidths=2)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"stability map (red: {value.replace('_', ' ')} {level:g})")
    return fig
