"""Figures (matplotlib, Agg backend). Functions return a Figure; nothing is shown."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_result", "plot_stability_map"]


def plot_result(result):
    """The paper's Figure 4 layout for one run.

    Panels: (a) object tracking errors, (b) velocity errors, (c) arm 1 joint
    torques, (d) arm 2 joint torques, (e) real contact force, (f) real minus
    estimated contact force.

    Returns
    -------
    matplotlib.figure.Figure
    """
    matplotlib.use("Agg")

    s = result.signals
    t = s["t"]
    fig = Figure(figsize=(11, 10), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    spatial = "err_z" in s
    lin = ("x", "y", "z") if spatial else ("x", "y")
    ax = axes[0, 0]
    for c in lin:
        ax.plot(t, s[f"err_{c}"], label=f"$e_{c}$ (m)")
    # spatial: the angle of R_des R^T (>= 0), a representation-free orientation error
    ax.plot(t, s["err_theta"], label=r"$|e_R|$ (rad)" if spatial else r"$e_\theta$ (rad)")
    ax.set_title("(a) object tracking errors")
    ax = axes[0, 1]
    for c in lin:
        ax.plot(t, s[f"derr_{c}"], label=rf"$\dot e_{c}$ (m/s)")
    for c in (("roll", "pitch", "yaw") if spatial else ("theta",)):
        ax.plot(t, s[f"derr_{c}"], label=rf"$\dot e_{{\{c}}}$ (rad/s)" if c == "theta" else rf"$\dot e_{{{c}}}$ (rad/s)")
    ax.set_title("(b) velocity errors")
    names = result.extras["tau_names"]
    for a, ax in zip((1, 2), (axes[1, 0], axes[1, 1])):
        for nm in names:
            if nm.startswith(f"tau_{a}_"):
                ax.plot(t, s[nm], label=rf"$\tau_{{{nm.split('_')[2]}}}$ (N m)")
        ax.set_title(f"({'c' if a == 1 else 'd'}) arm {a} joint torques")
    ax = axes[2, 0]
    for c in lin:
        ax.plot(t, s[f"fc_{c}"], label=f"$f_{{c{c}}}$ (N)")
    ax.set_title("(e) contact force (real)")
    ax = axes[2, 1]
    for c in lin:
        ax.plot(t, s[f"fc_{c}"] - s[f"fc_est_{c}"], label=rf"$f_{{c{c}}} - \hat f_{{c{c}}}$ (N)")
    ax.set_title("(f) real minus estimated contact force")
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
    matplotlib.use("Agg")

    x, y = keys
    level = 1.0 if value == "spectral_radius" else 0.0
    piv = table.pivot(index=y, columns=x, values=value)
    values = np.where(np.isfinite(piv.values), piv.values, np.nan)
    fig = Figure(figsize=(7, 5.5), layout="constrained")
    ax = fig.subplots()
    mesh = ax.pcolormesh(piv.columns.values, piv.index.values, values, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=value.replace("_", " ") + (" (1/s)" if level == 0 else ""))
    if np.nanmin(values) < level < np.nanmax(values):
        ax.contour(piv.columns.values, piv.index.values, values, levels=[level], colors="red", linewidths=2)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"stability map (red: {value.replace('_', ' ')} {level:g})")
    return fig
