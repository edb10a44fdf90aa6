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
import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from micbench.output.formats import FIGURE_FORMATS, figure_formats  # noqa: F401 (re-exported: named here before)

__all__ = ["plot_result", "plot_stability_map", "plot_rendered_impedance", "plot_wall_range", "decimate", "contact_zoom_window", "figure_bytes", "figure_formats",
           "FIGURE_FORMATS", "Figure", "FigureCanvasAgg", "matplotlib"]

#: what each format's writer would stamp that changes from run to run (the time, matplotlib's version): left out
_STAMPS = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None, "CreationDate": None},
           "svg": {"Creator": None, "Date": None}}


def figure_bytes(fig, fmt="png", *, dpi=110):
    """``fig`` as the bytes of a ``fmt`` file (one of :data:`FIGURE_FORMATS`), the same bytes for the same figure.

    PNG at ``dpi``; PDF and SVG as vectors, with no creation date or
    software stamp, the PDF's text as TrueType (Type 42: editable, and what
    journals ask for instead of Type 3) and the SVG's ids from a fixed salt.
    """
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "micbench", "pdf.fonttype": 42}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=_STAMPS[fmt])
    return buf.getvalue()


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


def contact_zoom_window(result):
    """``(t_contact, start, stop)``: the window of :func:`plot_result`'s zoom on the first contact, or None without one.

    The first contact is the first sample at which a wall pushes on the
    object (the ``first_contact_time`` metric). The window covers the
    impact's transient as the target impedance shapes it (the one the run
    is measured against: :func:`~micbench.analysis.metrics.target_impedance_of`): after the contact,
    ten time constants of its fastest decaying mode, ``1 / max Re(-s)`` over
    the roots of ``M_d s^2 + K_d s + K_p`` of every axis (the slowest such
    mode over the axes; for the paper's impact, M_d = 10 kg, K_d = 300 N s/m,
    K_p = 100 N/m: 34 ms, a window of 0.34 s), and at least 20 control
    periods; before it a sixth of that. Both are cut to the run's samples.

    Returns
    -------
    tuple of float, or None
    """
    # (the metric's own definition of contact, and the target the run is measured against)
    from micbench.analysis.metrics import _first_contact_index, target_impedance_of  # noqa: PLC0415

    s = result.signals
    if "fc_x" not in s or not len(s["t"]):
        return None
    i = _first_contact_index(s)
    if i is None:
        return None
    t = s["t"]
    M, D, K = np.broadcast_arrays(*(np.atleast_1d(v) for v in target_impedance_of(result)[1:]))
    rates = []
    for m, d, k in zip(M, D, K):
        disc = d * d - 4 * m * k
        rate = (d + np.sqrt(disc)) / (2 * m) if disc >= 0 else d / (2 * m)  # (the fastest decay of the axis)
        if not rate > 0:  # undamped: its oscillation's frequency, so ten periods (or the run, without stiffness)
            rate = np.sqrt(k / m) / (2 * np.pi) if k > 0 else 1.0 / max(float(t[-1] - t[0]), 1e-9)
        rates.append(rate)
    after = max(10.0 / min(rates), 20 * result.scenario.simulation.control_period)
    tc = float(t[i])
    return tc, max(float(t[0]), tc - after / 6), min(float(t[-1]), tc + after)


