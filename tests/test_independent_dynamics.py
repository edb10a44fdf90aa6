"""The plant's dynamics against MuJoCo's, built from the scenario's own inputs: an independent check.

For every arm micbench ships (the 6-joint DH arm of ``spatial_impact.yaml``,
``robots/six_dof_arm.urdf`` as ``spatial_urdf_impact.yaml`` mounts it) and
the real robots of ``example-robot-data`` (Panda, UR5, xArm7, Kinova Jaco 2),
two of them on a fixed, a free-flying and a free-floating base, with the
grasped box as a free body (and the two halves of
``spatial_flexible_object.yaml``'s box), in microgravity and under gravity:
at seeded random states the plant's mass matrix H(q), its nonlinear terms
C(q, v) (Coriolis, centrifugal, gravity), its free accelerations (no grasps,
no constraints: H^-1 (tau - C), by micbench's solve and by Pinocchio's ABA,
under zero and random joint torques, and a random base wrench on a
free-flying base) and each end-effector's pose and Jacobian agree with
MuJoCo's within 1e-8 of the matrix's or the vector's norm, and each entry of
H within 1e-8 of sqrt(H_ii H_jj) (so that a wrist's terms count beside a
500 kg base's). A change of 1e-6 in one link's mass, centre of mass or
inertia, in a joint's axis or in a mount, made in MuJoCo's model, fails it.

MuJoCo's model is made without micbench's model builder: :func:`system_urdf`
writes the whole system as one URDF straight from the scenario's fields
(the base's mass and inertia and, for a fixed base, its pose; each arm's
mount; a DH arm's a, alpha, d, theta0, masses, centres of mass and inertias
as links and revolute joints; a URDF arm's own file, its links and joints
copied under the arm's prefix; the object's mass and inertia) and MuJoCo's
own URDF compiler reads it. The fixed joints of a URDF arm, the inertial
frames' rotations and the full inertia tensors are MuJoCo's to interpret.
The compiled engine rebuilds its model from the plant's
(``tests/test_engine.py`` holds the two to 1e-12), so it is checked too.
The benchmark's MJCF (``benchmarks/bench.py: mujoco_mjcf``), written from
the plant's own Pinocchio model, is held to the plant the same way on three
3-D and five planar scenarios (in the plane a free body is MuJoCo's x and y
slides and z hinge: the same coordinates, T = I), so ``micbench bench``
times MuJoCo on the same model.

Conventions, and how they are mapped (:class:`Mapping`):

- A free body (the base, the object, a segment). micbench: a translation
  joint then Pinocchio's spherical ZYX joint, its origin at the body's CM;
  q = (p, yaw, pitch, roll) with R = Rz(yaw) Ry(pitch) Rx(roll), p the CM in
  the world, and v = dq/dt (the Euler angles' rates). MuJoCo: a free joint
  (URDF ``floating``), qpos = (p, quaternion w x y z of R), qvel = (the body
  origin's linear velocity in the world frame, the angular velocity in the
  body frame). The body frame is the CM in both (the URDF's inertial origin
  is zero). States: qpos = (p, quat(R)); qvel = T(q) v with T = I on the
  position rates and omega_body = E(q) (yaw', pitch', roll'),
  E = R^T [e_z, Rz(yaw) e_y, Rz(yaw) Ry(pitch) e_x]. Results: H = T^T M T,
  C = T^T (c + M Tdot v) with Tdot v = R^T Adot(q, v) v (A the world-frame E;
  d(R^T)/dt A v vanishes, being R^T (omega x omega)), and the accelerations
  qdd = T^-1 (qacc - Tdot v). Generalised forces: tau_micbench = T^T
  tau_mujoco; a base wrench (force, moment) at the CM in the world frame is
  micbench's J_b^T (f, n) and MuJoCo's ``xfrc_applied`` on the base body.
- A revolute joint: the same coordinate in both (T = 1).
- Armature, joint damping, friction loss, joint stiffness: micbench's plant
  has none (it leaves a URDF's ``<dynamics damping friction>`` unused); they
  are set to zero in MuJoCo's model, its joint limits and contacts disabled
  (no constraint at all), and its passive forces checked to be zero.
- Joint order: MuJoCo's degrees of freedom are mapped by the joint names
  :func:`system_urdf` gives, onto the plant's layout (base, each arm's joints
  root first, the object's segments).

The real robots' URDF files are used through a copy (:func:`arm_urdf`) that
both micbench and MuJoCo read: links and joints only (no meshes), an
``<inertial>`` of zero mass left out (a massless link), the
joints off the chain from the root to the end-effector link fixed (a gripper's
fingers, locked closed), continuous joints revolute. A scenario naming the
robot (``robot: panda``), read by micbench from the package's own file, is
checked against the same MuJoCo model. Without the package (the robots extra)
those cases are skipped.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from micbench.plant import make_plant
from micbench.plant.model import symmetric_mass_matrix
from micbench.scenario.loading import scenario_from_dict
from micbench.scenario.robots import ROBOTS, ROBOTS_EXTRA

mujoco = pytest.importorskip("mujoco", reason="needs mujoco, in the test extra: pip install -e '.[test]'")

pytestmark = pytest.mark.physics

REPO = Path(__file__).resolve().parents[1]
SPATIAL = REPO / "scenarios" / "spatial"
#: relative to the norm of the matrix or vector compared
TOLERANCE = 1e-8
NEEDS_ROBOTS = f"needs the robots extra: {ROBOTS_EXTRA}"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: the real robots of the scenario loader's catalogue (``robot: NAME``): the URDF file in example-robot-data's robots
#: folder and the default end-effector link
REAL_ROBOTS = {name: (r.urdf, r.ee_link) for name, r in ROBOTS.items()}
SHIPPED = ("dh", "six_dof_urdf")
BASES = ("fixed", "free_flying", "free_floating")
GRAVITY = (0.3, -0.5, -9.81)


def robots_folder():
    """example-robot-data's robots folder (the package has no Python module: found through its metadata), or None."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        return None
    folder = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    return folder if folder.is_dir() else None


