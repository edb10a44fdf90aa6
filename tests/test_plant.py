"""Validation of the plant (micbench.plant.plant.Plant) against physics.

Every check here is computed independently of the plant where it can be:
planar kinematics are re-derived by hand from the scenario numbers (not from
Pinocchio), the object's equation of motion is written out from the spec
(docs/paper-scenario.md), and the conservation laws are checked on
trajectories integrated with the simulator's own fixed step (sim._rk_step).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from micbench.plant.plant import Plant
from micbench.scenario.loading import scenario_from_dict
from micbench.sim.loop import simulate
from micbench.sim.steps import _rk_step

pytestmark = pytest.mark.physics

IMPACT_PATH = Path(__file__).resolve().parents[1] / "scenarios" / "impact.yaml"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def impact_dict() -> dict:
    return yaml.safe_load(IMPACT_PATH.read_text())


def make_plant(raw: dict) -> Plant:
    return Plant(scenario_from_dict(raw, source="test"))


def rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def perp(r):
    """k x r for a planar vector r (the velocity of r rotating at unit rate)."""
    return np.array([-r[1], r[0]])


def cross2(r, f):
    return r[0] * f[1] - r[1] * f[0]


def expected_layout(scn):
    """Coordinate indices as documented: base (if it moves), arms in order, object last."""
    i = 0
    base = []
    if scn.base.mode != "fixed":
        base = [0, 1, 2]
        i = 3
    arms = []
    for arm in scn.arms:
        arms.append(list(range(i, i + len(arm.links))))
        i += len(arm.links)
    return base, arms, list(range(i, i + 3))


def planar_kinematics(scn, q, v):
    """Hand-written planar kinematics of the scenario (no Pinocchio).

    Returns
    -------
    bodies : list of (mass, I_zz, c, c_dot, omega)  -- every moving rigid body
    ee : list of (p, p_dot, phi, phi_dot)             -- each arm's end-effector
    obj : (x_G, v_G, theta, omega)
    """
    base_idx, arm_idx, obj_idx = expected_layout(scn)
    bodies = []
    if base_idx:
        xb, yb, tb = q[base_idx]
        vb, wb = v[base_idx[:2]], v[base_idx[2]]
        bodies.append((scn.base.mass, scn.base.inertia, np.array([xb, yb]), vb.copy(), wb))
    else:
        xb, yb, tb = scn.base.pose
        vb, wb = np.zeros(2), 0.0
    ee = []
    for a, arm in enumerate(scn.arms):
        mx, my, ma = arm.mount
        m_world = rot(tb) @ np.array([mx, my])
        p = np.array([xb, yb]) + m_world
        pd = vb + wb * perp(m_world)
        phi, w = tb + ma, wb
        for j, link in enumerate(arm.links):
            phi += q[arm_idx[a][j]]
            w += v[arm_idx[a][j]]
            e = np.array([np.cos(phi), np.sin(phi)])
            bodies.append((link.mass, link.inertia, p + link.com * e, pd + w * perp(link.com * e), w))
            p = p + link.length * e
            pd = pd + w * perp(link.length * e)
        ee.append((p, pd, phi, w))
    xo, vo = q[obj_idx], v[obj_idx]
    bodies.append((scn.object.mass, scn.object.inertia, xo[:2].copy(), vo[:2].copy(), vo[2]))
    return bodies, ee, (xo[:2].copy(), vo[:2].copy(), xo[2], vo[2])


def grasp_point_world(scn, obj, point):
    """World position and velocity of object grasp point ``point`` (1-based)."""
    xg, vg, th, w = obj
    r = rot(th) @ np.asarray(scn.object.grasp_points[point - 1], float)
    return xg + r, vg + w * perp(r), r


def exact_constraint_jacobian(plant, q):
    """Stacked (J_ee - J_grasp)[x, y] of the exact (pivot/rigid) grasps at q."""
    pin.computeJointJacobians(plant.model, plant.data, q)
    pin.updateFramePlacements(plant.model, plant.data)
    rows = []
    for i, g in enumerate(plant.grasps):
        if g.type == "rcc":
            continue
        Je = pin.getFrameJacobian(plant.model, plant.data, plant.frames["ee"][i], _LWA)
        Jg = pin.getFrameJacobian(plant.model, plant.data, plant.frames["grasp"][g.point - 1], _LWA)
        rows.append((Je - Jg)[[0, 1, 5] if g.type == "rigid" else [0, 1]])
    return np.vstack(rows)


def consistent_velocity(plant, q, rng, scale=0.5):
    """Random joint/object rates projected onto the null space of the exact grasps' constraint.

    With v in that null space the pivot's relative velocity is zero, so the
    Baumgarte terms (2 w e_dot + w^2 e) vanish at t = 0 and the constraint
    forces do no work.
    """
    v = rng.uniform(-scale, scale, plant.nq)
    Jc = exact_constraint_jacobian(plant, q)
    v = v - np.linalg.pinv(Jc) @ (Jc @ v)
    assert np.linalg.norm(Jc @ v) < 1e-13
    assert np.linalg.norm(v) > 0.1 * scale
    return v


def integrate(plant, q, v, u, duration, h, every, observe, method="rk4"):
    """Fixed-step integration with the simulator's step; observe(q, v) every ``every`` steps."""
    n = int(round(duration / h))
    for k in range(n):
        k1 = plant.acceleration(q, v, u)
        q, v = _rk_step(plant, q, v, u, h, k1, method)
        if (k + 1) % every == 0:
            observe(q, v)
    return q, v


