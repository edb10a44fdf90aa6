"""The run's figure: drawn from a decimated copy of each signal that keeps every extreme, the same picture to the eye."""

from __future__ import annotations

import dataclasses
import io
import math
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


# -- the run figure's panels ----------------------------------------------------------------------------------------------
def _short(name, seconds, controller="mic"):
    return simulate(load_scenario(ROOT / "scenarios" / f"{name}.yaml", [f"simulation.duration={seconds}"]), controller)


@pytest.fixture(scope="module")
def short_runs():
    """Brief runs through the first contact where there is one (1.09 s on the impact, 1.07 s on the free flyer, 0.75 s
    in 3-D), on a fixed, a free-flying, a free-floating and a 3-D free-flying base."""
    return {"impact": _short("impact", 1.5), "free_motion": _short("free_motion", 0.3),
            "free_flyer_impact": _short("free_flyer_impact", 1.3), "free_floating": _short("free_floating", 0.3),
            "spatial_impact": _short("spatial/spatial_impact", 0.9)}


def _gids(fig):
    return [ax.get_gid() for ax in fig.axes if ax.get_gid()]


def _axis(fig, gid):
    (ax,) = [a for a in fig.axes if a.get_gid() == gid]
    return ax


def _limit_values(ax):
    return sorted({round(abs(float(line.get_ydata()[0])), 9) for line in ax.lines if line.get_gid() == "limit"})


def test_the_run_figure_zooms_on_the_first_contact(short_runs):
    r = short_runs["impact"]
    fig = r.plot()
    assert {"contact-zoom-force", "contact-zoom-error"} <= set(_gids(fig))
    tc, lo, hi = figures.contact_zoom_window(r)
    assert tc == pytest.approx(r.metrics["first_contact_time"]) and lo < tc < hi <= r.signals["t"][-1]
    # the paper's target (M_d 10 kg, K_d 300 N s/m, K_p 100 N/m): ten time constants of its fast mode, 34 ms
    assert hi - tc == pytest.approx(10 * 20 / (300 + math.sqrt(300**2 - 4 * 10 * 100)), rel=1e-9)
    for gid in ("contact-zoom-force", "contact-zoom-error"):
        ax = _axis(fig, gid)
        assert ax.get_xlim() == pytest.approx((lo, hi))
        assert any(line.get_gid() == "first-contact" and line.get_xdata()[0] == tc for line in ax.lines)
    assert not [t for t in fig.texts if t.get_gid() == "no-contact-note"]


def test_a_run_without_contact_says_so_instead_of_zooming(short_runs):
    r = short_runs["free_motion"]
    assert figures.contact_zoom_window(r) is None
    fig = r.plot()
    assert not {"contact-zoom-force", "contact-zoom-error"} & set(_gids(fig))
    (note,) = [t for t in fig.texts if t.get_gid() == "no-contact-note"]
    assert "no wall contact" in note.get_text()


def test_the_torque_limits_are_drawn_where_they_are_finite(short_runs):
    r = short_runs["impact"]
    limits = dict(zip(r.extras["tau_names"], r.extras["limits"]))
    fig = r.plot()
    arm1, arm2 = fig.axes[2], fig.axes[3]
    assert arm1.get_title().startswith("(c) arm 1") and arm2.get_title().startswith("(d) arm 2")
    assert _limit_values(arm1) == sorted({limits["tau_1_1"], limits["tau_1_2"]})
    assert _limit_values(arm2) == sorted({limits["tau_2_1"], limits["tau_2_2"]})
    # an arm without limits (a URDF joint without <limit effort>) draws none; the other arm keeps its own
    unlimited = [np.inf if name.startswith("tau_1_") else lim for name, lim in zip(r.extras["tau_names"], r.extras["limits"])]
    fig = dataclasses.replace(r, extras={**r.extras, "limits": np.array(unlimited)}).plot()
    assert _limit_values(fig.axes[2]) == [] and _limit_values(fig.axes[3]) == sorted({limits["tau_2_1"], limits["tau_2_2"]})


@pytest.mark.parametrize("name, thrusters", [("free_flyer_impact", True), ("free_floating", False), ("spatial_impact", True)])
def test_a_moving_base_has_its_panels(short_runs, name, thrusters):
    r = short_runs[name]
    fig = r.plot()
    gids = set(_gids(fig))
    assert "base-pose-error" in gids
    pose = _axis(fig, "base-pose-error")
    assert len([line for line in pose.lines if line.get_gid() != "limit"]) == (4 if r.scenario.space == "spatial" else 3)
    if thrusters:
        base = r.scenario.base
        assert {"base-thrust-force", "base-thrust-torque"} <= gids and "base-no-thrusters" not in gids
        assert _limit_values(_axis(fig, "base-thrust-force")) == [base.force_limit]
        assert _limit_values(_axis(fig, "base-thrust-torque")) == [base.torque_limit]
    else:
        assert "base-no-thrusters" in gids and not {"base-thrust-force", "base-thrust-torque"} & gids
        assert "no thrusters" in _axis(fig, "base-no-thrusters").texts[0].get_text()


def test_a_fixed_base_has_no_base_panels(short_runs):
    gids = set(_gids(short_runs["impact"].plot()))
    assert not {"base-pose-error", "base-thrust-force", "base-thrust-torque", "base-no-thrusters"} & gids