# -- the robots' URDF files ----------------------------------------------------------
def _chain(root, ee_link):
    """The joints (elements) from the URDF's root link to ``ee_link``, root first."""
    parent_of = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain, link = [], ee_link
    while link in parent_of:
        joint = parent_of[link]
        chain.append(joint)
        link = joint.find("parent").get("link")
    return chain[::-1]


def arm_urdf(source, ee_link, out):
    """A copy of a robot's URDF that micbench and MuJoCo both read (the module notes); returns ``out``."""
    root = ElementTree.fromstring(Path(source).read_text())
    for child in list(root):
        if child.tag not in ("link", "joint"):
            root.remove(child)
    for link in root.findall("link"):
        for part in list(link):
            if part.tag in ("visual", "collision"):
                link.remove(part)
        inertial = link.find("inertial")
        if inertial is not None and float(inertial.find("mass").get("value")) == 0.0:
            link.remove(inertial)
    on_chain = {id(j) for j in _chain(root, ee_link)}
    for joint in root.findall("joint"):
        if id(joint) not in on_chain and joint.get("type") != "fixed":
            joint.set("type", "fixed")
        elif joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            limit.set("lower", str(-4 * math.pi))
            limit.set("upper", str(4 * math.pi))
    Path(out).write_text(ElementTree.tostring(root, encoding="unicode"))
    return Path(out)


def _moving_joints(urdf_root, ee_link):
    return [j.get("name") for j in _chain(urdf_root, ee_link) if j.get("type") != "fixed"]


