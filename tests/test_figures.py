"""The run's figure: drawn from a decimated copy of each signal that keeps every extreme, the same picture to the eye."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from micbench.output import figures
from micbench.output.figures import decimate
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 5000), columns=st.integers(1, 400), seed=st.integers(0, 2**32 - 1), steps=st.booleans())
def test_decimate_keeps_every_extreme_of_every_column_in_order(n, columns, seed, steps):
    rng = np.random.default_rng(seed)
    y = rng.standard_normal(n).cumsum() if not steps else rng.integers(-3, 3, n).astype(float)
    t = np.arange(n) / 1000.0
    td, yd = decimate(t, y, columns)
    assert len(td) == len(yd) <= max(n, 2 * columns + 2)
    idx = np.searchsorted(t, td)
    assert np.all(np.diff(idx) > 0) and np.array_equal(t[idx], td) and np.array_equal(y[idx], yd)  # a subset, in order
    assert idx[0] == 0 and idx[-1] == n - 1
    if len(td) < n:  # decimated: each column's minimum and maximum are among the kept points
        per = -(-n // columns)
        for c in range(columns):
            block = y[c * per:(c + 1) * per]
            if block.size:
                kept = yd[(idx >= c * per) & (idx < (c + 1) * per)]
                assert kept.min() == block.min() and kept.max() == block.max()


def test_decimate_returns_a_signal_with_gaps_whole():
    t = np.arange(5000.0)
    y = np.sin(t)
    y[100] = np.nan  # (matplotlib breaks the line there; decimating would join across the gap)
    assert decimate(t, y, 100)[1] is y


def _picture(result):
    buf = io.BytesIO()
    figures.plot_result(result).savefig(buf, format="png", dpi=110)
    buf.seek(0)
    return mpimg.imread(buf)


def test_the_decimated_figure_is_the_full_one_to_the_eye(monkeypatch):
    # the paper's run, 10001 samples per signal: drawn from the decimated copies and from every sample
    result = simulate(load_scenario(ROOT / "scenarios/impact.yaml"), "mic")
    decimated = _picture(result)
    monkeypatch.setattr(figures, "decimate", lambda t, y, columns=0: (t, y))
    full = _picture(result)
    monkeypatch.setattr(figures, "decimate", lambda t, y, columns=0: (t[::20], y[::20]))
    subsampled = _picture(result)  # (what a naive thinning draws: the impact's spikes are cut)

    def differing(a, b):
        return (np.abs(a - b).max(axis=2) > 0.3).mean()

    assert decimated.shape == full.shape
    assert differing(decimated, full) < 1e-3  # measured 3.5e-4: antialiasing where a line's vertices differ
    assert differing(subsampled, full) > 1e-2  # measured 1.2e-2: the comparison can tell a different picture