# --------------------------------------------------------------------------
# 1. energy
# --------------------------------------------------------------------------
def _conservative_impact(frame="inertial"):
    raw = impact_dict()
    raw["walls"] = []
    raw["grasps"][1]["damping"] = [0.0, 0.0]
    raw["grasps"][1]["compliance_frame"] = frame
    return raw


def _energy_drift(h, seed=20240613, duration=5.0, frame="inertial"):
    plant = make_plant(_conservative_impact(frame))
    q, _ = plant.initial_state()
    v = consistent_velocity(plant, q, np.random.default_rng(seed))
    u = np.zeros(plant.nu)

    def energy(q, v):
        return plant.kinetic_energy(q, v) + plant.potential_energy(q)

    e0 = energy(q, v)
    assert e0 > 0.1
    drift = []
    integrate(plant, q, v, u, duration, h, max(1, int(round(1e-2 / h))),
              lambda q, v: drift.append(abs(energy(q, v) - e0) / e0))
    return max(drift)


@pytest.mark.parametrize("frame", ["inertial", "end_effector"])
def test_energy_conserved_without_control_damping_or_walls(frame):
    """KE + PE (RCC spring) stays constant for 5 s, u = 0, no damping, no walls.

    RK4 with the fixed-base impact arms has a fast mode at ~130 rad/s (the RCC
    spring, 2e4 N/m, against arm 2's end-effector inertia), i.e. h*omega = 0.13
    at h = 1e-3: there the integrator's own truncation error is 1e-5..1e-4
    relative over 5 s (1.8e-5 for this seed), which says nothing about the
    plant. So the test (a) shows the drift is truncation error -- it falls as
    h^4..h^5 when h is halved, which a non-conservative force in the plant
    would not do -- and (b) asserts the 1e-6 bound at h = 2.5e-4.
    """
    d_half = _energy_drift(5e-4, frame=frame)
    d_quarter = _energy_drift(2.5e-4, frame=frame)
    assert d_quarter < 1e-6, f"energy drift {d_quarter:.3e} (relative) over 5 s at h = 2.5e-4"
    # fourth-order (or better) convergence: a plant-side energy leak would not shrink like this
    assert d_half / d_quarter > 2.0**3.5, (d_half, d_quarter)


# --------------------------------------------------------------------------
# 2. momentum (free-floating base)
# --------------------------------------------------------------------------
def _free_floating(variant):
    raw = impact_dict()
    raw["walls"] = []
    raw["base"].update(mode="free_floating", mass=50.0, inertia=10.0)
    # the wrist-fixed RCC (the physical device); the spec's inertial-frame
    # form is not angular-momentum conserving, see test_inertial_rcc_couple
    raw["grasps"][1]["compliance_frame"] = "end_effector"
    if variant == "rcc_undamped":
        raw["grasps"][1]["damping"] = [0.0, 0.0]
    elif variant == "two_pivots":
        # Move grasp point 2 to where arm 2's end-effector is at t = 0, so
        # both grasps can be pivots that start closed.
        plant = make_plant(raw)
        q0, _ = plant.initial_state()
        pin.framesForwardKinematics(plant.model, plant.data, q0)
        p_e2 = plant.data.oMf[plant.frames["ee"][1]].translation[:2]
        r_e2 = rot(-q0[plant.layout.object[2]]) @ (p_e2 - q0[plant.layout.object[:2]])
        raw["object"]["grasp_points"][1] = [float(r_e2[0]), float(r_e2[1])]
        raw["grasps"][1] = {"arm": 2, "point": 2, "type": "pivot"}
    return raw


