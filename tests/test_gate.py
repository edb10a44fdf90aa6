"""micbench check: the regression gate against a baseline, and micbench report's tables."""

import copy
import dataclasses
import json

import pytest

from micbench.errors import ScenarioError
from micbench.studies.compare import compare
from micbench.studies.gate import baseline_from, check_against, load_baseline, write_baseline

pytestmark = pytest.mark.cli

SHORT = ["simulation.duration=0.3"]


@pytest.fixture(scope="module")
def result():
    return compare(["mic", "ic"], ["scenarios/impact.yaml", "scenarios/free_motion.yaml"], overrides=SHORT, jobs=1)


def test_a_rerun_moves_nothing(result):
    base = baseline_from(result)
    again = compare(["mic", "ic"], ["scenarios/impact.yaml", "scenarios/free_motion.yaml"], overrides=SHORT, jobs=2)
    gate = check_against(base, again)
    assert gate.rows == [] and gate.compared > 100
    assert "0 regression(s)" in gate.summary_line()


def test_moves_are_judged_by_limit_and_direction(result):
    base = baseline_from(result)
    run = "impact/mic"
    new = base["runs"][run]["rms_error_position"]
    worse, better, close = copy.deepcopy(base), copy.deepcopy(base), copy.deepcopy(base)
    worse["runs"][run]["rms_error_position"] = new * 0.99      # the fresh run is 1 % worse than this baseline
    better["runs"][run]["rms_error_position"] = new * 1.01     # ... 1 % better
    close["runs"][run]["rms_error_position"] = new * (1 + 1e-8)  # within the default 1e-6 relative
    assert [r[-1] for r in check_against(worse, result).rows] == ["regression: beyond limit"]
    assert [r[-1] for r in check_against(better, result).rows] == ["improved: take it with --update"]
    assert [r[-1] for r in check_against(close, result).rows] == ["within limit"]
    # a per-metric tolerance (prefix match) lets the 1 % move pass
    worse["tolerances"]["per_metric"] = {"rms_error_*": {"rel": 0.02}}
    assert [r[-1] for r in check_against(worse, result).rows] == ["within limit"]


def test_status_and_missing_metrics_are_regressions(result):
    base = baseline_from(result)
    base["runs"]["free_motion/ic"]["status"] = "diverged"
    base["runs"]["impact/mic"]["a_metric_that_went_away"] = 1.0
    verdicts = sorted(r[-1] for r in check_against(base, result).rows)
    assert verdicts == ["regression: changed", "regression: metric missing"]


def test_a_baseline_run_no_longer_produced_is_a_regression(result):
    """A scenario or a controller of the baseline that the fresh comparison lacks fails the check (it used to pass)."""
    base = baseline_from(result)
    base["runs"]["gone_scenario/mic"] = {"status": "ok", "rms_error_position": 0.1}  # a scenario file since removed
    base["runs"]["impact/gone_controller"] = {"status": "diverged"}                  # a controller no longer run
    gate = check_against(base, result)
    assert [(r[0], r[1], r[2], r[-1]) for r in gate.rows] == [("gone_scenario/mic", "(run)", "ok", "regression: run missing"),
                                                              ("impact/gone_controller", "(run)", "diverged", "regression: run missing")]
    assert len(gate.regressions) == 2 and "2 regression(s)" in gate.summary_line()
    # every run of the fresh comparison missing: each baseline run is a regression, none passes for want of a comparison
    empty = dataclasses.replace(result, runs=())
    assert {r[0] for r in check_against(baseline_from(result), empty).regressions} == set(baseline_from(result)["runs"])
    # --quick expects the baseline's quick scenarios only: a removed quick scenario still counts, the others do not
    base["quick"] = ["impact", "gone_scenario"]
    assert [r[0] for r in check_against(base, result, quick=True).regressions] == ["gone_scenario/mic", "impact/gone_controller"]
    base["quick"] = ["impact"]
    assert [r[0] for r in check_against(base, result, quick=True).regressions] == ["impact/gone_controller"]


def test_baseline_file_round_trip_and_errors(result, tmp_path):
    path = tmp_path / "baseline.json"
    write_baseline(baseline_from(result), path)
    assert check_against(load_baseline(path), result).rows == []
    with pytest.raises(ScenarioError, match="no such baseline"):
        load_baseline(tmp_path / "none.json")
    bad = json.loads(path.read_text())
    bad["tolerances"]["per_metric"] = {"x": {"rel": -1}}
    path.write_text(json.dumps(bad))
    with pytest.raises(ScenarioError, match="tolerances.x"):
        load_baseline(path)


def test_check_command_gates_and_updates(tmp_path, capsys):
    from micbench.cli import main

    path = tmp_path / "baseline.json"
    with pytest.raises(SystemExit) as exc:
        main(["check", str(path), "--update", "--quick", "--set", "simulation.duration=0.2", "-j", "2"])
    assert exc.value.code == 0
    data = json.loads(path.read_text())
    assert data["overrides"] == ["simulation.duration=0.2"] and len(data["runs"]) == 9
    with pytest.raises(SystemExit) as exc:
        main(["check", str(path), "--quick", "-j", "2", "--out", str(tmp_path / "moved.md")])
    assert exc.value.code == 0
    assert "0 regression(s)" in (tmp_path / "moved.md").read_text()
    data["runs"]["impact/mic"]["final_error_x"] += 0.01
    path.write_text(json.dumps(data))
    with pytest.raises(SystemExit) as exc:
        main(["check", str(path), "--quick", "-j", "2"])
    assert exc.value.code == 1
    assert "final_error_x" in capsys.readouterr().out
    # a quick check expects the quick scenarios' runs only; a run the check no longer produces fails it
    data["runs"]["impact/mic"]["final_error_x"] -= 0.01
    data["runs"]["impact/retired_law"] = {"status": "ok"}
    data["runs"]["sensor_noise/mic"] = {"status": "ok"}  # not a quick scenario: not expected by --quick
    path.write_text(json.dumps(data))
    with pytest.raises(SystemExit) as exc:
        main(["check", str(path), "--quick", "-j", "2"])
    out = capsys.readouterr().out
    assert exc.value.code == 1 and "| impact/retired_law | (run) | ok | - | - | - | regression: run missing |" in out
    assert "sensor_noise/mic" not in out and "1 regression(s)" in out


def test_report_tables_are_deterministic(result, tmp_path):
    from micbench.output.tables import write_report
    from micbench.scenario.loading import load_scenario
    from micbench.sim.loop import simulate

    impact = simulate(load_scenario("scenarios/impact.yaml", ["simulation.duration=1.5"]))
    again = compare(["mic", "ic"], ["scenarios/impact.yaml", "scenarios/free_motion.yaml"], overrides=SHORT, jobs=2)
    first = write_report(result, impact, tmp_path / "a")
    second = write_report(again, impact, tmp_path / "b")
    assert [p.name for p in first] == ["summary.md", "summary.csv", "stability.md", "reproduction.md"]
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes(), a.name
    text = (tmp_path / "a" / "stability.md").read_text()
    assert "| impact | stable (0.99" in text and "two-mass" in text
