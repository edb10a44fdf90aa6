"""--format on the commands that draw: compare and report's figures, a two-key stability sweep's map."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from micbench.cli import main
from micbench.cli.app import UsageError, figure_formats_option

pytestmark = pytest.mark.cli


def _valid(path):
    """Whether ``path`` is a whole file of the format its suffix names."""
    data = path.read_bytes()
    if path.suffix == ".pdf":
        return data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    if path.suffix == ".svg":
        return ET.fromstring(data).tag == "{http://www.w3.org/2000/svg}svg"
    return data.startswith(b"\x89PNG\r\n\x1a\n")


def test_the_option_takes_repeats_and_comma_lists_in_order_each_once():
    assert figure_formats_option([]) == ("png",)
    assert figure_formats_option(["pdf,svg"]) == ("pdf", "svg")
    assert figure_formats_option(["svg", "PDF", "svg,png"]) == ("svg", "pdf", "png")
    with pytest.raises(UsageError, match="--format: must be png, pdf or svg .*got 'jpeg'"):
        figure_formats_option(["pdf,jpeg"])


def test_compare_writes_each_figure_in_each_format_given(tmp_path, capsys):
    out = tmp_path / "cmp"
    with pytest.raises(SystemExit) as exc:
        main(["compare", "mic", "oic", "--scenario", "impact", "--set", "simulation.duration=0.3", "--out", str(out), "-q",
              "--format", "pdf,svg", "--jobs", "1"])
    assert exc.value.code in (0, None), capsys.readouterr().err
    figures = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".pdf", ".svg"))
    assert figures == ["impact_mic_vs_oic.pdf", "impact_mic_vs_oic.svg", "mic_vs_oic_overview.pdf", "mic_vs_oic_overview.svg"]
    assert all(_valid(out / name) for name in figures)
    listed = json.loads((out / "mic_vs_oic.json").read_text())["files"]
    assert set(figures) <= set(listed)  # (the comparison's document lists them with their digests)


def test_a_bad_format_is_exit_2_before_any_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "mic", "--scenario", "impact", "--out", str(tmp_path / "x"), "--format", "tiff"])
    assert exc.value.code == 2
    assert "--format: must be png, pdf or svg" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_two_key_stability_sweep_draws_its_map_in_each_format_and_drops_the_others(tmp_path, capsys):
    args = ["stability", "--model", "two-mass", "--sweep", "M_d=1:2:3", "--sweep", "K_p=50:150:3", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code in (0, None)
    assert _valid(tmp_path / "map.png")
    with pytest.raises(SystemExit) as exc:
        main(args + ["--format", "svg", "--format", "pdf"])
    assert exc.value.code in (0, None), capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.glob("map.*")) == ["map.pdf", "map.svg"]  # (the earlier png is not this sweep's)
    assert _valid(tmp_path / "map.svg") and _valid(tmp_path / "map.pdf")
