"""Figures (matplotlib, Agg backend). Functions return a Figure; nothing is shown."""

from __future__ import annotations

__all__ = ["plot_result"]


def plot_result(result):
    """The paper's Figure 4 layout for one run.

    Panels: (a) object tracking errors, (b) velocity errors, (c) arm 1 joint
    torques, (d) arm 2 joint torques, (e) real contact force, (f) real minus
    estimated contact force.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    s = result.signals
    t = s["t"]
    fig = Figure(figsize=(11, 10), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    ax = axes[0, 0]
    ax.plot(t, s["err_x"], label="$e_x$ (m)")
    ax.plot(t, s["err_y"], label="$e_y$ (m)")
    ax.plot(t, s["err_theta"], label=r"$e_\theta$ (rad)")
    ax.set_title("(a) object tracking errors")
    ax = axes[0, 1]
    ax.plot(t, s["derr_x"], label=r"$\dot e_x$ (m/s)")
    ax.plot(t, s["derr_y"], label=r"$\dot e_y$ (m/s)")
    ax.plot(t, s["derr_theta"], label=r"$\dot e_\theta$ (rad/s)")
    ax.set_title("(b) velocity errors")
    names = result.extras["tau_names"]
    for a, ax in zip((1, 2), (axes[1, 0], axes[1, 1])):
        for nm in names:
            if nm.startswith(f"tau_{a}_"):
                ax.plot(t, s[nm], label=rf"$\tau_{{{nm.split('_')[2]}}}$ (N m)")
        ax.set_title(f"({'c' if a == 1 else 'd'}) arm {a} joint torques")
    ax = axes[2, 0]
    ax.plot(t, s["fc_x"], label="$f_{cx}$ (N)")
    ax.plot(t, s["fc_y"], label="$f_{cy}$ (N)")
    ax.set_title("(e) contact force (real)")
    ax = axes[2, 1]
    ax.plot(t, s["fc_x"] - s["fc_est_x"], label=r"$f_{cx} - \hat f_{cx}$ (N)")
    ax.plot(t, s["fc_y"] - s["fc_est_y"], label=r"$f_{cy} - \hat f_{cy}$ (N)")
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