def _limit_lines(ax, lines, limits, unit):
    """Dashed lines at +- each finite limit of ``lines`` (``(handle, signal)`` pairs, one limit each), one pair per
    value, labelled once: in the colour of its line where one line has that limit, grey where several share it. Where
    every limit is more than 3 times the signals' peak the view stays on the signals, the label saying "off scale"."""
    finite = [(handle, float(lim)) for (handle, _), lim in zip(lines, limits) if np.isfinite(lim)]
    if not finite:
        return
    peak = max((float(np.nanmax(np.abs(y))) for _, y in lines if len(y) and np.isfinite(y).any()), default=0.0)
    values = sorted({lim for _, lim in finite})
    far = peak > 0 and values[0] > 3 * peak
    view = ax.get_ylim()
    for lim in values:
        owners = [handle for handle, value in finite if value == lim]
        color = owners[0].get_color() if len(owners) == 1 else "0.35"
        label = f"$\\pm${lim:g} {unit} limit" + (" (off scale)" if far else "")
        for sign in (1, -1):
            ax.axhline(sign * lim, ls="--", lw=0.9, color=color, alpha=0.8, gid="limit", label=label if sign == 1 else None)
    if far:
        ax.set_ylim(*view)


def plot_result(result):
    """The paper's Figure 4 layout for one run, with a zoom on the first contact and, for a moving base, its panels.

    Panels: (a) object tracking errors, (b) velocity errors, (c) arm 1 joint
    torques, (d) arm 2 joint torques, each with dashed lines at +- its
    joints' torque limits, (e) real contact force, (f) real minus estimated
    contact force; where a wall touches the object, (g) the contact force
    and (h) the object's errors over :func:`contact_zoom_window` (the
    impact's transient; without contact the figure says there is none); and
    on a moving base (free-flying, free-floating), (i) the base's pose error
    from the pose it holds and, free-flying, (j) its thruster forces and (k)
    torques with dashed lines at their limits (a free-floating base has no
    thrusters, which the panel says). Each line is drawn from
    :func:`decimate`'s points (every extreme of every pixel column), which
    draws the same picture as all the samples in a fraction of the time.
    Each panel's axes carry a ``gid`` naming it (``contact-zoom-force``,
    ``contact-zoom-error``, ``base-pose-error``, ``base-thrust-force``,
    ``base-thrust-torque``) and the limit lines ``gid`` ``limit``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = result.signals
    t = s["t"]

    def line(ax, y, label, tt=None):
        return ax.plot(*decimate(t if tt is None else tt, y), label=label)[0]

    spatial = "err_z" in s
    lin = ("x", "y", "z") if spatial else ("x", "y")
    zoom = contact_zoom_window(result)
    base_moves = "base_err_x" in s
    rows = 3 + (zoom is not None) + base_moves
    # fixed margins, not the constrained layout: the panels and their labels are always the same, and the layout's
    # passes over every tick label took half the figure's time
    height = 10.0 / 3 * rows
    fig = Figure(figsize=(11, height))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(rows, 2, left=0.06, right=0.98, bottom=0.5 / height, top=1 - 0.6 / height, wspace=0.18,
                            hspace=0.22 * 3 / rows + 0.12)
    first = fig.add_subplot(grid[0, 0])
    axes = np.array([[first if (r, c) == (0, 0) else fig.add_subplot(grid[r, c], sharex=first) for c in range(2)]
                     for r in range(3)])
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
    limits = dict(zip(names, np.asarray(result.extras.get("limits", [np.nan] * len(names)), float)))
    for a, ax in zip((1, 2), (axes[1, 0], axes[1, 1])):
        drawn = []
        for nm in names:
            if nm.startswith(f"tau_{a}_"):
                drawn.append((line(ax, s[nm], rf"$\tau_{{{nm.split('_')[2]}}}$ (N m)"), s[nm], limits.get(nm, np.nan)))
        if drawn:
            _limit_lines(ax, [(h, y) for h, y, _ in drawn], [lim for _, _, lim in drawn], "N m")
        ax.set_title(f"({'c' if a == 1 else 'd'}) arm {a} joint torques", y=1.0)
    ax = axes[2, 0]
    for c in lin:
        line(ax, s[f"fc_{c}"], f"$f_{{c{c}}}$ (N)")
    ax.set_title("(e) contact force (real)", y=1.0)
    ax = axes[2, 1]
    for c in lin:
        line(ax, s[f"fc_{c}"] - s[f"fc_est_{c}"], rf"$f_{{c{c}}} - \hat f_{{c{c}}}$ (N)")
    ax.set_title("(f) real minus estimated contact force", y=1.0)
    for ax in axes[:2].flat:
        ax.tick_params(labelbottom=False)
    for ax in axes[2]:
        ax.set_xlabel("t (s)")
    extra = []
    row = 3
    if zoom is not None:
        tc, lo, hi = zoom
        k0, k1 = np.searchsorted(t, lo), np.searchsorted(t, hi, side="right")
        tw = t[k0:k1]
        zf, ze = fig.add_subplot(grid[row, 0], gid="contact-zoom-force"), fig.add_subplot(grid[row, 1], gid="contact-zoom-error")
        for c in lin:
            line(zf, s[f"fc_{c}"][k0:k1], f"$f_{{c{c}}}$ (N)", tw)
            line(ze, s[f"err_{c}"][k0:k1], f"$e_{c}$ (m)", tw)
        line(ze, s["err_theta"][k0:k1], r"$|e_R|$ (rad)" if spatial else r"$e_\theta$ (rad)", tw)
        for ax in (zf, ze):
            ax.axvline(tc, ls=":", color="0.3", lw=1.0, label=f"first contact, t = {tc:.4g} s", gid="first-contact")
            ax.set_xlim(lo, hi)
            ax.set_xlabel("t (s)")
        zf.set_title("(g) contact force around the first contact", y=1.0)
        ze.set_title("(h) object errors around the first contact", y=1.0)
        extra += [zf, ze]
        row += 1
    if base_moves:
        extra += _base_panels(fig, grid[row, :], result, line, limits, first)
    for ax in [*axes.flat, *extra]:
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize=8)
    status = "" if result.status == "ok" else f" -- {result.message}"
    fig.suptitle(f"{result.scenario.name}: {result.controller}{status}", y=1 - 0.15 / height)  # (its inches from the top)
    if zoom is None:
        fig.text(0.5, 0.15 / height, "no wall contact in this run: no zoom on a first contact", ha="center", fontsize=9,
                 style="italic", gid="no-contact-note")
    return fig


def _base_panels(fig, cell, result, line, limits, first):
    """A moving base's row: (i) its pose error and, free-flying, (j) the thruster forces and (k) torques with their limits."""
    s = result.signals
    spatial = "base_err_z" in s
    flying = "f_base_x" in s
    sub = cell.subgridspec(1, 3 if flying else 2, wspace=0.25)
    ax = fig.add_subplot(sub[0, 0], sharex=first, gid="base-pose-error")
    for c in ("x", "y", "z") if spatial else ("x", "y"):
        line(ax, s[f"base_err_{c}"], f"$e_{{b{c}}}$ (m)")
    if spatial:
        line(ax, s["base_err_angle"], r"$|e_{bR}|$ (rad)")
    else:
        line(ax, s["base_err_theta"], r"$e_{b\theta}$ (rad)")
    ax.set_title("(i) base pose error (from the pose it holds)", y=1.0)
    ax.set_xlabel("t (s)")
    out = [ax]
    if not flying:
        note = fig.add_subplot(sub[0, 1], gid="base-no-thrusters")
        note.axis("off")
        note.text(0.5, 0.5, "free-floating base: no thrusters\n(the base is not actuated)", ha="center", va="center",
                  fontsize=10, style="italic", transform=note.transAxes)
        return out
    for k, (kind, unit, letter) in enumerate((("f", "N", "j"), ("n", "N m", "k")), start=1):
        ax = fig.add_subplot(sub[0, k], sharex=first, gid="base-thrust-force" if kind == "f" else "base-thrust-torque")
        names = [n for n in s if n.startswith(f"{kind}_base") and not n.endswith("_cmd")]
        drawn = [(line(ax, s[n], f"${kind}_{{b{n.split('_')[-1] if n.count('_') == 2 else ''}}}$ ({unit})"), s[n]) for n in names]
        _limit_lines(ax, drawn, [limits.get(n, np.nan) for n in names], unit)
        ax.set_title(f"({letter}) thruster {'forces' if kind == 'f' else 'torques'}", y=1.0)
        ax.set_xlabel("t (s)")
        out.append(ax)
    return out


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


