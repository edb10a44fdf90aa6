"""The regression gate: a fresh comparison against a committed baseline, metric by metric.

A baseline (``results/baseline.json``) holds, for every (scenario,
controller) run, its status and every scalar metric (wall-time metrics
and the other metrics declared ``gated=False`` excluded: speed is the benchmark's business), plus the tolerances::

    {"tolerances": {"default": {"rel": 1e-6, "abs": 1e-9},
                    "per_metric": {"spectral_radius": {"rel": 1e-6, "abs": 1e-9}, ...}},
     "quick": ["impact", ...],            # the scenario set of ``--quick``
     "overrides": [],                     # --set overrides every run of the check uses
     "runs": {"impact/mic": {"status": "ok", "first_contact_time": 1.091, ...}, ...}}

A metric moved when |new - old| > abs + rel |old|. A move counts as a
regression unless the metric declares a better direction (:mod:`micbench.analysis.metrics`) and
moved that way, which is reported as an improvement to take into the baseline
with ``--update``. A changed status or verdict, or a metric that disappeared,
is a regression, and so is a run of the baseline that the fresh comparison no
longer produces. Per-metric tolerances are matched by exact name, else by the
longest ``prefix*`` key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from micbench import __version__
from micbench.analysis.metrics import better_direction, is_gated
from micbench.errors import ScenarioError
from micbench.output.files import atomic_write_text
from micbench.scenario.reading import read_text_file

__all__ = ["DEFAULT_TOLERANCE", "QUICK_SCENARIOS", "baseline_from", "load_baseline", "write_baseline", "check_against",
           "GateResult"]

DEFAULT_TOLERANCE = {"rel": 1e-6, "abs": 1e-9}

#: the scenario files of ``micbench check --quick`` (what ``.ci/run`` gates on)
QUICK_SCENARIOS = ("impact", "rigid_impact", "free_motion")


def _gated(metrics):
    out = {}
    for key, value in metrics.items():
        if not is_gated(key) or isinstance(value, (list, dict)):
            continue
        if isinstance(value, float):
            value = float(f"{value:.12g}") if math.isfinite(value) else None
        out[key] = value
    return out


def baseline_from(result, *, previous=None, overrides=()):
    """A baseline dict from a :class:`~micbench.compare.ComparisonResult`.

    ``previous`` (an older baseline) keeps its tolerances and quick set, and
    its runs that this result did not redo.
    """
    previous = previous or {}
    runs = dict(previous.get("runs", {}))
    for r in result.runs:
        runs[f"{r.scenario}/{r.controller}"] = {"status": r.status, **_gated(r.metrics)}
    return {
        "micbench": __version__,
        "about": "micbench check's baseline: regenerate with `micbench check --update`; tolerances are kept",
        "tolerances": previous.get("tolerances", {"default": dict(DEFAULT_TOLERANCE), "per_metric": {}}),
        "quick": previous.get("quick", list(QUICK_SCENARIOS)),
        "overrides": list(overrides),
        "controllers": list(dict.fromkeys(list(previous.get("controllers", [])) + list(result.controllers))),
        "runs": dict(sorted(runs.items())),
    }


def load_baseline(path):
    """Read a baseline file; a one-line :class:`~micbench.errors.ScenarioError` if it is missing or malformed."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError("no such baseline; create it with `micbench check --update`", source=str(path))
    text = read_text_file(path, what="baseline", max_bytes=100_000_000)  # (UTF-8 text, named errors)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"not valid JSON ({exc.msg} at line {exc.lineno})", source=str(path)) from None
    except RecursionError:
        raise ScenarioError("not a baseline: JSON nested too deeply", source=str(path)) from None
    if not isinstance(data, dict) or not isinstance(data.get("runs"), dict):
        raise ScenarioError("must be a JSON object with a 'runs' mapping", source=str(path), field="runs")
    tol = data.get("tolerances", {})
    for name, spec in [("default", tol.get("default", DEFAULT_TOLERANCE))] + list(tol.get("per_metric", {}).items()):
        if not (isinstance(spec, dict) and set(spec) <= {"rel", "abs"}
                and all(isinstance(v, (int, float)) and v >= 0 for v in spec.values())):
            raise ScenarioError("a tolerance is {\"rel\": number >= 0, \"abs\": number >= 0}", source=str(path),
                                field=f"tolerances.{name}")
    return data