@pytest.mark.parametrize("variant", ["rcc_damped", "rcc_undamped", "two_pivots"])
def test_momentum_conserved_free_floating(variant):
    """No external force (no walls, no gravity, u = 0): (p_x, p_y, L_z) constant over 2 s.

    RK4 at h = 5e-4: momentum is not a linear invariant of (q, v), so RK4
    conserves it only up to its truncation error; with the damped RCC that is
    ~2e-8 of the scale at h = 1e-3 and falls 16x per halving of h (h^4), so
    h = 5e-4 leaves a 10x margin under 1e-8. A force that is not internal
    gives a drift that does not shrink with h.

    Scale: the norm of the initial momentum vector (p_x, p_y, L_z) -- about
    27 here, with lengths ~1 m so the kg m/s and kg m^2/s entries are
    commensurate; each component's largest deviation must be < 1e-8 of it.
    The RCC damping and spring are internal forces, so both RCC variants must
    conserve momentum as well as the two-pivot one.
    """
    plant = make_plant(_free_floating(variant))
    assert plant.layout.base.size == 3 and plant.nu == 4  # the base moves and is not actuated
    q, _ = plant.initial_state()
    assert plant.constraint_error(q) < 1e-12
    v = consistent_velocity(plant, q, np.random.default_rng(7))
    u = np.zeros(plant.nu)
    m0 = plant.momentum(q, v)
    scale = np.linalg.norm(m0)
    assert scale > 1.0
    dev = np.zeros(3)

    def observe(q, v):
        np.maximum(dev, np.abs(plant.momentum(q, v) - m0), out=dev)

    qT, _ = integrate(plant, q, v, u, 2.0, 5e-4, 10, observe)
    assert np.linalg.norm(qT[plant.layout.base] - q[plant.layout.base]) > 1e-3  # the base did move
    assert dev[:2].max() / scale < 1e-8, f"linear momentum drift {dev[:2] / scale}"
    assert dev[2] / scale < 1e-8, f"angular momentum drift {dev[2] / scale:.3e} (L_z: {m0[2]:.4f} -> changed by {dev[2]:.4f})"


def test_inertial_rcc_couple_is_the_only_external_torque():
    """The spec's RCC form (d0 fixed in the inertial frame, +f at p_g2, -f at p_E2) is not
    moment-free: dL_z/dt equals the couple (p_g2 - p_E2) x f exactly, and linear momentum is conserved.
    This is why the default compliance_frame is end_effector (README: what we decided)."""
    raw = _free_floating("rcc_damped")
    raw["grasps"][1]["compliance_frame"] = "inertial"
    plant = make_plant(raw)
    q0, _ = plant.initial_state()
    rng = np.random.default_rng(3)
    u = np.zeros(plant.nu)
    for _ in range(5):
        q = q0.copy()
        v = consistent_velocity(plant, q, rng)
        h = 1e-6  # central difference: O(h^2) truncation ~1e-9, round-off ~1e-9 of L
        qf, vf = _rk_step(plant, q, v, u, h, plant.acceleration(q, v, u), "rk4")
        qb, vb = _rk_step(plant, q, v, u, -h, plant.acceleration(q, v, u), "rk4")
        dL = (plant.momentum(qf, vf) - plant.momentum(qb, vb)) / (2 * h)
        ev = plant.evaluate(q, v, u)
        pin.framesForwardKinematics(plant.model, plant.data, q)
        r = plant.data.oMf[plant.frames["grasp"][1]].translation[:2] - plant.data.oMf[plant.frames["ee"][1]].translation[:2]
        couple = cross2(r, ev.grasp_forces[1])
        assert abs(couple) > 1e-3
        assert dL[2] == pytest.approx(couple, rel=1e-5)
        assert np.abs(dL[:2]).max() < 1e-6 * abs(couple)


