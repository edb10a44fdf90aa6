"""micbench compare: the side-by-side table, its files, failures as rows, determinism.

Short runs (1-2 s simulated) keep this module well under a minute. The
plug-in controllers below are referred to as ``tests.test_compare:Class``,
importable from the repository root, which is how the worker processes
find them.
"""

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from micbench.analysis.metrics import METRICS, TIMING_METRICS
from micbench.cli import main
from micbench.controllers import register, unregister
from micbench.controllers.base import Controller
from micbench.errors import RegistrationError, ScenarioError
from micbench.studies.compare import BETTER, TIE_TOLERANCE, ComparisonResult, RunRecord, _lookup, _unit_table, better_direction, compare, safe_name

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
IMPACT = "scenarios/impact.yaml"
SHORT = ["simulation.duration=1.5"]
DAMPER = "tests.test_compare:Damper"
DIVERGE = ["impedance.M_d=[0.2,0.2,0.2]", "simulation.duration=2"] + [
    f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]


class Damper(Controller):
    """A throwaway plug-in: joint damping only (the object stays where it is)."""

    name = "compare_test_damper"
    summary = "joint damping, no task"

    @dataclass(frozen=True)
    class Gains:
        damping: float = 5.0

    def step(self, t, m, state):
        return -self.gains.damping * self.actuated(m.v), state, {"contact_force_estimate": np.zeros(3)}


class Crasher(Damper):
    """A plug-in with a bug: an exception the simulator does not expect."""

    name = "compare_test_crasher"

    def step(self, t, m, state):
        if t >= 0.05:
            raise RuntimeError(f"boom at t = {t:.2f}")
        return super().step(t, m, state)


class Exiter(Damper):
    """A plug-in that kills its process (as a crash in compiled code would)."""

    name = "compare_test_exiter"

    def step(self, t, m, state):
        if t >= 0.05:
            os._exit(3)
        return super().step(t, m, state)


class Registered(Damper):
    """Registered by name (``register`` renames it) during one test only."""

    name = "compare_test_not_yet_registered"

    def step(self, t, m, state):
        if self.name != "compare_test_registered":  # a worker must register it under the same name
            raise RuntimeError(f"running as {self.name!r}")
        return super().step(t, m, state)


@pytest.fixture(autouse=True)
def _repo_importable(monkeypatch):
    """The plug-ins import as tests.test_compare from the repository root, here and in the workers."""
    monkeypatch.chdir(REPO)
    monkeypatch.syspath_prepend(str(REPO))