def plot_rendered_impedance(rendered):
    """Bode plot of a :class:`~micbench.analysis.impedance.RenderedImpedance`: per coordinate, the magnitude and the phase
    of the rendered compliance (solid) and the target's (dashed), the summary band shaded. Returns a Figure."""
    coordinates = rendered.coordinates
    columns = min(3, len(coordinates))
    blocks = -(-len(coordinates) // columns)
    fig = Figure(figsize=(4.2 * columns, 5.2 * blocks), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2 * blocks, columns, sharex=True, squeeze=False)
    f = rendered.frequency
    for c, name in enumerate(coordinates):
        mag_ax, phase_ax = axes[2 * (c // columns), c % columns], axes[2 * (c // columns) + 1, c % columns]
        unit = "rad/(N m)" if name in ("theta",) or name.startswith("rot") else "m/N"
        for values, style, label in ((rendered.achieved[c], "-", f"rendered ({rendered.controller})"),
                                     (rendered.target[c], "--", "target (ZOH)")):
            mag_ax.loglog(f, np.abs(values), style, label=label)
            phase_ax.semilogx(f, np.degrees(np.unwrap(np.angle(values))), style)
        for ax in (mag_ax, phase_ax):
            ax.axvspan(*rendered.band, color="0.92", zorder=0)
            ax.grid(True, which="both", alpha=0.3)
        mag_ax.set_title(f"{rendered.port} {name}")
        mag_ax.set_ylabel(f"|compliance| ({unit})")
        phase_ax.set_ylabel("phase (deg)")
        phase_ax.set_xlabel("frequency (Hz)")
        if c == 0:
            mag_ax.legend(fontsize="small")
    for c in range(len(coordinates), blocks * columns):  # (an empty cell of the last block)
        axes[2 * (c // columns), c % columns].set_visible(False)
        axes[2 * (c // columns) + 1, c % columns].set_visible(False)
    fig.suptitle(f"{rendered.scenario}: compliance at the {rendered.port} port, t = {rendered.at:g} s (shaded: the table's band)")
    return fig


def plot_wall_range(wall_range):
    """The stable range of walls of a :class:`~micbench.analysis.zwidth.WallRange`: every point computed (stiffness on
    a log axis, damping), marked by its verdict, the largest stable stiffness per damping joined, and the scenario's own
    wall. Returns a Figure."""
    grid = wall_range.grid
    fig = Figure(figsize=(7, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for verdict, style in (("stable", dict(marker="o", color="tab:green")), ("marginal", dict(marker="s", color="tab:orange")),
                           ("unstable", dict(marker="x", color="tab:red")), ("no equilibrium", dict(marker="+", color="0.5"))):
        rows = grid[grid["verdict"] == verdict]
        if len(rows):
            ax.scatter(rows["stiffness"], rows["damping"], label=verdict, linestyle="none", **style)
    limits = [(b, k) for b, k in wall_range.limits if np.isfinite(k)]
    if limits:
        ax.plot([k for _, k in limits], [b for b, _ in limits], "k-", lw=1.5, label="largest stable stiffness")
    ax.scatter([wall_range.nominal_stiffness], [wall_range.nominal_damping], marker="*", s=180, color="tab:blue", zorder=5,
               label="the scenario's wall")
    ax.set_xscale("log")
    ax.set_xlabel("wall stiffness k_w (N/m)")
    ax.set_ylabel("wall damping b_w (N s/m)")
    ax.set_title(f"{wall_range.scenario}, {wall_range.controller}: in-contact equilibrium's stability")
    ax.legend(fontsize="small")
    return fig