# -- the scenarios ------------------------------------------------------------------
def scenario(robot, base, gravity, tmp_path, *, flexible=False, by_name=False):
    """Two arms of ``robot`` on a ``base`` holding the box, gravity ``gravity``, as a Scenario.

    ``dh``: spatial_impact.yaml's arms; ``six_dof_urdf``: spatial_urdf_impact.yaml's; a real robot: its
    :func:`arm_urdf` copy in ``tmp_path`` (``by_name``: ``robot: NAME`` instead). Arm 2's mount is turned by
    (0.3, -0.2, 0.5) rad and a fixed base stands at a pose of its own, so that every rotation of the chain counts.
    ``flexible``: spatial_flexible_object.yaml's two box halves instead of the rigid box.
    """
    source = ("spatial_flexible_object" if flexible else "spatial_urdf_impact" if robot == "six_dof_urdf"
              else "spatial_impact")
    data = yaml.safe_load((SPATIAL / f"{source}.yaml").read_text())
    data["gravity"] = list(gravity)
    data["base"].update(mode=base, pose=[0.1, -0.2, 0.3, 0.2, 0.1, -0.3] if base == "fixed" else [0.0] * 6)
    data["base"]["inertia"] = [80.0, 70.0, 60.0]
    data["arms"][1]["mount"] = [0.5, -0.35, 0.05, 0.3, -0.2, 0.5]
    if robot == "six_dof_urdf":
        for arm in data["arms"]:
            arm["urdf"] = str(REPO / "robots" / "six_dof_arm.urdf")
    elif robot in REAL_ROBOTS:
        folder = robots_folder()
        file, ee = REAL_ROBOTS[robot]
        path = arm_urdf(folder / file, ee, tmp_path / f"{robot}.urdf")
        joints = len(_moving_joints(ElementTree.parse(path).getroot(), ee))
        for arm in data["arms"]:
            arm.pop("dh", None)
            arm.update({"robot": robot} if by_name else {"urdf": str(path), "ee_link": ee})
            arm["q0"] = [0.1 * (k + 1) for k in range(joints)]
    data["object"]["initial"] = {"pose": [1.3, 0.0, 0.0, 0.0, 0.0, 0.0], "velocity": [0.0] * 6}
    data["walls"] = []
    return scenario_from_dict(data, source=f"{robot}_{base}.yaml", root=tmp_path)


# -- MuJoCo's model, from the scenario's inputs ------------------------------------------
def _numbers(values):
    return " ".join(repr(float(x)) for x in values)


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    return f'<origin xyz="{_numbers(xyz)}" rpy="{_numbers(rpy)}"/>'


def _inertial(mass, moments, com=(0.0, 0.0, 0.0)):
    ixx, iyy, izz = moments
    return (f'<inertial>{_origin(com)}<mass value="{float(mass)!r}"/>'
            f'<inertia ixx="{ixx!r}" iyy="{iyy!r}" izz="{izz!r}" ixy="0" ixz="0" iyz="0"/></inertial>')


def _joint(name, kind, parent, child, origin=None, axis=None):
    body = (origin or _origin()) + (f'<axis xyz="{_numbers(axis)}"/><limit effort="1" velocity="1" lower="-10" upper="10"/>'
                                    if axis is not None else "")
    return f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{body}</joint>'


def _pose_origin(pose):
    """A scenario pose (x, y, z, roll, pitch, yaw), R = Rz Ry Rx, is URDF's origin xyz, rpy as it stands."""
    return _origin(pose[:3], pose[3:])


