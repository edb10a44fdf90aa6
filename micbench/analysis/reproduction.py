"""The paper's Figure 4 beside ours: every target of docs/paper-scenario.md ("Figure 4 targets"), its value, and whether it holds.

:func:`reproduction_table` reads one finished run of ``scenarios/impact.yaml``
(MIC); ``micbench report`` writes it to ``results/reproduction.md`` and the
README carries the same table. ``tests/test_reproduction.py`` asserts the
same targets one by one.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from micbench.analysis.metrics import compute_metrics

__all__ = ["reproduction_rows", "reproduction_table", "reproduction_markdown"]


def _fmt(v, digits=4):
    return f"{v:.{digits}g}"


def _max(values):
    """max, or nan for none (a run too short for the target's window)."""
    return float(np.max(values)) if np.size(values) else float("nan")


def reproduction_rows(result, metrics=None):
    """The rows ``(paper, target, micbench, holds)`` of the reproduction table.

    Parameters
    ----------
    result : SimulationResult
        A run of ``scenarios/impact.yaml``.
    metrics : dict, optional
        Its :meth:`~micbench.sim.SimulationResult.metrics` (computed if omitted).
    """
    m = compute_metrics(result) if metrics is None else metrics
    s = result.signals
    t = s["t"]
    rows = []

    tc = m["first_contact_time"]
    rows.append(("contact with the wall at t ≈ 1.0 s", "0.9–1.2 s",
                 "no contact" if tc is None else f"{tc:.3f} s", tc is not None and 0.9 <= tc <= 1.2))

    fcy = float(np.max(np.abs(s["fc_y"])))
    rows.append(("f_cy stays zero", "\\|f_cy\\| < 0.01 N", f"max {_fmt(fcy, 3)} N", fcy < 0.01))

    ex = float(s["err_x"][-1])
    rows.append(("e_x settles at the blocked distance, 0.1 m", "0.1 m ± 2 mm at 10 s", f"{ex:.5f} m", abs(ex - 0.1) < 2e-3))

    window = (t >= 4.0) & (t <= 10.0)
    closed = -(10.0 + 190.0 * np.exp(-t[window]))
    dev = _max(np.abs(s["fc_x"][window] - closed) / np.abs(closed))
    rows.append(("f_cx = −(10 + 190 e^−t) N in steady contact", "within 2 % over 4–10 s",
                 f"within {100 * dev:.2g} %", dev < 0.02))

    fcx = float(s["fc_x"][-1])
    rows.append(("f_cx settles at −k_p e_x = −10 N", "±0.15 N at 10 s", f"{fcx:.3f} N", abs(fcx + 10.0) < 0.15))

    ey = s["err_y"]
    ratio = float(abs(ey[-1]) / abs(ey[0]))
    rows.append(("e_y decays smoothly, keeping its sign", "< 5 % of e_y(0) at 10 s, one sign",
                 f"{100 * ratio:.2g} % ({ey[0]:.4f} → {ey[-1]:.4f} m)",
                 bool(ratio < 0.05 and (np.all(ey > 0) or np.all(ey < 0)))))

    eth = s["err_theta"]
    peak_i = int(np.argmax(np.abs(eth)))
    peak = float(abs(eth[peak_i]))
    end = float(abs(eth[-1]))
    rows.append(("e_θ grows from zero and returns", "< 10 % of its peak at 10 s",
                 f"peak {peak:.4f} rad at {t[peak_i]:.2f} s, {end:.3g} rad ({100 * end / peak:.2g} %) at 10 s",
                 bool(eth[0] == 0.0 and peak > 1e-3 and end < 0.1 * peak)))

    names = result.extras["tau_names"]
    intervals = {n: m[f"saturation_intervals_{n}"] for n in names}
    start = any(iv and iv[0][0] == 0.0 for iv in intervals.values())
    contact = tc is not None and any(abs(a - tc) < 0.1 for iv in intervals.values() for a, _ in iv)
    shown = "; ".join(f"{n}: " + ", ".join(f"{a:.3f}–{b:.3f} s" for a, b in iv[:2]) for n, iv in intervals.items() if iv)
    rows.append(("torques saturate at start-up and at contact", "both", shown or "never", start and contact))

    rel = m["estimate_error_relative_after_impact"]
    err = np.hypot(s["fc_x"] - s["fc_est_x"], s["fc_y"] - s["fc_est_y"])
    late = _max(err[t > tc + 1.0] if tc is not None else err[:0])  # nan: the run ends too soon to tell
    rows.append(("estimate matches except just after impact, \"about 10 %\"", "noticeable in the 0.5 s after contact, "
                 "< 0.05 N from 1 s after", ("no contact" if rel is None else f"{100 * rel:.3g} % just after; max {_fmt(late, 2)} N from 1 s after"),
                 bool(rel is not None and 0.05 < rel < 0.3 and late < 0.05)))  # nan < 0.05 is False

    drift = m["constraint_drift_max"]
    rows.append(("pin drift (exact constraint)", "< 1e-6 m", f"{drift:.2g} m", drift < 1e-6))
    return rows


def reproduction_table(result, metrics=None):
    """:func:`reproduction_rows` as a ``pandas.DataFrame``."""
    return pd.DataFrame(reproduction_rows(result, metrics), columns=["paper (Fig. 4, in words)", "target", "micbench", "holds"])


def reproduction_markdown(result, metrics=None):
    """The table in Markdown, ``holds`` as yes / **no**."""
    lines = ["| paper (Fig. 4, in words) | target | micbench | holds |", "|---|---|---|---|"]
    for paper, target, ours, holds in reproduction_rows(result, metrics):
        lines.append(f"| {paper} | {target} | {ours} | {'yes' if holds else '**no**'} |")
    return "\n".join(lines) + "\n"
