"""One declaration per metric, and the new metrics' arithmetic on signals whose answer is known by construction.

A metric declared once (``@_metric(...)`` in micbench/analysis/metrics.py) is in ``micbench metrics``, in the comparison's
tables with its better direction, and in the regression gate; the internal force, the base disturbance, the momentum
drift and the contact losses are checked on synthetic signals against their closed forms.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from micbench.analysis import metrics as M
from micbench.controllers.base import grasp_matrix
from micbench.rotations import rpy_matrix
from micbench.scenario.space import PLANAR, SPATIAL
from micbench.studies.compare import BETTER, ComparisonResult, RunRecord, better_direction
from micbench.studies.gate import baseline_from, check_against

pytestmark = pytest.mark.unit


def _fn(name):
    return next(m.fn for m in M.METRICS if name in m.names)


def _result(signals, *, n_arms=2, grasp_points=(), scenario=None, extras=None):
    """A stand-in for a SimulationResult: its signals, the extras the metrics read and the scenario's grasps."""
    scenario = scenario or SimpleNamespace(object=SimpleNamespace(grasp_points=[tuple(p) for p in grasp_points]),
                                           grasp_of_arm=tuple(SimpleNamespace(point=i + 1) for i in range(len(grasp_points))))
    return SimpleNamespace(signals={k: np.asarray(v, float) for k, v in signals.items()}, scenario=scenario,
                           extras={"n_arms": n_arms, **(extras or {})})


# -- the grasp matrix of the grasp forces ----------------------------------------------------------------------------------
def test_the_force_grasp_matrices_are_the_controllers_grasp_matrix_sample_by_sample():
    rng = np.random.default_rng(3)
    points2, points3 = rng.normal(size=(3, 2)), rng.normal(size=(3, 3))
    thetas = rng.uniform(-math.pi, math.pi, 5)
    planar = M.force_grasp_matrices(thetas, points2)
    for k, theta in enumerate(thetas):
        np.testing.assert_allclose(planar[k], grasp_matrix(theta, points2, ["pivot"] * 3, PLANAR), atol=1e-15)
    Rs = np.array([rpy_matrix(rng.uniform(-1.5, 1.5, 3)) for _ in range(5)])
    spatial = M.force_grasp_matrices(Rs, points3)
    for k, R in enumerate(Rs):
        np.testing.assert_allclose(spatial[k], grasp_matrix(R, points3, ["pivot"] * 3, SPATIAL), atol=1e-15)


@pytest.mark.parametrize("space", ["planar", "spatial"])
def test_a_squeeze_known_by_construction_is_the_internal_force(space):
    """Two grasps pressing toward each other with F along the line between them, on top of forces that move the object
    (G^+ w: orthogonal to G's null space), have internal force sqrt(2) F at every sample, whatever w."""
    rng = np.random.default_rng(7)
    n, F = 40, 12.5
    if space == "planar":
        points = np.array([[-0.3, 0.1], [0.25, -0.05]])
        theta = np.linspace(-1.0, 2.0, n)
        orientation, pose = theta, {"obj_theta": theta}
        R = [np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) for a in theta]
    else:
        points = np.array([[-0.3, 0.1, 0.05], [0.25, -0.05, 0.1]])
        rpy = rng.uniform(-1.0, 1.0, (n, 3))
        R = [rpy_matrix(a) for a in rpy]
        orientation, pose = np.array(R), {f"obj_{c}": rpy[:, i] for i, c in enumerate(("roll", "pitch", "yaw"))}
    G = M.force_grasp_matrices(orientation, points)
    forces = np.empty((n, 2 * points.shape[1]))
    for k in range(n):
        r1, r2 = R[k] @ points[0], R[k] @ points[1]
        u = (r2 - r1) / np.linalg.norm(r2 - r1)  # from grasp 1 toward grasp 2, world frame
        moving = np.linalg.pinv(G[k]) @ rng.normal(scale=30.0, size=G.shape[1])  # a net wrench on the object
        forces[k] = moving + np.concatenate([F * u, -F * u])
    np.testing.assert_allclose(M.internal_forces(forces, G), math.sqrt(2) * F, rtol=1e-12)
    axes = ("x", "y") if space == "planar" else ("x", "y", "z")
    signals = {**pose, **{f"fe{a + 1}_{c}": forces[:, a * len(axes) + i] for a in range(2) for i, c in enumerate(axes)}}
    out = _fn("internal_force_rms")(_result(signals, grasp_points=points))
    assert out["internal_force_rms"] == pytest.approx(math.sqrt(2) * F, rel=1e-12)
    assert out["internal_force_peak"] == pytest.approx(math.sqrt(2) * F, rel=1e-12)