def _micbench(*args):
    env = dict(os.environ, COLUMNS="220")
    return subprocess.run([sys.executable, "-c", "from micbench.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=300, cwd=REPO, env=env)


def _cli_compare(out, *extra):
    return _micbench("compare", "mic", DAMPER, "--scenario", IMPACT, "--set", SHORT[0], "--jobs", "2", "--out", str(out), "--full",
                     *extra)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "a"
    p = _cli_compare(out)
    assert p.returncode == 0, p.stderr
    return SimpleNamespace(out=out, proc=p, stem="mic_vs_tests.test_compare_Damper")


def test_cli_writes_every_file(cli_run):
    out, stem = cli_run.out, cli_run.stem
    names = sorted(p.name for p in out.iterdir() if p.name != "runs")
    assert names == sorted([f"{stem}.csv", f"{stem}.md", f"{stem}.json", f"impact_{stem}.png", f"{stem}_overview.png"])
    saved = sorted(p.name for p in (out / "runs" / stem).iterdir())  # each run, saved as it finished, per comparison
    assert len(saved) == 2 and all(json.loads((out / "runs" / stem / n).read_text())["status"] == "ok" for n in saved)
    assert not any(":" in n for n in names)
    for n in names:
        assert (out / n).stat().st_size > 0, n
    csv = pd.read_csv(out / f"{stem}.csv", keep_default_na=False)
    assert list(csv.columns) == ["scenario", "metric", "unit", "mic", DAMPER, "better"]
    assert set(csv["scenario"]) == {"impact"}
    assert not set(TIMING_METRICS) & set(csv["metric"])  # machine-dependent: JSON only
    assert "settling_time_position" in set(csv["metric"])
    doc = json.loads((out / f"{stem}.json").read_text())
    assert [r["controller"] for r in doc["runs"]] == ["mic", DAMPER]
    for r in doc["runs"]:
        assert r["status"] == "ok" and r["message"] == ""
        assert {"wall_time", "real_time_factor", "rms_error_position", "saturation_intervals_tau_1_1"} <= set(r["metrics"])
    md = (out / f"{stem}.md").read_text()
    assert "## impact" in md and "| `rms_error_position`" in md and "**Verdict**" in md
    assert "impact -- mic vs tests.test_compare:Damper" in cli_run.proc.stdout  # --full: every scenario's table
    assert "verdict (impact): tracks best:" in cli_run.proc.stdout
    assert "Across 1 scenario, the better value of each headline metric" in cli_run.proc.stdout  # then the overview
    assert "## Overview" in md and doc["overview"]["scenarios"][0]["scenario"] == "impact"


def test_compare_prints_the_overview_and_full_adds_every_table(tmp_path):
    p = _micbench("compare", "mic", "oic", "--scenario", IMPACT, "--set", "simulation.duration=0.3", "--jobs", "1", "--no-plot",
                  "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "Across 1 scenario, the better value of each headline metric" in p.stdout
    assert "tracking error" in p.stdout and "rms_error_position" in p.stdout
    assert "verdict (impact)" not in p.stdout and "saturation_fraction" not in p.stdout  # the per-scenario tables: --full
    assert "--full" in _micbench("compare", "--help").stdout


def _check_marks(df, controllers):
    """Every marked row holds the best value of the ok runs; unmarked directions are unmarked."""
    checked = 0
    for _, row in df.iterrows():
        m, better = row["metric"], row["better"]
        if m.startswith("verdict: ") or m in ("status", "message", "stable"):
            continue
        direction = better_direction(m)
        vals = {c: float(row[c]) for c in controllers if row[c] not in ("", None) and row[c] == row[c]}
        if direction is None or not vals:  # (no direction, or a metric no run of the scenario has: base motion on a fixed base)
            assert better == "", m
            continue
        key = {"lower": lambda x: x, "higher": lambda x: -x, "closer_to_zero": abs}[direction]
        best = min(vals.values(), key=key)
        tied = {c for c, v in vals.items() if key(v) - key(best) <= TIE_TOLERANCE * max(abs(v), abs(best))}
        if not better:
            assert tied == set(vals), m  # unmarked: they all tie
            continue
        assert set(better.split(";")) == tied, m
        checked += 1
    return checked


def test_table_marks_the_better_value(cli_run):
    out, stem = cli_run.out, cli_run.stem
    df = pd.read_csv(out / f"{stem}.csv", keep_default_na=False, dtype=str)
    assert _check_marks(df, ["mic", DAMPER]) >= 5
    row = df.set_index("metric").loc["impedance_residual_rms_object"]
    assert row["better"] == "mic" and float(row["mic"]) < float(row[DAMPER])  # the damper does not track the impedance
    for m in ("first_contact_time", "final_contact_force_x", "final_contact_force_y"):
        assert df.set_index("metric").loc[m, "better"] == ""
    # the terminal table and the Markdown mark the same cell
    line = next(ln for ln in cli_run.proc.stdout.splitlines() if "impedance_residual_rms_object" in ln)
    cells = [c.strip() for c in line.split("│")]
    assert cells[3].endswith(" *") and not cells[4].endswith("*"), line
    md_line = next(ln for ln in (out / f"{stem}.md").read_text().splitlines() if ln.startswith("| `impedance_residual_rms_object`"))
    md_cells = [c.strip() for c in md_line.strip("|").split("|")]
    assert md_cells[2].startswith("**") and not md_cells[3].startswith("**"), md_line
    # the verdict follows from the metrics
    v = df.set_index("metric")
    rms = {c: float(v.loc["rms_error_position", c]) for c in ("mic", DAMPER)}
    assert v.loc["verdict: tracks best", "better"] == min(rms, key=rms.get)
    assert v.loc["verdict: closest to target impedance", "better"] == "mic"


def test_same_inputs_same_tables(cli_run, tmp_path):
    p = _cli_compare(tmp_path / "b")
    assert p.returncode == 0, p.stderr
    for ext in ("csv", "md"):
        a = (cli_run.out / f"{cli_run.stem}.{ext}").read_bytes()
        b = (tmp_path / "b" / f"{cli_run.stem}.{ext}").read_bytes()
        assert a == b, ext


def _physics(result):
    doc = json.loads(result.to_json())
    return [(r["controller"], r["status"], {k: v for k, v in r["metrics"].items() if k not in TIMING_METRICS})
            for r in doc["runs"]]


def test_one_job_and_two_jobs_give_the_same_numbers():
    args = (["mic", DAMPER], [IMPACT]), dict(overrides=["simulation.duration=1.0"])
    serial = compare(*args[0], jobs=1, **args[1])
    parallel = compare(*args[0], jobs=2, **args[1])
    assert serial.jobs == 1 and parallel.jobs == 2
    assert serial.to_csv() == parallel.to_csv()
    assert serial.to_markdown() == parallel.to_markdown()
    assert _physics(serial) == _physics(parallel)
    for a, b in zip(serial.runs, parallel.runs):
        for k in a.signals:
            assert np.array_equal(a.signals[k], b.signals[k]), k


def test_a_diverging_run_is_a_row(tmp_path):
    seen = []
    res = compare(["mic", DAMPER], [IMPACT], overrides=DIVERGE, jobs=2, progress=lambda r, d, n: seen.append((d, n)))
    assert seen == [(1, 2), (2, 2)]
    mic = res.run("impact", "mic")
    assert mic.status == "diverged" and mic.message.startswith("diverged at t = ")
    assert res.run("impact", DAMPER).status == "ok"
    v = res.verdict("impact")
    assert v["unstable"] == ["mic"] and v["tracks_best"] == [DAMPER] and v["failed"] == []
    df = res.to_pandas().set_index("metric")
    assert df.loc["status", "mic"] == "diverged"
    assert df.loc["message", "mic"].startswith("diverged at t = ") and df.loc["message", DAMPER] == ""
    assert df.loc["verdict: unstable", "mic"] == "yes"
    assert not any("mic" in b.split(";") for b in df["better"])  # a diverged run is never the better one
    written = res.write(tmp_path)
    assert [p.suffix for p in written] == [".png", ".png", ".csv", ".md", ".json"]  # the overview, the scenario's overlay
    assert "diverged at t = " in (tmp_path / "mic_vs_tests.test_compare_Damper.md").read_text()


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_unexpected_exception_is_a_failed_run(jobs):
    res = compare(["tests.test_compare:Crasher", "mic"], [IMPACT], overrides=["simulation.duration=0.2"], jobs=jobs)
    bad = res.run("impact", "tests.test_compare:Crasher")
    assert bad.status == "failed"
    assert "RuntimeError" in bad.message and "boom at t = 0.05" in bad.message
    assert "Traceback" in bad.traceback
    assert res.run("impact", "mic").status == "ok"
    assert res.verdict("impact")["failed"] == ["tests.test_compare:Crasher"]
    doc = json.loads(res.to_json())
    assert doc["runs"][0]["status"] == "failed" and "traceback" in doc["runs"][0]
    assert "failed" in res.to_csv()


def test_a_dying_worker_fails_only_its_own_run():
    res = compare(["tests.test_compare:Exiter", "mic", DAMPER], [IMPACT], overrides=["simulation.duration=0.3"], jobs=2)
    assert [r.status for r in res.runs] == ["failed", "ok", "ok"]
    assert "worker process died" in res.runs[0].message


def _exit_code(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    return exc.value.code, capsys.readouterr().err


def test_unknown_controller_exits_2_before_any_run(tmp_path, capsys):
    code, err = _exit_code(["compare", "mic", "nope", "--scenario", IMPACT, "--out", str(tmp_path / "x")], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "unknown controller 'nope'" in lines[0] and "mic" in lines[0]
    assert not (tmp_path / "x").exists()


def test_bad_scenario_exits_2_before_any_run(tmp_path, capsys):
    out = str(tmp_path / "x")
    code, err = _exit_code(["compare", "mic", "--scenario", IMPACT, "--set", "object.mass=-3", "--out", out], capsys)
    assert code == 2 and "object.mass" in err and len(err.strip().splitlines()) == 1
    code, err = _exit_code(["compare", "mic", "--scenario", "no/such.yaml", "--out", out], capsys)
    assert code == 2 and "no/such.yaml: file not found" in err
    code, err = _exit_code(["compare", "mic", "--scenario", IMPACT, "--set", "controllers.mic.W=[1,1,1]", "--out", out], capsys)
    assert code == 2 and "controllers.mic.W" in err
    assert not (tmp_path / "x").exists()


def test_input_errors_from_the_library():
    with pytest.raises(RegistrationError, match="named twice"):
        compare(["mic", "mic"], [IMPACT])
    with pytest.raises(RegistrationError, match="cannot load"):
        compare(["mic", "no_such_module:Thing"], [IMPACT])
    with pytest.raises(ScenarioError, match="no \\*.yaml"):
        compare(["mic"], scenario_dir="tests")

    @register("compare_test_local")
    class Local(Damper):
        pass

    try:  # a class defined inside a function cannot reach a worker process
        with pytest.raises(RegistrationError, match="cannot be imported by worker processes"):
            compare(["mic", "compare_test_local"], [IMPACT], jobs=2)
    finally:
        unregister("compare_test_local")


def test_a_registered_plugin_reaches_the_workers():
    register("compare_test_registered")(Registered)
    try:
        res = compare(["compare_test_registered", "mic"], [IMPACT], overrides=["simulation.duration=0.3"], jobs=2)
    finally:
        unregister("compare_test_registered")
    assert [r.status for r in res.runs] == ["ok", "ok"], [r.message for r in res.runs]


def test_safe_names():
    assert safe_name("my_pkg.mod:MyController") == "my_pkg.mod_MyController"
    for name in ("../etc/x", "a b/c:d", ".hidden", "ü"):
        s = safe_name(name)
        assert "/" not in s and ":" not in s and " " not in s and not s.startswith(".") and s


def test_every_metric_has_a_better_direction(cli_run):
    """A new metric must say which way is better (or that none is) in compare.BETTER."""
    documented = set(_unit_table())  # every documented name, "<arm>" placeholders included
    doc = json.loads((cli_run.out / f"{cli_run.stem}.json").read_text())
    measured = {k for r in doc["runs"] for k, v in r["metrics"].items() if not isinstance(v, list)}
    for n in documented | measured:
        if not n.startswith("saturation_intervals"):
            assert _lookup(BETTER, n)[1], f"{n}: add it to micbench.compare.BETTER"


def _fake_result(t, e):
    return SimpleNamespace(signals={"t": t, "err_x": e, "err_y": np.zeros_like(e), "err_theta": np.zeros_like(e)})


def _settling(t, e):
    fn = next(m.fn for m in METRICS if m.name == "settling_time_position")
    return fn(_fake_result(np.asarray(t, float), np.asarray(e, float)))["settling_time_position"]


def test_settling_time_position():
    t = np.round(np.arange(0, 10.0005, 0.001), 3)
    e = 0.4 * np.exp(-t) + 0.1
    # |e - e(end)| = 0.4 (exp(-t) - exp(-10)) > 2 % of 0.4 (1 - exp(-10))  <=>  t < t_s
    t_s = -np.log(0.02 * (1 - np.exp(-10)) + np.exp(-10))
    assert _settling(t, e) == pytest.approx(t_s, abs=1e-3)
    assert _settling(t, -e) == _settling(t, e)  # |(e_x, e_y)|: the sign does not matter
    assert _settling(t, np.full_like(t, 0.3)) == 0.0  # never leaves the band: settled at the first sample
    assert _settling([0.0], [0.1]) is None
    e2 = e.copy()
    e2[8000] += 0.2  # a late kick: settled only after it
    assert _settling(t, e2) == 8.0


def _record(controller, status, **metrics):
    return RunRecord(scenario="s", scenario_file="s.yaml", controller=controller, status=status,
                     message="" if status == "ok" else f"{status} at t = 1.000 s", metrics={"status": status, **metrics})


def test_better_rules():
    runs = (_record("a", "ok", rms_error_position=0.2, final_error_x=-0.1, peak_contact_force=5.0, control_effort=1.0,
                    first_contact_time=1.0, settling_time_position=None),
            _record("b", "ok", rms_error_position=0.3, final_error_x=0.05, peak_contact_force=5.0, control_effort=1.0,
                    first_contact_time=0.5, settling_time_position=2.0),
            _record("c", "diverged", rms_error_position=0.01, final_error_x=0.0, peak_contact_force=1.0, control_effort=2.0,
                    first_contact_time=0.1, settling_time_position=0.1))
    res = ComparisonResult(controllers=("a", "b", "c"), scenarios=("s",), scenario_files=("s.yaml",), overrides=(), runs=runs)
    assert res.better("s", "rms_error_position") == ("a",)  # c diverged: not a candidate
    assert res.better("s", "final_error_x") == ("b",)  # signed error: closer to zero
    assert res.better("s", "peak_contact_force") == ()  # a tie among the ok runs: nothing is better
    assert res.better("s", "first_contact_time") == ()  # no better direction
    assert res.better("s", "settling_time_position") == ()  # one candidate only
    assert res.better("s", "control_effort") == ()  # a and b tie; c diverged
    v = res.verdict("s")
    assert v["tracks_best"] == ["a"] and v["settles_fastest"] == ["b"] and v["unstable"] == ["c"] and v["failed"] == []
    assert v["closest_to_target_impedance"] == []  # no run has the metric
    runs2 = (_record("a", "ok", rms_error_position=0.20000, control_effort=1.0),
             _record("b", "ok", rms_error_position=0.20010, control_effort=1.0005),  # within 0.1 %: a tie
             _record("c", "ok", rms_error_position=0.25, control_effort=1.01))
    res2 = ComparisonResult(controllers=("a", "b", "c"), scenarios=("s",), scenario_files=("s.yaml",), overrides=(), runs=runs2)
    assert res2.better("s", "rms_error_position") == ("a", "b") and res2.better("s", "control_effort") == ("a", "b")
    assert res2.verdict("s")["tracks_best"] == ["a", "b"]
    text = res.verdict_text("s")
    assert "tracks best: a (rms_error_position = 0.2 m)" in text and "unstable: c" in text and "failed: none" in text


# -- the overview ------------------------------------------------------------------------------------------------------
def _synthetic(values, statuses=None, stable=None):
    """A comparison built from given headline values: ``values[scenario][controller] = (tracking, peak_theta, residual,
    contact, effort)``; the other metrics of a run are absent."""
    from micbench.studies.compare import HEADLINE

    scenarios = list(values)
    controllers = list(next(iter(values.values())))
    runs = []
    for s in scenarios:
        for c in controllers:
            status = (statuses or {}).get((s, c), "ok")
            metrics = {"status": status, "stable": (stable or {}).get((s, c), "stable" if status == "ok" else status)}
            metrics.update({m: v for (_, m), v in zip(HEADLINE, values[s][c])})
            metrics["a_metric_with_a_rather_long_name_for_narrow_terminals"] = 1.0
            runs.append(RunRecord(scenario=s, scenario_file=f"{s}.yaml", controller=c, status=status,
                                  message="" if status == "ok" else f"{status} at t = 1.000 s (a reason)", metrics=metrics))
    return ComparisonResult(controllers=tuple(controllers), scenarios=tuple(scenarios),
                            scenario_files=tuple(f"{s}.yaml" for s in scenarios), overrides=(), runs=tuple(runs))


def test_the_overview_holds_the_tables_values_their_ratios_and_winners():
    from micbench.studies.compare import HEADLINE
    from micbench.studies.gate import baseline_from

    res = _synthetic({"impact": {"mic": (0.1, 0.02, 30.0, 4.0, 2000.0), "oic": (0.2, 0.01, 60.0, None, 2000.0)},
                      "free_motion": {"mic": (0.3, 0.5, 10.0, None, 100.0), "oic": (0.15, 0.5, 5.0, None, 0.0)}})
    view = res.overview()
    table = res.to_pandas()
    baseline = baseline_from(res)["runs"]
    assert [e["scenario"] for e in view] == ["impact", "free_motion"]
    for entry in view:
        s = entry["scenario"]
        for _, m in HEADLINE:
            cell = entry["metrics"][m]
            row = table[(table["scenario"] == s) & (table["metric"] == m)]
            for c in res.controllers:
                # the overview's numbers are the per-scenario table's and the baseline's (micbench check reads the same)
                assert cell["values"][c] == row[c].iloc[0] or (cell["values"][c] is None and row[c].iloc[0] is None)
                assert cell["values"][c] == baseline[f"{s}/{c}"].get(m)
            assert cell["winners"] == list(res.better(s, m)) == [w for w in row["better"].iloc[0].split(";") if w]
            base = cell["values"]["mic"]
            for c in res.controllers:
                v = cell["values"][c]
                expected = None if v is None or base is None or base == 0 else v / base
                assert cell["ratios"][c] == expected
    impact = view[0]["metrics"]
    assert impact["rms_error_position"]["winners"] == ["mic"] and impact["rms_error_position"]["ratios"]["oic"] == 2.0
    assert impact["peak_error_theta"]["winners"] == ["oic"]
    assert impact["control_effort"]["winners"] == []  # a tie: no winner
    assert impact["contact_force_error_rms"]["ratios"]["oic"] is None  # oic has no value
    assert view[1]["metrics"]["control_effort"]["winners"] == ["oic"]
    assert view[1]["metrics"]["control_effort"]["ratios"]["oic"] == 0.0
    doc = json.loads(res.to_json())
    assert doc["overview"]["scenarios"][0]["metrics"]["rms_error_position"]["ratios"] == {"mic": 1.0, "oic": 2.0}
    assert doc["overview"]["verdict"]["wins"]["rms_error_position"] == {"mic": 1, "oic": 1}
    md = res.to_markdown()
    assert md.index("## Overview") < md.index("## Per scenario") < md.index("## impact")
    assert "| impact | ok / ok | stable / stable | 0.1 | 0.2 (2x) | `mic` |" in md


def test_the_verdict_counts_wins_and_names_failures_and_instability():
    res = _synthetic({"a": {"mic": (1.0, 1.0, 1.0, 1.0, 1.0), "oic": (2.0, 2.0, 2.0, 2.0, 2.0), "ic": (3.0, 0.5, 3.0, 3.0, 3.0)},
                      "b": {"mic": (1.0, 1.0, 1.0, 1.0, 1.0), "oic": (0.5, 2.0, 2.0, 2.0, 2.0), "ic": (3.0, 3.0, 3.0, 3.0, 3.0)},
                      "c": {"mic": (1.0, 1.0, 1.0, 1.0, 1.0), "oic": (2.0, 2.0, 2.0, 2.0, 2.0), "ic": (3.0, 3.0, 3.0, 3.0, 3.0)}},
                     statuses={("c", "oic"): "diverged", ("c", "ic"): "failed"}, stable={("b", "ic"): "unstable"})
    v = res.overview_verdict()
    assert v["wins"]["rms_error_position"] == {"mic": 1, "oic": 1, "ic": 0}
    assert v["wins"]["peak_error_theta"] == {"mic": 1, "oic": 0, "ic": 1}
    assert v["decided"]["rms_error_position"] == 2  # on c only mic is ok: no competition, no winner
    assert v["failed"] == {"mic": [], "oic": [], "ic": ["c"]}
    assert v["unstable"] == {"mic": [], "oic": ["c"], "ic": ["b"]}
    text = res.overview_text()
    assert "tracking error (rms_error_position): wins mic 1, oic 1, ic 0 (1 without a winner)" in text
    assert "Failed: ic on c." in text and "oic on c; ic on b." in text


@pytest.mark.parametrize("width", [60, 80, 200])
def test_the_terminal_tables_never_break_a_name(width):
    import io

    from rich.console import Console

    from micbench.studies.compare import HEADLINE

    res = _synthetic({"a_scenario_with_a_long_name": {"mic": (0.123456, 1.0, 12345.6, 0.5, 2e5),
                                                      "oic": (0.2, 0.5, 2.0, 1.0, 1e5), "ic": (0.3, 0.7, 3.0, 2.0, 3e5)},
                      "impact": {"mic": (1.0, 1.0, 1.0, None, 1.0), "oic": (2.0, 2.0, 2.0, None, 2.0), "ic": (3.0, 3.0, 3.0, None, 3.0)}})
    buf = io.StringIO()
    console = Console(width=width, file=buf, color_system=None)
    for item in res.rich_tables(width=width) + res.rich_overview(width=width):
        console.print(item)
    text = buf.getvalue()
    assert max(len(line) for line in text.splitlines()) <= width
    names = {m for s in res.scenarios for m in res.metric_names(s)} | {m for _, m in HEADLINE} | set(res.scenarios)
    for name in names:
        assert name in text, name  # (a name broken across lines would not be found whole)
    assert "…" not in text  # nothing shortened


def test_the_overview_is_one_wide_table_where_it_fits():
    from rich.table import Table

    res = _synthetic({"impact": {"mic": (1.0, 1.0, 1.0, 1.0, 1.0), "oic": (2.0, 2.0, 2.0, 2.0, 2.0)}})
    wide = res.rich_overview(width=10_000)
    assert isinstance(wide[0], Table) and len(wide) == 2 and len(wide[0].columns) == 2 + 5 * 2
    narrow = res.rich_overview(width=80)
    assert len(narrow) == 1 + 5 + 1  # status and stability, one table per headline metric, the verdict


# -- seeds and confidence ----------------------------------------------------------------------------------------------
def _seeded(spread, gap, n=5):
    """Two controllers on one noisy scenario over ``n`` seeds: ``b``'s tracking error is ``a``'s plus ``gap``, each seed
    off the mean by up to ``spread``."""
    from micbench.studies.compare import derived_seeds

    offsets = np.linspace(-spread, spread, n)
    runs = []
    for c, base in (("a", 1.0), ("b", 1.0 + gap)):
        seed_runs = tuple((seed, "ok", "", {"status": "ok", "rms_error_position": base + off, "control_effort": 5.0})
                          for seed, off in zip(derived_seeds(7, n), offsets[::-1] if c == "b" else offsets))
        runs.append(RunRecord(scenario="noisy", scenario_file="noisy.yaml", controller=c, status="ok", message="",
                              metrics=dict(seed_runs[0][3]), seed_runs=seed_runs))
    return ComparisonResult(controllers=("a", "b"), scenarios=("noisy",), scenario_files=("noisy.yaml",), overrides=(), runs=tuple(runs))


def test_a_difference_inside_the_spread_across_seeds_is_no_difference():
    res = _seeded(spread=0.2, gap=0.05)
    assert res.n_seeds("noisy") == 5
    assert res.better("noisy", "rms_error_position") == ()
    assert res.no_difference("noisy", "rms_error_position") == "no difference at 5 seeds"
    row = res.to_pandas().set_index("metric").loc["rms_error_position"]
    assert row["better"] == "no difference at 5 seeds" and row["a"] == pytest.approx(1.0) and row["b"] == pytest.approx(1.05)
    lo = res.to_pandas().set_index("metric").loc["rms_error_position (95% CI low)"]
    mean, low, high = res.interval("noisy", "a", "rms_error_position")
    assert lo["a"] == low < mean < high
    # Student's t over the five values, by hand
    vals = np.linspace(-0.2, 0.2, 5) + 1.0
    half = 2.7764451051977987 * np.std(vals, ddof=1) / np.sqrt(5)  # t(0.975, 4)
    assert (low, high) == pytest.approx((1.0 - half, 1.0 + half))
    assert res.overview()[0]["metrics"]["rms_error_position"]["no_difference"] == "no difference at 5 seeds"
    assert "no difference at 5 seeds" in res.overview_markdown()
    assert "| `rms_error_position` (no difference at 5 seeds) |" in res.to_markdown()  # the per-scenario table says so too


def test_a_difference_beyond_the_spread_across_seeds_is_a_win():
    res = _seeded(spread=0.02, gap=0.5)
    assert res.better("noisy", "rms_error_position") == ("a",)
    assert res.no_difference("noisy", "rms_error_position") == ""
    assert res.verdict("noisy")["tracks_best"] == ["a"]
    assert res.better("noisy", "control_effort") == ()  # equal on every seed: intervals touch, no win


def test_a_noisy_scenario_runs_several_seeds_and_a_noiseless_one_runs_once():
    from micbench.studies.compare import derived_seeds

    args = (["mic", "oic"], ["scenarios/sensor_noise.yaml", IMPACT])
    kw = dict(overrides=["simulation.duration=0.3"], seeds=3)
    one, two = compare(*args, jobs=1, **kw), compare(*args, jobs=2, **kw)
    assert one.to_csv() == two.to_csv() and one.to_markdown() == two.to_markdown()  # whatever --jobs
    assert one.n_seeds("sensor_noise") == 3 and one.n_seeds("impact") == 1
    mic = one.run("sensor_noise", "mic")
    assert [seed for seed, *_ in mic.seed_runs] == derived_seeds(0, 3) and derived_seeds(0, 3)[0] == 0
    assert len({m["rms_error_position"] for _, _, _, m in mic.seed_runs}) == 3  # the seeds draw different noise
    single = compare(*args, jobs=1, overrides=["simulation.duration=0.3"])  # the scenario's own seed: the first seed's run
    physics = [{k: v for k, v in m.items() if k not in TIMING_METRICS} for m in (single.run("sensor_noise", "mic").metrics, mic.metrics)]
    assert physics[0] == physics[1]
    assert single.n_seeds("sensor_noise") == 1 and "seeds" not in set(single.to_pandas()["metric"])


def test_a_scenario_sets_its_own_seed_count_and_the_command_line_overrides_it(tmp_path):
    res = compare(["mic", "oic"], ["scenarios/sensor_noise.yaml"], overrides=["simulation.duration=0.1", "seeds=2"], jobs=1)
    assert res.n_seeds("sensor_noise") == 2  # the scenario's `seeds`
    assert compare(["mic"], ["scenarios/sensor_noise.yaml"], overrides=["simulation.duration=0.1", "seeds=2"], jobs=1,
                   seeds=1).n_seeds("sensor_noise") == 1  # --seeds wins
    p = _micbench("compare", "mic", "oic", "--scenario", "scenarios/sensor_noise.yaml", "--set", "simulation.duration=0.1",
                  "--seeds", "2", "--jobs", "1", "--no-plot", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    csv = pd.read_csv(tmp_path / "mic_vs_oic.csv", keep_default_na=False, dtype=str).set_index("metric")
    assert csv.loc["seeds", "mic"] == "2" and "rms_error_position (95% CI low)" in csv.index
    bad = _micbench("compare", "mic", "--scenario", IMPACT, "--seeds", "0", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_real_controllers_over_seeds_tie_where_the_noise_hides_them_and_win_where_it_does_not():
    # MIC and OIC on the noisy scenario: their tracking differs by less than its spread across seeds (no difference),
    # their control effort by far more (OIC's lower); each verdict follows from the intervals themselves
    res = compare(["mic", "oic"], ["scenarios/sensor_noise.yaml"], overrides=["simulation.duration=2.0"], seeds=4, jobs=1)
    spans = {m: {c: res.interval("sensor_noise", c, m) for c in ("mic", "oic")} for m in ("rms_error_position", "control_effort")}
    (_, lo_m, hi_m), (_, lo_o, hi_o) = spans["rms_error_position"]["mic"], spans["rms_error_position"]["oic"]
    assert lo_m <= hi_o and lo_o <= hi_m  # overlapping intervals
    assert res.better("sensor_noise", "rms_error_position") == ()
    assert res.no_difference("sensor_noise", "rms_error_position") == "no difference at 4 seeds"
    (_, lo_m, hi_m), (_, lo_o, hi_o) = spans["control_effort"]["mic"], spans["control_effort"]["oic"]
    assert hi_o < lo_m  # separated: OIC's effort is lower on every reading of the noise
    assert res.better("sensor_noise", "control_effort") == ("oic",)