def system_urdf(scn, workdir):
    """The whole system of ``scn`` as one URDF for MuJoCo, from the scenario's fields alone (the module notes).

    Returns
    -------
    text : str
    names : dict
        MuJoCo's joint names: ``"base"`` (a free base's), ``"arms"`` (each arm's moving joints, root first),
        ``"segments"`` (the object's free bodies), and the end-effector links ``"ee"``.
    """
    parts = ['<robot name="system"><mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false" '
             'inertiafromgeom="false" angle="radian"/></mujoco>', '<link name="world"/>']
    names = {"base": None, "arms": [], "segments": [], "ee": []}
    base = scn.base
    if base.mode == "fixed":
        parts += ['<link name="base"/>', _joint("base_weld", "fixed", "world", "base", _pose_origin(base.pose))]
    else:
        parts += [f'<link name="base">{_inertial(base.mass, base.inertia)}</link>',
                  _joint("base_free", "floating", "world", "base")]
        names["base"] = "base_free"
    for a, arm in enumerate(scn.arms, start=1):
        mount = f"mount{a}"  # (not arm{a}_...: a URDF arm's own names are those)
        parts += [f'<link name="{mount}"/>', _joint(f"mount{a}_weld", "fixed", "base", mount, _pose_origin(arm.mount))]
        if arm.dh is not None:
            # joint i turns about its own z; the next joint's frame is Rz(theta0) Tz(d) Tx(a) Rx(alpha) from joint i's
            # (after its rotation): URDF's origin xyz = (a cos theta0, a sin theta0, d), rpy = (alpha, 0, theta0)
            parent, origin, joints = mount, _origin(), []
            for i, k in enumerate(arm.dh, start=1):
                link = f"arm{a}_link{i}"
                parts += [f'<link name="{link}">{_inertial(k.mass, k.inertia, k.com)}</link>',
                          _joint(f"arm{a}_joint{i}", "revolute", parent, link, origin, (0.0, 0.0, 1.0))]
                joints.append(f"arm{a}_joint{i}")
                parent = link
                origin = _origin((k.a * math.cos(k.theta0), k.a * math.sin(k.theta0), k.d), (k.alpha, 0.0, k.theta0))
            parts += [f'<link name="arm{a}_ee"/>', _joint(f"arm{a}_ee_weld", "fixed", parent, f"arm{a}_ee", origin)]
            names["ee"].append(f"arm{a}_ee")
        else:
            if arm.urdf is not None:
                path, ee = scn.urdf_path(arm), arm.ee_link
            else:  # (robot: NAME)
                path, ee = robots_folder() / REAL_ROBOTS[arm.robot][0], arm.ee_link or REAL_ROBOTS[arm.robot][1]
            root = ElementTree.fromstring(arm_urdf(path, ee, Path(workdir) / f"mujoco_arm{a}.urdf").read_text())
            children = {j.find("child").get("link") for j in root.findall("joint")}
            (top,) = [k.get("name") for k in root.findall("link") if k.get("name") not in children]
            for element in root:
                element.set("name", f"arm{a}_{element.get('name')}")
                for end in ("parent", "child"):
                    if element.find(end) is not None:
                        element.find(end).set("link", f"arm{a}_{element.find(end).get('link')}")
                parts.append(ElementTree.tostring(element, encoding="unicode"))
            parts.append(_joint(f"arm{a}_root_weld", "fixed", mount, f"arm{a}_{top}"))
            joints = _moving_joints(root, f"arm{a}_{ee}")
            names["ee"].append(f"arm{a}_{ee}")
        names["arms"].append(joints)
    obj = scn.object
    bodies = ([("object", obj.mass, obj.inertia)] if obj.flexible is None
              else [(f"segment{k}", s.mass, s.inertia) for k, s in enumerate(obj.flexible.segments, start=1)])
    for name, mass, inertia in bodies:
        parts += [f'<link name="{name}">{_inertial(mass, inertia)}</link>', _joint(f"{name}_free", "floating", "world", name)]
        names["segments"].append(f"{name}_free")
    return "".join(parts) + "</robot>", names


def mujoco_model(scn, gravity, workdir):
    """MuJoCo's model of ``scn`` (:func:`system_urdf`), no constraint and no passive force, and its joint names."""
    text, names = system_urdf(scn, workdir)
    m = mujoco.MjModel.from_xml_string(text)
    m.opt.gravity[:] = gravity
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    m.dof_damping[:] = 0.0
    m.dof_armature[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    m.jnt_stiffness[:] = 0.0
    return m, names


# -- the maps between the two ----------------------------------------------------------
def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _quat_mul(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def euler_quaternion(yaw, pitch, roll):
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    qy = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])
    qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0])
    return _quat_mul(_quat_mul(qz, qy), qx)


def euler_terms(yaw, pitch, roll, rates):
    """R, E (omega_body = E (yaw', pitch', roll')) and Tdot v's angular part R^T Adot v, for R = Rz Ry Rx."""
    R = _rz(yaw) @ _ry(pitch) @ _rx(roll)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    A = np.column_stack([(0.0, 0.0, 1.0), (-sy, cy, 0.0), (cy * cp, sy * cp, -sp)])  # omega_world = A rates
    yd, pd, rd = rates
    a2_dot = np.array([-cy, -sy, 0.0]) * yd
    a3_dot = np.array([-sy * cp * yd - cy * sp * pd, cy * cp * yd - sy * sp * pd, -cp * pd])
    return R, R.T @ A, R.T @ (a2_dot * pd + a3_dot * rd)