def test_no_internal_force_with_one_grasp():
    out = _fn("internal_force_rms")(_result({"obj_theta": [0.0], "fe1_x": [1.0], "fe1_y": [2.0]}, n_arms=1, grasp_points=[(0.1, 0)]))
    assert out == {"internal_force_rms": None, "internal_force_peak": None}


# -- base disturbance, momentum drift, contact losses ----------------------------------------------------------------------
def test_the_base_disturbance_of_a_planar_and_a_spatial_base():
    t = np.linspace(0.0, 1.0, 11)
    theta = 3.0 + 0.2 * np.sin(2 * np.pi * t)  # (turns 0.2 rad either way from where it starts)
    planar = _fn("base_rotation_peak")(_result({"t": t, "base_x": 1 + 0.03 * t, "base_y": -0.04 * t, "base_theta": theta,
                                                "base_angular_speed": np.abs(0.4 * np.pi * np.cos(2 * np.pi * t))}))
    assert planar["base_rotation_peak"] == pytest.approx(np.max(np.abs(theta - 3.0)), rel=1e-12)
    assert planar["base_rate_peak"] == pytest.approx(0.4 * np.pi)
    assert planar["base_displacement_peak"] == pytest.approx(0.05)
    # 3-D: a turn of angle a(t) about a fixed axis from a tilted start, read back as the angle of R R_0^T
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    R0 = rpy_matrix((0.3, -0.4, 1.2))
    angles = np.linspace(0.0, 0.7, 8) ** 2
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rpy = []
    for a in angles:
        R = (np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K) @ R0
        pitch = -math.asin(R[2, 0])
        rpy.append((math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])))
    rpy = np.array(rpy)
    signals = {"t": np.arange(8.0), "base_x": np.zeros(8), "base_y": np.zeros(8), "base_z": np.linspace(0, 0.02, 8),
               "base_roll": rpy[:, 0], "base_pitch": rpy[:, 1], "base_yaw": rpy[:, 2], "base_angular_speed": np.full(8, 0.1)}
    spatial = _fn("base_rotation_peak")(_result(signals))
    assert spatial["base_rotation_peak"] == pytest.approx(0.49, rel=1e-12)
    assert spatial["base_displacement_peak"] == pytest.approx(0.02)
    assert _fn("base_rotation_peak")(_result({"t": t})) == dict.fromkeys(("base_rotation_peak", "base_rate_peak",
                                                                          "base_displacement_peak"))


def test_momentum_drift_is_relative_to_the_momentum_the_bodies_exchange():
    t = np.arange(6.0)
    fc = np.array([0, 0, 0, 0, 5.0, 5.0])  # contact from the fifth sample: it is not counted
    signals = {"t": t, "fc_x": fc, "fc_y": 0 * t, "momentum_x": [0, 1e-12, -3e-12, 2e-12, 1.0, 1.0],
               "momentum_y": [0, 0, 4e-12, 0, 0, 0], "momentum_n": [2.0, 2.0, 2.0 + 1e-10, 2.0, 9.0, 9.0],
               "momentum_scale_linear": [0, 1.0, 2.0, 1.5, 50.0, 50.0], "momentum_scale_angular": [2.0, 4.0, 3.0, 2.0, 9.0, 9.0]}
    out = _fn("momentum_drift_linear")(_result(signals))
    assert out["momentum_drift_linear"] == pytest.approx(5e-12 / 2.0, rel=1e-9)  # |(-3e-12, 4e-12)| / 2
    assert out["momentum_drift_angular"] == pytest.approx(1e-10 / 4.0, rel=1e-6)
    still = {**signals, "momentum_scale_linear": np.zeros(6)}
    assert _fn("momentum_drift_linear")(_result(still))["momentum_drift_linear"] is None  # nothing moves: no relative drift
    assert _fn("momentum_drift_linear")(_result({"t": t, "fc_x": fc, "fc_y": 0 * t})) == {
        "momentum_drift_linear": None, "momentum_drift_angular": None}  # not conserved: absent, not 0