# --------------------------------------------------------------------------
# 3. kinetic energy from the bodies' own velocities
# --------------------------------------------------------------------------
def _moved_free_floating():
    raw = impact_dict()
    raw["base"].update(mode="free_floating", mass=50.0, inertia=10.0, pose=[0.1, -0.2, 0.3])
    raw["arms"][0]["mount"] = [0.05, 0.1, -0.2]
    raw["arms"][1]["mount"] = [1.2, 0.0, 0.4]
    return raw


@pytest.mark.parametrize("make_raw", [impact_dict, _moved_free_floating], ids=["fixed_base", "free_floating"])
def test_kinetic_energy_equals_sum_over_bodies(make_raw):
    """0.5 v^T H v == sum over bodies of 0.5 m |v_c|^2 + 0.5 I_zz w^2 (hand-written kinematics)."""
    scn = scenario_from_dict(make_raw(), source="test")
    plant = Plant(scn)
    base, arms, obj = expected_layout(scn)
    assert list(plant.layout.base) == base and [list(a) for a in plant.layout.arms] == arms
    assert list(plant.layout.object) == obj
    rng = np.random.default_rng(11)
    q0, _ = plant.initial_state()
    n_bodies = (1 if base else 0) + sum(len(a.links) for a in scn.arms) + 1
    for _ in range(20):
        q = q0 + rng.uniform(-0.3, 0.3, plant.nq)
        v = rng.uniform(-1.0, 1.0, plant.nq)
        bodies, _, _ = planar_kinematics(scn, q, v)
        assert len(bodies) == n_bodies
        t_bodies = sum(0.5 * m * vc @ vc + 0.5 * izz * w**2 for m, izz, _, vc, w in bodies)
        t_plant = plant.kinetic_energy(q, v)
        assert t_plant == pytest.approx(t_bodies, rel=1e-10, abs=0.0)


# --------------------------------------------------------------------------
# 4. grasp forces vs the object's equation of motion
# --------------------------------------------------------------------------
def _impact_wall_near():
    # Wall moved from x = 1.2 to x = 0.70 so that grasp point 2 (at x ~0.696
    # at t = 0) penetrates at about half of the random states.
    raw = impact_dict()
    raw["walls"][0]["point"] = [0.70, 0.0]
    return raw


def _gravity_damped_wall():
    raw = _impact_wall_near()
    raw["gravity"] = [0.5, -2.0]
    raw["walls"][0]["damping"] = 200.0
    raw["base"].update(mode="free_flying", mass=50.0, inertia=10.0)
    return raw