class Mapping:
    """States and results between the plant's coordinates and MuJoCo's (the module notes).

    ``pairs``: (kind, the plant's indices, MuJoCo's joint name) per joint: ``"free"`` for a free body (6 plant
    coordinates; MuJoCo's free joint, 7 qpos and 6 dofs), ``"scalar"`` for a revolute or prismatic joint (one
    coordinate in both). ``blocks`` holds them with MuJoCo's qpos and dof addresses.
    """

    def __init__(self, plant, m, pairs):
        self.blocks = []
        for kind, idx, name in pairs:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            assert j >= 0, name
            types = (mujoco.mjtJoint.mjJNT_FREE,) if kind == "free" else (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
            assert int(m.jnt_type[j]) in [int(t) for t in types], name
            self.blocks.append((kind, np.asarray(idx), int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])))
        covered = np.concatenate([b[1] for b in self.blocks])
        assert sorted(covered) == list(range(plant.model.nv)) and m.nv == plant.model.nv  # every coordinate, once
        self.nq, self.nv = m.nq, m.nv

    def state(self, q, v):
        """MuJoCo's (qpos, qvel), T (qvel = T v) and Tdot v at the plant's (q, v)."""
        qpos, T, Tdv = np.zeros(self.nq), np.zeros((self.nv, self.nv)), np.zeros(self.nv)
        for kind, idx, qa, da in self.blocks:
            if kind == "scalar":
                qpos[qa] = q[idx[0]]
                T[da, idx[0]] = 1.0
                continue
            yaw, pitch, roll = q[idx[3:]]
            _, E, angular = euler_terms(yaw, pitch, roll, v[idx[3:]])
            qpos[qa:qa + 3] = q[idx[:3]]
            qpos[qa + 3:qa + 7] = euler_quaternion(yaw, pitch, roll)
            T[da:da + 3, idx[:3]] = np.eye(3)
            T[da + 3:da + 6, idx[3:]] = E
            Tdv[da + 3:da + 6] = angular
        return qpos, T @ v, T, Tdv

    def forces(self, tau):
        """MuJoCo's qfrc_applied of the plant's generalised forces on its scalar joints (a free body's are a wrench)."""
        out = np.zeros(self.nv)
        for kind, idx, _, da in self.blocks:
            if kind == "scalar":
                out[da] = tau[idx[0]]
        return out


def mujoco_mass_matrix(m, d):
    """MuJoCo's M at the state of ``d`` (after mj_forward), column by column (mj_mulM: one signature in every 3.x)."""
    M = np.zeros((m.nv, m.nv))
    e, col = np.zeros(m.nv), np.zeros(m.nv)
    for i in range(m.nv):
        e[:] = 0.0
        e[i] = 1.0
        mujoco.mj_mulM(m, d, col, e)
        M[:, i] = col
    return M