@pytest.mark.parametrize(("pattern", "losses", "lasting"), [
    ("0011011101111", 2, 9),   # made, lost, made, lost, made for good at sample 9
    ("0011100", 1, None),      # lost at the end: never made for good
    ("1111", 0, 0),
    ("0101010", 3, None),
    ("0000", None, None),      # no contact: not applicable
])
def test_contact_losses_are_counted_on_a_synthetic_signal(pattern, losses, lasting):
    contact = np.array([c == "1" for c in pattern], float)
    t = 0.01 * np.arange(len(pattern))
    out = _fn("contact_losses")(_result({"t": t, "fc_x": -3.0 * contact, "fc_y": 0.0 * contact}))
    assert out["contact_losses"] == losses
    assert out["lasting_contact_time"] == (None if lasting is None else pytest.approx(t[lasting]))


# -- one declaration -----------------------------------------------------------------------------------------------------
def test_the_views_are_the_declarations():
    for name, d in M.declared_names().items():
        assert BETTER[name] == d.better == better_direction(name)
    assert better_direction("rms_ee_error_2") == "lower" and M.metric_unit("rms_ee_error_2") == "m"
    assert better_direction("real_time_factor") == "higher" and better_direction("final_error_y") == "closer_to_zero"
    assert set(M.TIMING_METRICS) == {"wall_time", "real_time_factor", "controller_time_median", "controller_time_p99"}
    assert M.declaration("impedance_residual_rms_ee2").against_target and not M.declaration("rms_error_position").against_target
    with pytest.raises(ValueError, match="not one of its names"):
        M._declare("a_b / _c", "-", "x", better={"a_d": "lower"})
    with pytest.raises(ValueError, match="better direction"):
        M._declare("a_b", "-", "x", better="smaller")


@pytest.fixture
def declared_metric():
    """A metric declared once, as a new one would be, and removed after the test."""
    before = list(M.METRICS)
    M._metric("test_squeeze_margin / test_squeeze_time", "N, s", "a metric declared by the test",
              better={"test_squeeze_margin": "higher"})(lambda r: {"test_squeeze_margin": 1.0, "test_squeeze_time": 2.0})
    M._metric("test_step_clock", "s", "a machine-dependent metric declared by the test", better="lower",
              gated=False)(lambda r: {"test_step_clock": 0.5})
    yield
    M.METRICS[:] = before


def _comparison(values):
    runs = tuple(RunRecord(scenario="s", scenario_file="s.yaml", controller=c, status="ok", message="",
                           metrics={"status": "ok", **m}) for c, m in values.items())
    return ComparisonResult(controllers=tuple(values), scenarios=("s",), scenario_files=("s.yaml",), overrides=(), runs=runs)


def test_a_metric_declared_once_is_in_micbench_metrics_the_comparison_and_the_gate(declared_metric):
    from micbench.cli.app import app

    listing = CliRunner().invoke(app, ["metrics", "--format", "md"])
    assert listing.exit_code == 0 and "| `test_squeeze_margin / test_squeeze_time` | N, s | a metric declared by the test |" in listing.output
    res = _comparison({"a": {"test_squeeze_margin": 3.0, "test_squeeze_time": 1.0, "test_step_clock": 0.1},
                       "b": {"test_squeeze_margin": 2.0, "test_squeeze_time": 4.0, "test_step_clock": 0.2}})
    table = res.to_pandas().set_index("metric")
    assert table.loc["test_squeeze_margin", "better"] == "a" and table.loc["test_squeeze_margin", "unit"] == "N"  # higher
    assert table.loc["test_squeeze_time", "better"] == "" and table.loc["test_squeeze_time", "unit"] == "s"  # no direction
    assert "test_step_clock" not in table.index  # not gated: machine-dependent, out of the tables
    baseline = baseline_from(res)
    assert "test_step_clock" not in baseline["runs"]["s/a"] and baseline["runs"]["s/a"]["test_squeeze_margin"] == 3.0
    higher = _comparison({"a": {"test_squeeze_margin": 3.5, "test_squeeze_time": 1.0}, "b": {"test_squeeze_margin": 1.0,
                                                                                            "test_squeeze_time": 4.0}})
    verdicts = {(run, metric): v for run, metric, *_, v in check_against(baseline, higher).rows}
    assert verdicts[("s/a", "test_squeeze_margin")].startswith("improved")   # higher is better: it improved
    assert verdicts[("s/b", "test_squeeze_margin")].startswith("regression")
    assert ("s/a", "test_step_clock") not in verdicts
