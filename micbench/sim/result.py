"""The record of one run: :class:`SimulationResult` (both loops and the compiled engine return one)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult:
    """The record of one run, sampled at the control rate.

    Its analysis lives above the loop: :func:`micbench.analysis.metrics.compute_metrics`
    (the documented metrics) and :func:`micbench.output.figures.plot_result`
    (the paper's six-panel figure), also as ``micbench.compute_metrics`` and
    ``micbench.plot_result``.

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

    def to_pandas(self):
        """The time series as a :class:`pandas.DataFrame`, one row per control sample."""
        import pandas as pd  # noqa: PLC0415 (pandas costs 0.2 s to import; a run needs it only here)

        return pd.DataFrame(self.signals)