def relative(a, b):
    """||a - b|| / ||a|| (Frobenius for matrices)."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(a))


def entrywise(H, M):
    """max |H_ij - M_ij| / sqrt(H_ii H_jj): each entry against its own scale (|H_ij| <= sqrt(H_ii H_jj) for a mass
    matrix), blind to units, so a light wrist counts as much as a 500 kg base."""
    scale = np.sqrt(np.diag(H))
    return float(np.max(np.abs(H - M) / np.outer(scale, scale)))


# -- the comparison ------------------------------------------------------------------------
def random_state(plant, rng):
    """q: joints uniform in (-pi, pi); a 3-D free body's position in (-1, 1) m, yaw and roll in (-pi, pi), pitch in
    (-1.2, 1.2) rad (away from the Euler angles' singularity); a planar one's x, y in (-1, 1) m; v: standard normal."""
    L = plant.layout
    q = rng.uniform(-np.pi, np.pi, plant.model.nq)
    for idx in ([L.base] if len(L.base) else []) + list(L.segments):
        if len(idx) == 6:
            q[idx[:3]] = rng.uniform(-1.0, 1.0, 3)
            q[idx[4]] = rng.uniform(-1.2, 1.2)
        else:
            q[idx[:2]] = rng.uniform(-1.0, 1.0, 2)
    return q, rng.standard_normal(plant.model.nv)


def compare(plant, m, pairs, *, ee_bodies=(), base_body=None, states=3, seed=0):
    """The worst relative differences between the plant and MuJoCo's model ``m`` over ``states`` random states.

    ``pairs`` maps the coordinates (:class:`Mapping`); ``ee_bodies`` are MuJoCo's bodies of the plant's end-effector
    frames, in order; ``base_body`` the free-flying base's, where a random wrench is applied.

    Returns
    -------
    dict
        ``M``, ``C``, ``qdd`` (micbench's solve), ``aba`` (Pinocchio's ABA on the plant's model), ``ee`` (the
        end-effectors' positions and rotation matrices), ``J`` (their LOCAL_WORLD_ALIGNED Jacobians, MuJoCo's
        ``mj_jacBody`` mapped by T): :func:`relative`; ``M_entries``: :func:`entrywise`.
    """
    model, data, scn = plant.model, plant.data, plant.scenario
    d = mujoco.MjData(m)
    mapping = Mapping(plant, m, pairs)
    L = plant.layout
    joints = np.concatenate(L.arms)
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(("M", "M_entries", "C", "qdd", "aba", "ee", "J"), 0.0)
    for _ in range(states):
        q, v = random_state(plant, rng)
        plant.prepare(q, v)  # (the plant's own evaluation: computeAllTerms and the frames, into plant.data)
        H, C = symmetric_mass_matrix(data.M), data.nle.copy()
        qpos, qvel, T, Tdv = mapping.state(q, v)
        d.qpos[:], d.qvel[:] = qpos, qvel
        for torques in (False, True):
            tau, wrench = np.zeros(model.nv), np.zeros(6)
            if torques:
                tau[joints] = rng.uniform(-20.0, 20.0, len(joints))
                if scn.base.mode == "free_flying" and len(L.base) == 3:  # (the plane: the base's own coordinates)
                    tau[L.base] = rng.uniform(-50.0, 50.0, 3)
                elif scn.base.mode == "free_flying":  # the plant's command: a wrench at the base CM, world frame
                    wrench = rng.uniform(-50.0, 50.0, 6)
                    Jb = pin.getFrameJacobian(model, data, plant.frames["base"], _LWA)
                    tau[L.base] += Jb[:, L.base].T @ wrench
            d.qfrc_applied[:] = mapping.forces(tau)
            d.xfrc_applied[:] = 0.0
            if base_body is not None:
                d.xfrc_applied[base_body] = wrench
            mujoco.mj_forward(m, d)
            assert not d.qfrc_passive.any() and not d.qfrc_constraint.any() and d.nefc == 0
            Mj = mujoco_mass_matrix(m, d)
            qdd = np.linalg.solve(H, tau - C)  # the plant's own solve without grasps (Plant._qdd)
            qdd_mj = np.linalg.solve(T, d.qacc - Tdv)
            worst["qdd"] = max(worst["qdd"], relative(qdd, qdd_mj))
            worst["aba"] = max(worst["aba"], relative(pin.aba(model, model.createData(), q, v, tau), qdd_mj))
        worst["M"] = max(worst["M"], relative(H, T.T @ Mj @ T))
        worst["M_entries"] = max(worst["M_entries"], entrywise(H, T.T @ Mj @ T))
        worst["C"] = max(worst["C"], relative(C, T.T @ (d.qfrc_bias + Mj @ Tdv)))
        for fid, body in zip(plant.frames["ee"] if len(ee_bodies) else (), ee_bodies, strict=True):
            placement = data.oMf[fid]
            pose = np.concatenate([placement.translation, placement.rotation.ravel()])
            worst["ee"] = max(worst["ee"], relative(pose, np.concatenate([d.xpos[body], d.xmat[body]])))
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacBody(m, d, jacp, jacr, body)
            J = pin.getFrameJacobian(model, data, fid, _LWA)
            worst["J"] = max(worst["J"], relative(J, np.vstack([jacp, jacr]) @ T))
    return worst


def check_scenario(scn, gravity, workdir, *, perturb=None, **options):
    """:func:`compare` of the plant of ``scn`` with MuJoCo's reading of :func:`system_urdf` (``perturb(m)`` changes
    MuJoCo's model first: the test that the check can fail)."""
    plant = make_plant(scn)
    m, names = mujoco_model(scn, gravity, workdir)
    if perturb is not None:
        perturb(m)
    L = plant.layout
    pairs = [("free", L.base, names["base"])] if names["base"] is not None else []
    assert len(names["arms"]) == len(L.arms)
    for idx, joints in zip(L.arms, names["arms"], strict=True):
        assert len(idx) == len(joints), (idx, joints)
        pairs += [("scalar", [i], name) for i, name in zip(idx, joints)]
    pairs += [("free", idx, name) for idx, name in zip(L.segments, names["segments"], strict=True)]
    ee = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names["ee"]]
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base") if names["base"] is not None else None
    return compare(plant, m, pairs, ee_bodies=ee, base_body=base, **options)