def write_baseline(data, path):
    atomic_write_text(Path(path), json.dumps(data, indent=1, ensure_ascii=False) + "\n")


def _tolerance(baseline, metric):
    tol = baseline.get("tolerances", {})
    per = tol.get("per_metric", {})
    spec = per.get(metric)
    if spec is None:
        matches = [k for k in per if k.endswith("*") and metric.startswith(k[:-1])]
        spec = per[max(matches, key=len)] if matches else None
    spec = {**DEFAULT_TOLERANCE, **tol.get("default", {}), **(spec or {})}
    return spec["rel"], spec["abs"]


@dataclass
class GateResult:
    """What moved between a baseline and a fresh comparison.

    ``rows`` lists (run, metric, old, new, change, limit, verdict) for every
    metric that moved beyond its limit or changed at all; ``compared`` counts
    the metrics looked at.
    """

    rows: list = field(default_factory=list)
    compared: int = 0

    @property
    def regressions(self):
        return [r for r in self.rows if r[-1].startswith("regression")]

    @property
    def improvements(self):
        return [r for r in self.rows if r[-1].startswith("improved")]

    def to_pandas(self):
        return pd.DataFrame(self.rows, columns=["run", "metric", "old", "new", "change", "limit", "verdict"])

    def summary_line(self):
        return (f"{self.compared} metrics compared: {len(self.regressions)} regression(s), {len(self.improvements)} "
                f"improvement(s) beyond their limits, {len(self.rows) - len(self.regressions) - len(self.improvements)} "
                "moved within them")

    def to_markdown(self):
        head = "| run | metric | old | new | change | limit | verdict |\n|---|---|---|---|---|---|---|\n"
        body = "".join(f"| {' | '.join(_cell(c) for c in row)} |\n" for row in self.rows)
        return (head + body if self.rows else "nothing moved\n") + "\n" + self.summary_line() + "\n"


def _cell(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return "-" if v is None else str(v)


def check_against(baseline, result, *, quick=False):
    """Compare ``result`` (a ComparisonResult) with ``baseline`` (a dict). Returns a :class:`GateResult`.

    Parameters
    ----------
    baseline : dict
    result : ComparisonResult
    quick : bool
        The check ran the baseline's quick scenario set only (``--quick``):
        the baseline's other runs are not expected.

    Every run the baseline holds and the check expects but ``result`` does
    not (a scenario file removed, a controller no longer run) is a
    regression, ``"regression: run missing"``: a check that produces less
    must not pass for want of anything to compare.
    """
    gate = GateResult()
    produced = {f"{r.scenario}/{r.controller}" for r in result.runs}
    quick_set = set(baseline.get("quick", QUICK_SCENARIOS))
    for key, old_run in baseline["runs"].items():
        scenario = key.partition("/")[0]  # (scenario names are one path component: no '/')
        if key not in produced and not (quick and scenario not in quick_set):
            status = old_run.get("status") if isinstance(old_run, dict) else None
            gate.rows.append((key, "(run)", status, None, None, None, "regression: run missing"))
    for r in result.runs:
        key = f"{r.scenario}/{r.controller}"
        old_run = baseline["runs"].get(key)
        if old_run is None:
            gate.rows.append((key, "(run)", None, r.status, None, None, "new run: not in the baseline"))
            continue
        new_run = {"status": r.status, **_gated(r.metrics)}
        for metric in sorted(set(old_run) | set(new_run)):
            old, new = old_run.get(metric), new_run.get(metric)
            gate.compared += 1
            if metric not in new_run:
                gate.rows.append((key, metric, old, None, None, None, "regression: metric missing"))
                continue
            if metric not in old_run:
                gate.rows.append((key, metric, None, new, None, None, "new metric"))
                continue
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (old, new))
            if not numeric:
                if old != new:
                    gate.rows.append((key, metric, old, new, None, None, "regression: changed"))
                continue
            rel, abs_ = _tolerance(baseline, metric)
            limit = abs_ + rel * abs(old)
            change = new - old
            if change == 0:
                continue
            if abs(change) <= limit:
                gate.rows.append((key, metric, old, new, change, limit, "within limit"))
                continue
            direction = better_direction(metric)
            better = ((direction == "lower" and change < 0) or (direction == "higher" and change > 0)
                      or (direction == "closer_to_zero" and abs(new) < abs(old)))
            gate.rows.append((key, metric, old, new, change, limit,
                              "improved: take it with --update" if better else "regression: beyond limit"))
    return gate
