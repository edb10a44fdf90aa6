"""The record of one run: :class:`SimulationResult` (both loops and the compiled engine return one)."""

from __future__ import annotations

import functools
import html
import math
from dataclasses import dataclass, field

from micbench.errors import one_line
from micbench.sim.columns import column_units

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult:
    """The record of one run, sampled at the control rate.

    In a notebook it shows itself in one line (its ``repr``) or as a small
    table (its HTML view: status, real-time factor, the headline metrics);
    :attr:`metrics`, :meth:`plot` and :meth:`to_pandas` give the rest. Its
    analysis lives above the loop: :func:`micbench.analysis.metrics.compute_metrics`
    (the documented metrics) and :func:`micbench.output.figures.plot_result`
    (the paper's six-panel figure), also as ``micbench.compute_metrics`` and
    ``micbench.plot_result``; those two methods import them when called
    (the loop and the engines never do).

    Attributes
    ----------
    scenario : Scenario
    controller : str
    status : {"ok", "diverged", "failed"}
    message : str
        Empty when ok; otherwise e.g. ``"diverged at t = 2.310 s"``.
    signals : dict of str to ndarray
        Time series, each shape (n_samples,) (see :meth:`to_pandas`).
    wall_time : float
        Seconds spent in the simulation loop.
    simulated_time : float
        Seconds of the scenario simulated.
    extras : dict
        The loop's other records: the engine that ran, the final state, the
        target impedance the residuals are measured against, ...
    """

    scenario: object
    controller: str
    status: str
    message: str
    signals: dict
    wall_time: float
    simulated_time: float
    extras: dict = field(default_factory=dict)

    @property
    def real_time_factor(self):
        """Simulated seconds per wall-clock second."""
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def samples(self):
        """How many control samples the run recorded."""
        return len(self.signals.get("t", ()))

    def __repr__(self):
        # one line of at most about 200 characters whatever the names and the message (the time series are left out:
        # a dataclass's own repr printed every sample); _repr_html_ and .metrics give the rest
        what = self.status if not self.message else f"{self.status}: {one_line(self.message, 70)}"
        return (f"<SimulationResult {one_line(getattr(self.scenario, 'name', '?'), 30)} with {one_line(self.controller, 30)}: "
                f"{what}; {self.samples} samples, {self.simulated_time:.3f} s, {self.real_time_factor:.3g}x real time>")

    @functools.cached_property
    def metrics(self):
        """Every metric of the run (:func:`micbench.analysis.metrics.run_metrics`), computed once, when first asked for.

        A read-only mapping with the same keys whatever the status: a run
        that stopped before its first sample has NaN for each (never a
        KeyError), and ``metrics.status`` and ``metrics.reason`` say why.

        Returns
        -------
        RunMetrics
        """
        from micbench.analysis.metrics import run_metrics  # noqa: PLC0415 (the analysis layer is above the loop: see pyproject)

        return run_metrics(self)

    def plot(self):
        """The paper's six-panel figure of the run (:func:`micbench.output.figures.plot_result`), never shown.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from micbench.output.figures import plot_result  # noqa: PLC0415 (the output layer is above the loop: see pyproject)

        return plot_result(self)

    def to_pandas(self):
        """The time series as a :class:`pandas.DataFrame`, one row per control sample, indexed by time.

        Returns
        -------
        pandas.DataFrame
            Shape (n_samples, n_columns - 1): every column of :attr:`signals`
            but ``t``, which is the index (named ``"t"``, seconds). Each
            column's unit is in ``df.attrs["units"]`` (``{column: unit}``,
            ``"t"`` included; :func:`micbench.sim.columns.column_units`).
        """
        import pandas as pd  # noqa: PLC0415 (pandas costs 0.2 s to import; a run needs it only here)

        data = dict(self.signals)
        index = pd.Index(data.pop("t"), name="t")
        df = pd.DataFrame(data, index=index)
        df.attrs["units"] = column_units(self.signals)
        return df

    def _repr_html_(self):
        """A small table for a notebook: the run, its status, real-time factor and headline metrics with units."""
        from micbench.analysis.metrics import OVERVIEW_METRICS, metric_unit  # noqa: PLC0415 (as :attr:`metrics`)

        e = html.escape
        rows = [("scenario", e(str(getattr(self.scenario, "name", "?")))), ("controller", e(str(self.controller))),
                ("status", e(self.status) + (f": {e(one_line(self.message, 200))}" if self.message else "")),
                ("samples", f"{self.samples} ({self.simulated_time:.3f} s simulated)"),
                ("real-time factor", f"{self.real_time_factor:.3g}x ({e(str(self.extras.get('engine', 'python')))} engine)")]
        metrics = self.metrics
        for label, key in OVERVIEW_METRICS:
            value = metrics.get(key)
            if value is None:  # (the metric does not apply: no contact, say)
                text = "-"
            elif isinstance(value, float) and math.isnan(value):  # (no sample to measure: the status row says why)
                text = "n/a"
            else:
                text = f"{value:.4g} {e(metric_unit(key))}".rstrip() if isinstance(value, (int, float)) else e(str(value))
            rows.append((f"{e(label)} <code>{e(key)}</code>", text))
        rows.append(("target impedance", e(metrics.target_impedance)))
        body = "".join(f"<tr><th style='text-align:left'>{k}</th><td style='text-align:left'>{v}</td></tr>" for k, v in rows)
        return f"<table class='micbench-result'>{body}</table>"