def check_mjcf(scn):
    """:func:`compare` of the plant of ``scn`` with MuJoCo's reading of the benchmark's MJCF of the plant's own model
    (``benchmarks/bench.py: mujoco_mjcf``): a translation joint and its spherical ZYX joint are one free joint, every
    other joint one scalar joint of the same name."""
    from benchmarks.bench import mujoco_mjcf

    plant = make_plant(scn)
    model = plant.model
    m = mujoco.MjModel.from_xml_string(mujoco_mjcf(model))
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    pairs, base = [], None
    for j in range(1, model.njoints):
        kind, jm = model.joints[j].shortname(), model.joints[j]
        if kind == "JointModelTranslation":
            continue
        if kind == "JointModelSphericalZYX":
            translation = model.joints[model.parents[j]]
            pairs.append(("free", [*range(translation.idx_v, translation.idx_v + 3), *range(jm.idx_v, jm.idx_v + 3)],
                          model.names[j]))
            if model.names[j] == "base_orientation":
                base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.names[j])
        else:
            pairs.append(("scalar", [jm.idx_v], model.names[j]))
    return compare(plant, m, pairs, base_body=base)


CASES = ([(robot, base, g) for robot in SHIPPED for base in BASES for g in ("zero", "gravity")]
         + [(robot, base, "gravity") for robot in REAL_ROBOTS for base in BASES])


def _gravity(which):
    return (0.0, 0.0, 0.0) if which == "zero" else GRAVITY


def _needs_robots(robot):
    if robot in REAL_ROBOTS and robots_folder() is None:
        pytest.skip(NEEDS_ROBOTS)


@pytest.mark.parametrize("robot, base, gravity", CASES, ids=lambda x: str(x))
def test_the_plant_is_mujocos_system(robot, base, gravity, tmp_path):
    """H, C, the free accelerations and the end-effectors' poses and Jacobians: MuJoCo's, within 1e-8 relative."""
    _needs_robots(robot)
    g = _gravity(gravity)
    worst = check_scenario(scenario(robot, base, g, tmp_path), g, tmp_path)
    assert max(worst.values()) < TOLERANCE, worst


def test_the_flexible_objects_segments_are_free_bodies_as_in_mujoco(tmp_path):
    """spatial_flexible_object.yaml's two box halves are free bodies of their own; its bushings are forces, outside
    H and C (tests/test_plant.py checks them against their potential)."""
    worst = check_scenario(scenario("dh", "free_flying", GRAVITY, tmp_path, flexible=True), GRAVITY, tmp_path)
    assert max(worst.values()) < TOLERANCE, worst


@pytest.mark.parametrize("robot", list(REAL_ROBOTS))
def test_a_robot_named_in_the_scenario_is_its_urdf(robot, tmp_path):
    """``robot: NAME`` (micbench reads the package's file itself, locking the joints off the chain) is the system of
    the robot's URDF file in MuJoCo (read through :func:`arm_urdf`)."""
    _needs_robots(robot)
    scn = scenario(robot, "free_floating", GRAVITY, tmp_path, by_name=True)
    worst = check_scenario(scn, GRAVITY, tmp_path)
    assert max(worst.values()) < TOLERANCE, worst