@pytest.mark.parametrize("make_raw", [_impact_wall_near, _gravity_damped_wall], ids=["impact", "gravity_damped_wall_free_flying"])
def test_grasp_forces_satisfy_object_equation_of_motion(make_raw):
    """M xdd + F_w = F_c + F_o + G F_e (+ m g), F_w = 0 (planar rigid body), F_o = 0.

    G F_e = sum over grasps of (f_x, f_y, r x f), r = grasp point - object CM
    (world), f = evaluation.grasp_forces (pivot: the constraint force; rcc:
    the spring-damper force). Also checks the RCC force and the wall force
    against the spec's formulas, computed by hand.
    """
    scn = scenario_from_dict(make_raw(), source="test")
    plant = Plant(scn)
    assert not any(scn.external_wrench)
    rng = np.random.default_rng(5)
    q0, _ = plant.initial_state()
    M = np.diag([scn.object.mass, scn.object.mass, scn.object.inertia])
    g = np.array([*scn.gravity, 0.0]) * scn.object.mass
    wall = scn.walls[0]
    n_w = np.asarray(wall.normal)
    in_contact = 0
    for _ in range(30):
        q = q0 + rng.uniform(-0.02, 0.02, plant.nq)
        v = rng.uniform(-0.5, 0.5, plant.nq)
        u = rng.uniform(-1.0, 1.0, plant.nu) * plant.command_limit
        ev = plant.evaluate(q, v, u)
        _, ee, obj = planar_kinematics(scn, q, v)
        xdd = ev.qdd[plant.layout.object]

        # independent wall force: f = max(k delta + b delta_dot, 0) n at the contact point
        p_c, v_c, r_c = grasp_point_world(scn, obj, 2)  # contact point = object's right end = grasp point 2
        assert np.allclose(np.asarray(wall.contact_points[0]), scn.object.grasp_points[1])
        delta = (np.asarray(wall.point) - p_c) @ n_w
        fc = np.zeros(3)
        if delta > 0:
            fn = max(wall.stiffness * delta - wall.damping * (v_c @ n_w), 0.0)
            f = fn * n_w
            fc = np.array([f[0], f[1], cross2(r_c, f)])
            in_contact += fn > 0
        np.testing.assert_allclose(ev.contact_force, fc, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(fc).max()))

        # independent RCC force: f = K (p_E2 - p_g2 - d0) + B (v_E2 - v_g2), on the object
        gr = plant.grasps[1]
        assert gr.type == "rcc"
        p_g2, v_g2, _ = grasp_point_world(scn, obj, gr.point)
        f_rcc = (np.asarray(gr.stiffness) * (ee[1][0] - p_g2 - plant.rcc_rest_offsets[1])
                 + np.asarray(gr.damping) * (ee[1][1] - v_g2))
        np.testing.assert_allclose(ev.grasp_forces[1], f_rcc, rtol=1e-9, atol=1e-9 * np.abs(f_rcc).max())

        # the object's equation of motion
        GFe = np.zeros(3)
        terms = [M @ xdd, ev.contact_force, g]
        for i, gs in enumerate(plant.grasps):
            f = np.asarray(ev.grasp_forces[i], float)
            assert f.shape == (2,)
            _, _, r = grasp_point_world(scn, obj, gs.point)
            term = np.array([f[0], f[1], cross2(r, f)])
            terms.append(term)
            GFe += term
        residual = M @ xdd - (ev.contact_force + GFe + g)
        scale = max(np.abs(t).max() for t in terms)
        assert np.abs(residual).max() <= 1e-9 * scale, (residual, scale)
    assert 5 <= in_contact <= 25  # both in and out of contact were exercised


def test_external_wrench_acts_on_object():
    """scenario.external_wrench is F_o, 'other constant wrench on the object': the plant must apply it.

    M xdd = F_c + F_o + G F_e with a non-zero F_o (no walls in contact here).
    """
    raw = impact_dict()
    raw["external_wrench"] = [4.0, -3.0, 1.5]
    scn = scenario_from_dict(raw, source="test")
    plant = Plant(scn)
    F_o = np.array(scn.external_wrench)
    M = np.diag([scn.object.mass, scn.object.mass, scn.object.inertia])
    rng = np.random.default_rng(9)
    q0, _ = plant.initial_state()
    for _ in range(5):
        q = q0 + rng.uniform(-0.02, 0.02, plant.nq)
        v = rng.uniform(-0.5, 0.5, plant.nq)
        u = rng.uniform(-1.0, 1.0, plant.nu) * plant.command_limit
        ev = plant.evaluate(q, v, u)
        assert not ev.contact_force.any()
        _, _, obj = planar_kinematics(scn, q, v)
        GFe = np.zeros(3)
        for i, gs in enumerate(plant.grasps):
            f = ev.grasp_forces[i]
            _, _, r = grasp_point_world(scn, obj, gs.point)
            GFe += (f[0], f[1], cross2(r, f))
        lhs = M @ ev.qdd[plant.layout.object]
        np.testing.assert_allclose(lhs, F_o + GFe, rtol=0, atol=1e-9 * max(np.abs(lhs).max(), np.abs(GFe).max()))


# --------------------------------------------------------------------------
# 5. pivot drift in the reference run
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def impact_result():
    return simulate(scenario_from_dict(impact_dict(), source=str(IMPACT_PATH)))


def test_pivot_drift_in_impact_run(impact_result):
    r = impact_result
    assert r.status == "ok", r.message
    drift = r.signals["constraint_drift"]
    assert len(drift) == r.scenario.simulation.samples + 1 and np.all(np.isfinite(drift))
    assert drift.max() < 1e-6