# -- the compare figures --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def comparison():
    from micbench.studies.compare import compare

    return compare(["mic", "oic"], [ROOT / "scenarios" / "free_flyer_impact.yaml", ROOT / "scenarios" / "impact.yaml"],
                   overrides=["simulation.duration=1.3"], jobs=1)


def test_the_compare_overlay_has_base_panels_on_a_moving_base(comparison):
    fig = comparison.figure("free_flyer_impact")
    assert len(fig.axes) == 5
    pose, thrusters = _axis(fig, "base-pose-error"), _axis(fig, "base-thrusters")
    assert len([line for line in pose.lines]) == 2 * 2  # (position norm and angle, per controller)
    base = load_scenario(ROOT / "scenarios" / "free_flyer_impact.yaml").base
    assert _limit_values(thrusters) == sorted({base.force_limit, base.torque_limit})
    run = comparison.run("free_flyer_impact", "mic")
    assert run.limits["f_base_x"] == base.force_limit and run.limits["n_base"] == base.torque_limit
    fixed = comparison.figure("impact")
    assert len(fixed.axes) == 3 and not [ax for ax in fixed.axes if ax.get_gid()]


def test_compare_writes_each_figure_in_each_format(comparison, tmp_path):
    import json

    written = comparison.write(tmp_path, formats=("png", "svg", "pdf"))
    names = [p.name for p in written]
    for stem in ("mic_vs_oic_overview", "free_flyer_impact_mic_vs_oic", "impact_mic_vs_oic"):
        for fmt, head in (("png", b"\x89PNG\r\n\x1a\n"), ("svg", b"<?xml"), ("pdf", b"%PDF-")):
            assert f"{stem}.{fmt}" in names
            assert (tmp_path / f"{stem}.{fmt}").read_bytes().startswith(head)
    listed = json.loads((tmp_path / "mic_vs_oic.json").read_text())["files"]
    assert {n for n in names if not n.endswith(".json")} == set(listed)
    again = tmp_path / "png_only"
    assert sorted(p.suffix for p in comparison.write(again)) == [".csv", ".json", ".md", ".png", ".png", ".png"]
    with pytest.raises(ValueError, match="figure format must be one of png, pdf, svg, got 'jpg'"):
        comparison.write(tmp_path / "bad", formats=("jpg",))


# -- the overview heat map ------------------------------------------------------------------------------------------------
def test_the_overview_scale_shows_a_ten_percent_difference_and_not_a_one_percent_one():
    from micbench.studies.compare import overview_norm

    norm = overview_norm()
    cmap = figures.matplotlib.colormaps["RdBu_r"]
    white = np.ones(3)
    for ratio in (1.1, 1 / 1.1):
        value = float(norm(math.log10(ratio)))
        assert abs(value - 0.5) >= 0.1
        assert np.abs(np.array(cmap(value)[:3]) - white).max() > 0.2  # (a tint one sees)
    for ratio in (1.01, 1 / 1.01):
        value = float(norm(math.log10(ratio)))
        assert abs(value - 0.5) < 0.03
    assert float(norm(0.0)) == 0.5 and float(norm(1.0)) == 1.0 and float(norm(2.0)) == 1.0 and float(norm(-1.0)) == 0.0
    assert float(norm(math.log10(2.0))) > float(norm(math.log10(1.25))) > float(norm(math.log10(1.1)))  # (monotone)


def test_the_overview_explains_its_grey_cells():
    from micbench.studies.compare import OVERVIEW_GREY
    from tests.test_compare import _synthetic

    res = _synthetic({"impact": {"mic": (0.1, 0.02, 30.0, None, 2000.0), "oic": (0.11, 0.01, 60.0, 5.0, 2000.0)}})
    fig = res.overview_figure()
    (legend,) = fig.legends
    (text,) = legend.get_texts()
    assert text.get_text().startswith("no ratio: the metric does not apply or has no value in one of the two runs")
    (patch,) = legend.get_patches()
    assert patch.get_facecolor()[:3] == pytest.approx(figures.matplotlib.colors.to_rgb(OVERVIEW_GREY))
    image = fig.axes[0].images[0]
    assert image.norm.vmin == -1.0 and image.norm.vmax == 1.0 and np.ma.is_masked(image.get_array())


# -- the files ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt, head", [("png", b"\x89PNG\r\n\x1a\n"), ("pdf", b"%PDF-"), ("svg", b"<?xml")])
def test_figure_bytes_are_the_same_for_the_same_figure(short_runs, fmt, head):
    r = short_runs["free_floating"]
    first, second = figures.figure_bytes(r.plot(), fmt), figures.figure_bytes(r.plot(), fmt)  # (drawn twice)
    assert first == second and first.startswith(head)
    if fmt == "pdf":
        assert b"/CreationDate" not in first and b"Matplotlib" not in first and first.rstrip().endswith(b"%%EOF")
    if fmt == "svg":
        assert b"<svg" in first and b"<dc:date>" not in first and first.rstrip().endswith(b"</svg>")


def test_figure_formats_are_checked():
    assert figures.figure_formats("svg") == ("svg",)
    assert figures.figure_formats(["pdf", "png", "pdf"]) == ("pdf", "png")
    for bad in (("png", "eps"), ()):
        with pytest.raises(ValueError, match="figure format must be one of png, pdf, svg"):
            figures.figure_formats(bad)