def _perturbation(change):
    def perturb(m):
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "arm1_link3")
        if change == "mass":
            m.body_mass[body] *= 1 + 1e-6
        elif change == "com":
            m.body_ipos[body, 0] += 1e-6
        elif change == "inertia":
            m.body_inertia[body] *= 1 + 1e-6
        elif change == "axis":
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "arm1_joint3")
            m.jnt_axis[j] = [1e-6, 0.0, 1.0]
            m.jnt_axis[j] /= np.linalg.norm(m.jnt_axis[j])
        else:
            m.body_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "mount2"), 2] += 1e-6

    return perturb


@pytest.mark.parametrize("base", ["fixed", "free_floating"])
@pytest.mark.parametrize("change", ["mass", "com", "inertia", "axis", "mount"])
def test_the_check_sees_a_one_in_a_million_change(change, base, tmp_path):
    """Each of one link's mass, centre of mass and inertia, one joint's axis and one arm's mount, changed by 1e-6
    (relative, or 1e-6 m and rad) in MuJoCo's model, takes the comparison beyond the tolerance: the check can fail.
    (A fixed base's arm moved by 1e-6 m has the same H and C: the end-effector's pose sees it.)"""
    scn = scenario("dh", base, GRAVITY, tmp_path)
    assert max(check_scenario(scn, GRAVITY, tmp_path).values()) < TOLERANCE
    worst = check_scenario(scn, GRAVITY, tmp_path, perturb=_perturbation(change))
    assert max(worst.values()) > TOLERANCE, worst


PLANAR = ["impact", "free_floating", "free_flyer_impact", "flexible_object", "momentum_source"]


@pytest.mark.parametrize("name", ["spatial/spatial_impact", "spatial/spatial_urdf_impact", "spatial/spatial_free_motion",
                                  *PLANAR])
def test_the_benchmarks_mjcf_is_the_plants_system(name):
    """The MJCF that ``micbench bench`` times MuJoCo on, written from the plant's own Pinocchio model, is the plant's
    system in MuJoCo (H, C, free accelerations, 1e-8): so the benchmark times the same model. In the plane a free body
    is MuJoCo's x and y slides and z hinge in one body (no map: the same coordinates); the planar arms are the 3-D
    DH arms with alpha = d = 0 (tests/test_spatial_arms.py), which the tests above hold to MuJoCo's reading of the
    scenario."""
    from micbench.scenario.loading import load_scenario

    worst = check_mjcf(load_scenario(REPO / "scenarios" / f"{name}.yaml"))
    assert max(worst.values()) < TOLERANCE, worst


def test_the_benchmark_reports_mujocos_step():
    """``micbench bench``'s reference: MuJoCo's step and micbench's evaluations of the same model, each timed."""
    from benchmarks.bench import mujoco_reference

    ref = mujoco_reference(steps=20, repeats=1)
    assert ref["available"] and ref["dof"] == 24 and ref["timestep"] == 0.001
    assert all(ref[k] > 0 for k in ("mj_forward", "mj_step_rk4", "mj_step_euler", "open_chain", "plant"))


def test_a_free_bodys_velocity_map_is_the_euler_rates_derivative():
    """The map's own check: E's columns are the body-frame angular velocity of each Euler rate, by differencing R,
    and Tdot v is E's time derivative along the motion (central differences, to 1e-7)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        angles, rates = rng.uniform(-1.2, 1.2, 3), rng.standard_normal(3)
        R, E, Tdv = euler_terms(*angles, rates)
        h = 1e-6
        Rp = euler_terms(*(angles + h * rates), rates)[0]
        Rm = euler_terms(*(angles - h * rates), rates)[0]
        W = R.T @ (Rp - Rm) / (2 * h)  # [omega_body]x
        np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], E @ rates, atol=1e-7)
        Ep = euler_terms(*(angles + h * rates), rates)[1]
        Em = euler_terms(*(angles - h * rates), rates)[1]
        np.testing.assert_allclose((Ep - Em) / (2 * h) @ rates, Tdv, atol=1e-7)
        q = euler_quaternion(*angles)
        Rq = np.zeros(9)
        mujoco.mju_quat2Mat(Rq, q)
        np.testing.assert_allclose(Rq.reshape(3, 3), R, atol=1e-15)