# --------------------------------------------------------------------------
# 6. the initial state and the spec's numbers
# --------------------------------------------------------------------------
def test_initial_state_matches_spec():
    scn = scenario_from_dict(impact_dict(), source="test")
    plant = Plant(scn)
    q, v = plant.initial_state()
    assert not v.any()
    pin.framesForwardKinematics(plant.model, plant.data, q)
    p_e1 = plant.data.oMf[plant.frames["ee"][0]].translation[:2]
    p_g1 = plant.data.oMf[plant.frames["grasp"][0]].translation[:2]
    p_e2 = plant.data.oMf[plant.frames["ee"][1]].translation[:2]
    np.testing.assert_allclose(p_e1, p_g1, rtol=0, atol=1e-12)
    assert plant.constraint_error(q) < 1e-12
    # the same from the hand-written kinematics
    _, ee, obj = planar_kinematics(scn, q, v)
    np.testing.assert_allclose(ee[0][0], p_e1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(grasp_point_world(scn, obj, 1)[0], ee[0][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(q[plant.layout.object], [0.3960, 0.4274, 0.0], rtol=0, atol=1e-4)
    np.testing.assert_allclose(p_e2, [0.80385, 0.49069], rtol=0, atol=1e-5)
    np.testing.assert_allclose(plant.rcc_rest_offsets[1], [0.107918, 0.063308], rtol=0, atol=1e-6)
    np.testing.assert_allclose(plant.rcc_rest_offsets[1], p_e2 - grasp_point_world(scn, obj, 2)[0], rtol=0, atol=1e-12)
    # tension-free at t = 0: the RCC passes no force and the object stays at rest
    ev = plant.evaluate(q, v, np.zeros(plant.nu))
    np.testing.assert_allclose(ev.grasp_forces[1], 0.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ev.qdd, 0.0, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------
# 7. actuator limits
# --------------------------------------------------------------------------
def test_clip_applies_torque_limits():
    plant = make_plant(impact_dict())
    np.testing.assert_array_equal(plant.command_limit, [100.0, 100.0, 100.0, 100.0])
    u = np.array([150.0, -250.0, 99.0, -100.5])
    np.testing.assert_array_equal(plant.clip(u), [100.0, -100.0, 99.0, -100.0])
    np.testing.assert_array_equal(plant.clip(np.array([1e9, -1e9, 1e9, -1e9])), [100.0, -100.0, 100.0, -100.0])
    inside = np.array([-99.9, 0.0, 42.0, 100.0])
    np.testing.assert_array_equal(plant.clip(inside), inside)


def test_clip_free_flying_base_limits():
    raw = impact_dict()
    raw["base"].update(mode="free_flying", force_limit=200.0, torque_limit=50.0)
    raw["arms"][1]["links"][0]["torque_limit"] = 30.0
    plant = make_plant(raw)
    assert plant.nu == 7  # base (f_x, f_y, n) then the four joints
    u = np.array([300.0, -300.0, 60.0, 101.0, -101.0, 31.0, -29.0])
    np.testing.assert_array_equal(plant.clip(u), [200.0, -200.0, 50.0, 100.0, -100.0, 30.0, -29.0])


def test_the_planar_bushing_is_the_general_bushing_in_closed_form():
    """In the plane the bushing takes its closed form (the relative rotation is an angle); at any state it is the
    general form's gradient of the same potential and the same damper, to rounding."""
    from micbench.scenario.loading import load_scenario

    plant = Plant(load_scenario("scenarios/flexible_object.yaml", ["object.flexible.bushings.0.stiffness=[2.0e4, 3.0e4, 500.0]"]))
    rng = np.random.default_rng(7)
    q0, v0 = plant.initial_state()
    for _ in range(20):
        q, v = q0 + 0.05 * rng.standard_normal(plant.nq), rng.standard_normal(plant.nq)
        pin.computeAllTerms(plant.model, plant.data, q, v)
        pin.updateFramePlacements(plant.model, plant.data)
        for (fa, fb, K, _), (ia, ib) in zip(plant._bushing_terms, plant._bushing_angles):
            closed = plant._bushing_force_planar(fa, fb, K, v, q, ia, ib)
            general = plant._bushing_force(fa, fb, K, v)
            np.testing.assert_allclose(closed, general, rtol=0, atol=1e-9 * np.max(np.abs(general)))
