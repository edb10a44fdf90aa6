"""Hostile and careless input, by class: each gives a one-line error (exit 2) or a result, never a crash.

Property tests (hypothesis, derandomized: the same examples every run) for
each class of bad input: encodings, nesting, numbers that overflow derived
counts, paths, plug-in targets that are not controller classes, duplicate
keys, unknown controller sections and sweep bounds. The end-to-end command
lines are in ``tests/test_cli.py``; signals and concurrent writers in
``tests/test_interruption.py``.
"""

import math
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from micbench.controllers import controller_names, get_controller, make_controller
from micbench.errors import MAX_MESSAGE, OutputError, RegistrationError, ScenarioError
from micbench.output.files import default_out_dir
from micbench.output.folders import output_path
from micbench.scenario.fields import MAX_DEPTH, MAX_SAMPLES, MAX_SUBSTEPS
from micbench.scenario.loading import load_scenario
from micbench.scenario.overrides import parse_override
from micbench.scenario.reading import read_yaml
from micbench.studies.sweep import ROW_BYTES, sweep_points

pytestmark = pytest.mark.unit

IMPACT = Path("scenarios/impact.yaml")
IMPACT_TEXT = IMPACT.read_text()
DERANDOMIZED = settings(deadline=None, derandomize=True, max_examples=60,
                        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _one_line(exc):
    text = str(exc)
    assert "\n" not in text and "\r" not in text and len(text) <= MAX_MESSAGE + 200, text[:300]
    return text


def _write(tmp_path, data: bytes, name="s.yaml"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


# --------------------------------------------------------------------------
# encodings
# --------------------------------------------------------------------------
@DERANDOMIZED
@given(st.text(min_size=1, max_size=40).filter(lambda t: any(ord(c) > 127 for c in t)),
       st.sampled_from(["latin-1", "utf-16", "utf-16-le", "utf-32", "cp1252"]))
def test_files_in_other_encodings_are_one_line_errors(tmp_path_factory, text, encoding):
    try:
        data = ("description: " + text + "\n" + IMPACT_TEXT).encode(encoding)
    except UnicodeEncodeError:
        return
    try:
        data.decode("utf-8")
        return  # (this text happens to be valid UTF-8 in that encoding too)
    except UnicodeDecodeError:
        pass
    path = _write(tmp_path_factory.mktemp("enc"), data)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = _one_line(exc.value)
    assert str(path) in msg and ("UTF-8" in msg or "binary" in msg)


@DERANDOMIZED
@given(st.binary(min_size=1, max_size=400))
def test_any_bytes_give_a_scenario_or_a_one_line_error(tmp_path_factory, data):
    path = _write(tmp_path_factory.mktemp("bin"), data)
    try:
        load_scenario(path)
    except ScenarioError as exc:
        _one_line(exc)


# --------------------------------------------------------------------------
# nesting, in a file and in a --set value
# --------------------------------------------------------------------------
def _nested(depth, kind):
    return ("[" * depth + "]" * depth) if kind == "list" else ("{a: " * depth + "1" + "}" * depth)


@DERANDOMIZED
@given(st.integers(1, 6000), st.sampled_from(["list", "map"]), st.booleans())
def test_deep_nesting_is_refused_never_a_recursion_error(tmp_path_factory, depth, kind, in_file):
    text = _nested(depth, kind)
    try:
        if in_file:
            load_scenario(_write(tmp_path_factory.mktemp("deep"), (IMPACT_TEXT + "\nextra: " + text + "\n").encode()))
        else:
            load_scenario(IMPACT, [f"description={text}"])
    except ScenarioError as exc:
        msg = _one_line(exc)
        if depth + (0 if not in_file else 1) > MAX_DEPTH:
            assert f"nested deeper than {MAX_DEPTH}" in msg
        return
    raise AssertionError("a nested value in place of a scenario field must not load")


def test_billion_laughs_is_refused(tmp_path):
    laughs = "a: &a [1,1,1,1,1,1,1,1,1]\n" + "".join(
        f"{b}: &{b} [{', '.join([f'*{a}'] * 9)}]\n" for a, b in zip("abcdefg", "bcdefgh"))
    with pytest.raises(ScenarioError, match="more than .* values"):
        read_yaml(laughs, source="laughs.yaml")


# --------------------------------------------------------------------------
# numbers that pass a sign check but overflow what is derived from them
# --------------------------------------------------------------------------
extreme = st.one_of(
    st.sampled_from([5e-324, 1e-320, 2.2e-308, 1e-300, 1e-13, 1e-12, 1e-9, 1e12, 1e13, 1e300, 1.7e308, 10**30, 10**400]),
    st.floats(min_value=5e-324, max_value=1e-6), st.floats(min_value=1e6, max_value=1e308))
DERIVED = ["simulation.duration", "simulation.control_rate", "simulation.step", "sensors.delay", "estimator.dt",
           "trajectory.time_constant", "object.mass", "object.inertia", "simulation.divergence_speed",
           "simulation.baumgarte_frequency", "impedance.M_d.0", "walls.0.stiffness", "base.mass"]


@settings(deadline=None, derandomize=True, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(DERIVED), extreme, st.sampled_from(DERIVED), extreme)
def test_extreme_numbers_load_with_finite_counts_or_are_refused(key1, value1, key2, value2):
    """Every count derived from the numbers (samples, substeps, delay and estimator spacing in samples) is a bounded integer."""
    try:
        scn = load_scenario(IMPACT, [f"{key1}={value1!r}", f"{key2}={value2!r}"])
    except ScenarioError as exc:
        _one_line(exc)
        return
    sim = scn.simulation
    for count in (sim.samples, sim.substeps, scn.sensors.delay * sim.control_rate, scn.estimator.dt * sim.control_rate):
        assert math.isfinite(count)
    assert 1 <= sim.samples <= MAX_SAMPLES and 1 <= sim.substeps <= MAX_SUBSTEPS


def test_extreme_numbers_run_to_a_result():
    """A few loadable extremes, run: a result (ok, diverged or failed), never an exception."""
    short = ["simulation.duration=0.02"]
    for sets in (["trajectory.time_constant=1e-12"], ["object.mass=1e-12", "object.inertia=1e-12"],
                 ["impedance.M_d=[1e-12, 1e-12, 1e-12]"], ["walls.0.stiffness=1e12"]):
        res = __import__("micbench.sim", fromlist=["simulate"]).simulate(load_scenario(IMPACT, short + sets), "mic")
        assert res.status in ("ok", "diverged", "failed")


# --------------------------------------------------------------------------
# paths: a name becomes one folder of results/, nothing escapes it
# --------------------------------------------------------------------------
@DERANDOMIZED
@given(st.one_of(st.text(max_size=30), st.sampled_from(["..", ".", "../../../tmp/x", "a/b", "/etc", "", " ", "-rf", ".hidden",
                                                          "a\x00b", "x" * 101])))
def test_a_scenario_name_is_one_safe_path_component(name):
    try:
        scn = load_scenario(IMPACT, [f"name={yaml.safe_dump(name).strip()}"] if name else ["name="])
    except ScenarioError as exc:
        _one_line(exc)
        return
    out = default_out_dir(scn.name, "mic")
    assert out.parent.parent == Path("results") and out.parent.name == scn.name
    assert scn.name not in (".", "..") and "/" not in scn.name and not scn.name.startswith((".", "-"))


@DERANDOMIZED
@given(st.text(max_size=40))
def test_a_controller_name_never_leaves_the_scenario_folder(controller):
    out = default_out_dir("impact", controller)
    assert out.parent == Path("results") / "impact"
    assert out.name not in (".", "..") and "/" not in out.name and not out.name.startswith(".")


@pytest.mark.parametrize("value", ["", " ", ".", "..", "/proc/x", "/dev/null", "/sys/kernel/x"])
def test_output_paths_that_name_no_folder_of_results_are_refused(value):
    with pytest.raises(OutputError) as exc:
        output_path(value)
    _one_line(exc.value)


# --------------------------------------------------------------------------
# plug-in targets that are not controller classes: refused, never called
# --------------------------------------------------------------------------
MARKER_MODULE = '''
import os

MARK = os.environ["MICBENCH_TEST_MARK"]
def touch(*a, **k):
    open(MARK, "w").write("called")
class NotAController:
    def __init__(self, *a, **k):
        open(MARK, "w").write("called")
VALUE = 3
touch_alias = touch
'''


@pytest.fixture
def marker_module(tmp_path, monkeypatch):
    (tmp_path / "hostile_target.py").write_text(MARKER_MODULE)
    mark = tmp_path / "called.txt"
    monkeypatch.setenv("MICBENCH_TEST_MARK", str(mark))
    monkeypatch.syspath_prepend(str(tmp_path))
    return mark


@settings(deadline=None, derandomize=True, max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["os:system", "builtins:print", "builtins:eval", "builtins:object", "json:JSONDecoder", "math:pi",
                        "micbench.sim:simulate", "hostile_target:touch", "hostile_target:NotAController", "hostile_target:VALUE",
                        "hostile_target:touch_alias", "subprocess:Popen", "shutil:rmtree"]))
def test_a_target_that_is_not_a_controller_class_is_never_called(marker_module, target):
    with pytest.raises(RegistrationError, match="not a Controller subclass") as exc:
        make_controller(target, load_scenario(IMPACT))
    _one_line(exc.value)
    assert not marker_module.exists()


@DERANDOMIZED
@given(st.text(min_size=1, max_size=20).map(lambda t: t + ":" if ":" not in t else t))
def test_malformed_plugin_names_are_registration_errors(name):
    try:
        get_controller(name)
    except RegistrationError as exc:
        _one_line(exc)


# --------------------------------------------------------------------------
# duplicate keys
# --------------------------------------------------------------------------
@DERANDOMIZED
@given(st.sampled_from(["seed", "name", "description", "gravity"]), st.integers(0, 5))
def test_a_duplicate_key_names_both_lines(tmp_path_factory, key, where):
    lines = IMPACT_TEXT.splitlines()
    top = [i for i, line in enumerate(lines) if line and not line[0].isspace() and not line.startswith("#")]
    at = top[min(where, len(top) - 1)]
    value = {"seed": "7", "name": "dup", "description": "x", "gravity": "[0.0, 0.0]"}[key]
    lines.insert(at, f"{key}: {value}")
    path = _write(tmp_path_factory.mktemp("dup"), ("\n".join(lines) + "\n").encode())
    first = next(i for i, line in enumerate(lines) if line.startswith(f"{key}:")) + 1
    second = [i for i, line in enumerate(lines) if line.startswith(f"{key}:")]
    if len(second) < 2:
        return  # (impact.yaml did not give this key: no duplicate made)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = _one_line(exc.value)
    assert f"key {key!r} is given twice" in msg and f"lines {first} and {second[1] + 1}" in msg


def test_a_duplicate_key_in_a_set_value_is_refused():
    with pytest.raises(ScenarioError, match="given twice"):
        parse_override("controllers={mic: {W: [1, 1, 1, 1]}, mic: {}}")


# --------------------------------------------------------------------------
# controllers: sections that name no controller
# --------------------------------------------------------------------------
@DERANDOMIZED
@given(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)
       .filter(lambda t: t not in controller_names() and yaml.safe_load(t) == t))  # (not 'null', 'yes': YAML reads those as other types)
def test_an_unknown_controller_section_is_an_error(name):
    scn = load_scenario(IMPACT, [f"controllers={{{name}: {{W: [1, 1, 1, 1]}}}}"])
    with pytest.raises(ScenarioError) as exc:
        make_controller("mic", scn)
    msg = _one_line(exc.value)
    assert f"controllers.{name}" in msg and "no controller is named" in msg


@pytest.mark.parametrize("typo", ["mik", "mci", "Mic", "oci", "ic_"])
def test_a_typo_of_a_controller_section_says_did_you_mean(typo):
    scn = load_scenario(IMPACT, [f"controllers.{typo}.W=[1, 1, 1, 1]"])
    with pytest.raises(ScenarioError, match="did you mean"):
        make_controller("mic", scn)


# --------------------------------------------------------------------------
# sweep bounds: refused from the specs, before any point is made
# --------------------------------------------------------------------------
@DERANDOMIZED
@given(st.lists(st.integers(2, 10**6), min_size=1, max_size=4), st.integers(0, 10**9), st.integers(1, 5000))
def test_a_sweep_beyond_its_bounds_is_refused_at_once(counts, samples, max_points):
    grid = [f"object.mass={1 + i}:{2 + i}:{c}" for i, c in enumerate(counts[:1])] + \
           [f"impedance.M_d[3]=1:2:{c}" for c in counts[1:2]] + [f"object.inertia=1:2:{c}" for c in counts[2:3]]
    random = ["sensors.pose_noise[3]=uniform(0,0.001)"] if samples else []
    total = math.prod(counts[:3]) * (samples or 1)
    tracemalloc.start()
    try:
        points = sweep_points(grid, random, samples=samples, seed=1, max_points=max_points, max_table_bytes=2**62)
    except ScenarioError as exc:
        msg = _one_line(exc)
        assert total > max_points and f"{total:,}" in msg and f"{max_points:,}" in msg
        return
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert total <= max_points and len(points) == total
    assert peak < 100 * 1024 * max(total, 1) + 10 * 1024**2  # the memory of the points made, not of the bound refused


def test_a_sweep_whose_table_would_not_fit_the_memory_bound_is_refused():
    with pytest.raises(ScenarioError, match=r"table of 1,000 rows would take about .* GiB, more than the bound"):
        sweep_points(["object.mass=1:2:1000"], max_table_bytes=1000 * ROW_BYTES - 1)
    assert len(sweep_points(["object.mass=1:2:1000"], max_table_bytes=1000 * ROW_BYTES)) == 1000


@pytest.mark.parametrize("seed", [-1, 2**63, True])
def test_a_seed_out_of_range_is_refused(seed):
    with pytest.raises(ScenarioError, match="--seed"):
        sweep_points(random=["object.mass=uniform(1,2)"], samples=2, seed=seed)


def test_every_sweep_point_builds_its_controller_before_the_first_run(tmp_path):
    from micbench.studies.sweep import run_sweep

    points = sweep_points(["controllers.mic.W[4]=-1:1:3"])  # W <= 0 at the first point: the controller rejects it
    with pytest.raises(ScenarioError, match="point 0 .*W must be a positive"):
        run_sweep(str(IMPACT), "mic", points, tmp_path / "sw", overrides=["simulation.duration=0.01"])
    assert not (tmp_path / "sw" / "points").exists()


def test_a_corrupt_or_foreign_point_file_is_named_on_resume(tmp_path):
    from micbench.studies.sweep import run_sweep

    points = sweep_points(["object.mass=2:3:2"])
    run_sweep(str(IMPACT), "mic", points, tmp_path / "sw", overrides=["simulation.duration=0.01"])
    for bad in (b"{not json", b"\xff\xfe", b"[1, 2]", b'{"point": "x"}', b"[" * 100000):
        (tmp_path / "sw" / "points" / "000001.json").write_bytes(bad)
        with pytest.raises(ScenarioError, match="000001.json") as exc:
            run_sweep(str(IMPACT), "mic", points, tmp_path / "sw", overrides=["simulation.duration=0.01"], resume=True)
        _one_line(exc.value)


# --------------------------------------------------------------------------
# a line stays a line
# --------------------------------------------------------------------------
def test_an_error_quoting_a_huge_value_stays_short(tmp_path):
    big = "[" + ", ".join(["0.5"] * 90_000) + "]"
    for sets in ([f"object.mass={big}"], [f"name={'x' * 5000}"], ["object.mass='a\nb\rc'"]):
        with pytest.raises(ScenarioError) as exc:
            load_scenario(IMPACT, sets)
        _one_line(exc.value)


def test_the_command_line_prints_one_line_for_a_bad_value_of_any_size(tmp_path):
    path = tmp_path / "huge.yaml"
    path.write_text(IMPACT_TEXT.replace("mass: 3.0", "mass: [" + ", ".join(["1.0"] * 50_000) + "]", 1))
    p = subprocess.run([sys.executable, "-m", "micbench.cli", "run", str(path), "--no-plot"], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "COLUMNS": "80"})
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and len(p.stderr) < MAX_MESSAGE + 50, p.stderr[:500]
