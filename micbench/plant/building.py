"""Building blocks of the 3-D plant: spatial arms, a free object, exact grasps.

So far:

- revolute arms from DH parameters or from a URDF file (each function adds
  one arm to a Pinocchio model and returns its joints and end-effector
  frame);
- a free-flying body;
- exact pivot (spherical) and rigid (weld) grasps with Baumgarte
  stabilisation and Pinocchio's KKT solve;
- a fourth-order Runge-Kutta-Munthe-Kaas step for configurations on a Lie
  group (free-flyers).

The spatial plant, scenarios and controllers will be built on them.
``tests/test_spatial_arms.py`` checks them against the planar plant:

- with alpha = d = theta_0 = 0 the arms have its mass matrix, nonlinear
  terms and end-effector Jacobian, to rounding;
- the welded arm-object system of ``rigid_impact.yaml`` has its
  accelerations to 1e-9 and stays in the plane;
- 3-D arms holding an object by two pivots, on a fixed or floating base,
  conserve energy to 1e-6 and momentum to 1e-8 over 1 s;
- the integrator converges at fourth order.

Denavit-Hartenberg convention (standard, distal): joint i turns about its own
z axis; the next joint's frame is reached by

    Rz(theta_0,i) Tz(d_i) Tx(a_i) Rx(alpha_i)

from joint i's frame (after its rotation q_i). The link's centre of mass and
principal inertia are given in joint i's frame. After the last link that
transform places the end-effector frame.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError, one_line, shown
from micbench.scenario.fields import MAX_MODEL_BYTES, checked, nonnegative, positive, principal_moments, real, vector
from micbench.scenario.reading import read_text_file

__all__ = ["new_model", "DHLink", "dh_transform", "add_dh_arm", "add_urdf_arm", "check_urdf_values", "add_free_body", "Grasp", "grasp_rows", "grasp_violation",
           "independent_rows", "constrained_acceleration", "rkmk4_step"]


def new_model(gravity=(0.0, 0.0, 0.0)):
    """An empty Pinocchio model with the given gravity (microgravity by default; Pinocchio's own default is -9.81 z)."""
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
    return model


@dataclass(frozen=True)
class DHLink:
    """One revolute joint and its link, in the DH convention of the module notes.

    Attributes
    ----------
    a, alpha, d, theta0 : float
        m, rad, m, rad.
    mass : float
        kg.
    com : tuple of 3 float
        Centre of mass in joint i's frame (m).
    inertia : tuple of 3 float
        Principal moments about the centre of mass, along joint i's axes (kg m^2).
    torque_limit : float
        N m.
    """

    a: float
    alpha: float
    d: float
    theta0: float
    mass: float
    com: tuple
    inertia: tuple
    torque_limit: float


def dh_transform(a, alpha, d, theta0):
    """``Rz(theta0) Tz(d) Tx(a) Rx(alpha)`` as a ``pin.SE3``."""
    rz = pin.SE3(pin.utils.rotate("z", theta0), np.zeros(3))
    tz = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
    tx = pin.SE3(np.eye(3), np.array([a, 0.0, 0.0]))
    rx = pin.SE3(pin.utils.rotate("x", alpha), np.zeros(3))
    return rz * tz * tx * rx


def add_dh_arm(model, parent_joint, mount, links, prefix):
    """Append a revolute chain to ``model`` (in place).

    Parameters
    ----------
    model : pinocchio.Model
    parent_joint : int
        The joint the arm is mounted on (0: the universe, a fixed base).
    mount : pinocchio.SE3
        The first joint's placement in ``parent_joint``'s frame.
    links : sequence of DHLink
    prefix : str
        Names: ``<prefix>_joint<i>``, ``<prefix>_link<i>``, ``<prefix>_ee``.

    Returns
    -------
    joints : list of int
    ee_frame : int
    """
    joints = []
    parent, placement = parent_joint, mount
    for i, link in enumerate(links, start=1):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"{prefix}_joint{i}")
        inertia = pin.Inertia(float(link.mass), np.asarray(link.com, float), np.diag(np.asarray(link.inertia, float)))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame(f"{prefix}_link{i}", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        model.effortLimit[model.joints[jid].idx_v] = float(link.torque_limit)
        joints.append(jid)
        parent, placement = jid, dh_transform(link.a, link.alpha, link.d, link.theta0)
    ee = model.addFrame(pin.Frame(f"{prefix}_ee", parent, 0, placement, pin.FrameType.OP_FRAME))
    return joints, ee


def add_urdf_arm(model, urdf_path, parent_frame, mount, ee_link, prefix):
    """A new model: ``model`` with the arm of a URDF file appended at ``parent_frame`` (Pinocchio's parser).

    Parameters
    ----------
    model : pinocchio.Model
    urdf_path : str or Path
    parent_frame : int
        The frame of ``model`` the URDF's root is fixed to.
    mount : pinocchio.SE3
        The root's placement in that frame.
    ee_link : str
        The URDF link whose frame is the end-effector.
    prefix : str
        Prepended to every joint and frame name of the arm (``<prefix>_<name>``).

    Returns
    -------
    model : pinocchio.Model
        The combined model (Pinocchio returns a new one).
    joints : list of int
        The arm's joints, root first, in the combined model.
    ee_frame : int

    Notes
    -----
    The arm is the chain of joints from the URDF's root to ``ee_link``.
    Joints off that chain (a gripper's fingers, prismatic or revolute) are
    locked at zero (or at the limit nearest it): their links become fixed
    mass on the chain, as the hand's own fixed links are. A ``continuous``
    joint (unbounded: Pinocchio would make it a unit-circle joint of two
    coordinates) is read as a revolute joint without position limits, the
    same kinematics and dynamics on one angle. The position limits are the
    model's ``lowerPositionLimit`` and ``upperPositionLimit`` (infinite for
    a continuous joint); the torque limits its ``effortLimit``.

    Raises
    ------
    ScenarioError
        When the file cannot be parsed, has a value outside the scenario
        fields' bounds (:func:`check_urdf_values`), draws any complaint from
        the URDF parser, has a joint on the chain that is not revolute, or has
        no link ``ee_link``.
    """
    # checked here first: UTF-8 XML whose root is <robot> (urdfdom would print its own parse errors, lines of them,
    # straight to the terminal before failing)
    text = read_text_file(urdf_path, what="URDF file", max_bytes=MAX_MODEL_BYTES)
    try:
        root = ElementTree.fromstring(text)
    except (ElementTree.ParseError, ValueError, RecursionError) as exc:
        raise ScenarioError(f"not a URDF file: not well-formed XML ({str(exc).splitlines()[0][:100]})", source=str(urdf_path)) from None
    if root.tag != "robot":
        raise ScenarioError(f"not a URDF file: its root element is <{root.tag[:40]}>, not <robot>", source=str(urdf_path))
    check_urdf_values(root, source=str(urdf_path))
    # continuous joints as revolute ones (their limits, which URDF ignores for them, made infinite below)
    continuous = [j.get("name") for j in root.findall("joint") if j.get("type") == "continuous"]
    xml = None
    if continuous:
        for joint in root.findall("joint"):
            if joint.get("type") == "continuous":
                joint.set("type", "revolute")
                limit = joint.find("limit")
                if limit is None:
                    limit = ElementTree.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
                limit.set("lower", "-3.141592653589793")
                limit.set("upper", "3.141592653589793")
        xml = ElementTree.tostring(root, encoding="unicode")

    # urdfdom writes its diagnostics to the process's stderr: they are caught here, and any of them is the reason
    # (it reports a value it cannot read and goes on without it: a link whose mass is "nan" would load massless)
    with tempfile.TemporaryFile() as caught:
        saved = os.dup(2)
        try:
            os.dup2(caught.fileno(), 2)
            try:
                arm = pin.buildModelFromUrdf(str(urdf_path)) if xml is None else pin.buildModelFromXML(xml)
                error = None
            except (RuntimeError, ValueError) as exc:
                error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        said = [line.strip() for line in caught.read().decode(errors="replace").splitlines() if line.strip()]
    if error is not None or said:
        raise _parser_complaint(said, error, source=str(urdf_path))
    if not arm.existFrame(ee_link):
        raise ScenarioError(f"has no link {ee_link!r} for the end-effector", source=str(urdf_path))
    # the chain from the root to the end-effector; every other joint locked (a gripper's fingers)
    chain, j = set(), arm.frames[arm.getFrameId(ee_link)].parentJoint
    while j > 0:
        chain.add(j)
        j = arm.parents[j]
    locked = [j for j in range(1, arm.njoints) if j not in chain]
    if locked:
        q_lock = np.zeros(arm.nq)
        for j in locked:
            a, n = arm.joints[j].idx_q, arm.joints[j].nq
            q_lock[a:a + n] = np.clip(0.0, arm.lowerPositionLimit[a:a + n], arm.upperPositionLimit[a:a + n])
        arm = pin.buildReducedModel(arm, locked, q_lock)
    for j in range(1, arm.njoints):
        if arm.joints[j].shortname() not in ("JointModelRZ", "JointModelRX", "JointModelRY", "JointModelRevoluteUnaligned"):
            raise ScenarioError(f"joint {arm.names[j]!r} is {arm.joints[j].shortname()}; micbench arms are revolute chains",
                                source=str(urdf_path))
    for name in continuous:
        if arm.existJointName(name):
            i = arm.joints[arm.getJointId(name)].idx_q
            lower, upper = arm.lowerPositionLimit.copy(), arm.upperPositionLimit.copy()
            lower[i], upper[i] = -np.inf, np.inf
            arm.lowerPositionLimit, arm.upperPositionLimit = lower, upper
    for j in range(1, arm.njoints):
        arm.names[j] = f"{prefix}_{arm.names[j]}"
    for f in arm.frames:
        f.name = f"{prefix}_{f.name}"
    combined = pin.appendModel(model, arm, parent_frame, mount)
    combined.gravity = model.gravity  # appendModel takes the URDF model's default (Earth) gravity
    joints = [combined.getJointId(arm.names[j]) for j in range(1, arm.njoints)]
    return combined, joints, combined.getFrameId(f"{prefix}_{ee_link}")


#: the joint types whose <limit effort> is the torque limit of an arm's joint (a DH link's torque_limit)
_MOVING = ("revolute", "continuous", "prismatic", "planar", "floating")


def check_urdf_values(root, *, source):
    """Every number of a URDF that reaches the dynamics, held to the bounds of the scenario field it stands for.

    Read from the XML (``root``, the ``<robot>`` element) before the URDF
    parser sees it, so that the error names the element:
    ``robots/x.urdf: link 'forearm': inertial mass: must be a positive number (finite), got nan``.

    - ``<inertial>``: ``<mass value>`` a positive number (a DH link's
      ``mass``; a massless link leaves ``<inertial>`` out, or writes mass 0
      with a zero tensor, as real robots' files do); ``<inertia>``'s six
      entries finite, and its principal moments (the tensor's eigenvalues)
      those of a DH link's ``inertia``: positive, each at most the sum of the
      other two;
    - every ``<origin>`` (a joint's, an inertial's, a visual's or a
      collision's): ``xyz`` and ``rpy`` three finite numbers of size at most
      ``MAX_MAGNITUDE`` (a DH link's lengths, angles and centre of mass);
    - a joint's ``<axis xyz>``: three such numbers, not all zero on a
      moving joint;
    - a joint's ``<limit>``: ``effort`` a positive number on a moving joint
      (a DH link's ``torque_limit``), ``velocity`` a number >= 0, ``lower``
      and ``upper`` finite; ``<dynamics damping friction>`` numbers >= 0.

    Raises
    ------
    ScenarioError
        One line: the file, the element (``link 'name'`` or ``joint 'name'``
        and the attribute) and what is allowed.
    """
    for link in root.findall("link"):  # (the parser reads the <robot>'s own children only)
        element = f"link {shown(link.get('name'), 60)}"
        for part in link:
            for origin in part.findall("origin"):
                _check_origin(origin, source=source, field=f"{element}: {part.tag} origin")
        for inertial in link.findall("inertial"):
            mass = inertial.find("mass")
            if mass is None:
                raise ScenarioError('inertial: has no <mass value="..."/>; a massless link leaves <inertial> out',
                                    source=source, field=element)
            value = _attribute_number(mass, "value", source=source, field=f"{element}: inertial mass")
            inertia = inertial.find("inertia")
            if inertia is None:
                checked(positive, value, source=source, field=f"{element}: inertial mass")
                raise ScenarioError('inertial: has no <inertia ixx=... ixy=... ixz=... iyy=... iyz=... izz=.../>',
                                    source=source, field=element)
            entries = {}
            for name in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                where = f"{element}: inertial inertia {name}"
                entries[name] = checked(real, _attribute_number(inertia, name, source=source, field=where), source=source, field=where)
            if value == 0.0 and not any(entries.values()):
                continue  # a massless link written out (mass 0, a zero tensor), as real robots' files write their frames
            checked(positive, value, source=source, field=f"{element}: inertial mass")
            tensor = np.array([[entries["ixx"], entries["ixy"], entries["ixz"]],
                               [entries["ixy"], entries["iyy"], entries["iyz"]],
                               [entries["ixz"], entries["iyz"], entries["izz"]]])
            # the principal moments are the eigenvalues of the (symmetric) tensor: a DH link's rule applies to them
            moments = tuple(float(m) for m in np.linalg.eigvalsh(tensor))
            checked(principal_moments, moments, source=source, field=f"{element}: inertial inertia's principal moments (eigenvalues)")
    for joint in root.findall("joint"):
        element = f"joint {shown(joint.get('name'), 60)}"
        for origin in joint.findall("origin"):
            _check_origin(origin, source=source, field=f"{element}: origin")
        moving = joint.get("type") in _MOVING
        for axis in joint.findall("axis"):
            where = f"{element}: axis xyz"
            xyz = checked(vector(3), _attribute_numbers(axis, "xyz", source=source, field=where), source=source, field=where)
            if moving and math.sqrt(sum(c * c for c in xyz)) < 1e-12:  # (a fixed joint's axis means nothing: real files write 0 0 0)
                raise ScenarioError(f"must be a non-zero vector, got {list(xyz)}", source=source, field=where)
        for limit in joint.findall("limit"):
            for name, parser in (("effort", positive if moving else nonnegative), ("velocity", nonnegative),
                                 ("lower", real), ("upper", real)):
                if limit.get(name) is not None:
                    where = f"{element}: limit {name}"
                    checked(parser, _attribute_number(limit, name, source=source, field=where), source=source, field=where)
        for dynamics in joint.findall("dynamics"):
            for name in ("damping", "friction"):
                if dynamics.get(name) is not None:
                    where = f"{element}: dynamics {name}"
                    checked(nonnegative, _attribute_number(dynamics, name, source=source, field=where), source=source, field=where)


def _check_origin(origin, *, source, field):
    for name in ("xyz", "rpy"):
        if origin.get(name) is not None:  # (either may be left out: zero)
            checked(vector(3), _attribute_numbers(origin, name, source=source, field=f"{field} {name}"), source=source,
                    field=f"{field} {name}")


def _attribute_number(element, name, *, source, field):
    """An XML attribute holding one number, as a float (a word that is not one is returned as it is, for the field's
    parser to refuse by name)."""
    raw = element.get(name)
    if raw is None:
        raise ScenarioError(f"is missing (<{element.tag} {name}=\"...\"/>)", source=source, field=field)
    words = raw.split()
    if len(words) != 1:
        raise ScenarioError(f"must be one number, got {shown(raw, 40)}", source=source, field=field)
    return _word_number(words[0])


def _attribute_numbers(element, name, *, source, field):
    """An XML attribute holding numbers separated by spaces, as a list of floats (a word that is not a number kept)."""
    return [_word_number(w) for w in element.get(name, "").split()]


def _word_number(word):
    try:
        return float(word)
    except ValueError:
        return word


#: the URDF parser's way of naming the element it complains about: "... for Link [forearm]", "joint [elbow]: ..."
_NAMED_ELEMENT = re.compile(r"\b(link|joint)\s*\[([^\]]*)\]", re.IGNORECASE)


def _parser_complaint(said, error, *, source):
    """The URDF parser's diagnostics (``said``, lines of its stderr) or its exception as one :class:`ScenarioError`,
    naming the element where the parser does."""
    lines = [line.removeprefix("Error:").removeprefix("Warning:").strip() for line in said if not line.startswith("at line ")]
    lines = [line for line in lines if line]
    detail = lines[0] if lines else str(error).splitlines()[0] if error is not None and str(error).strip() else "no reason given"
    named = next((m for line in lines for m in [_NAMED_ELEMENT.search(line)] if m), None)
    element = f"{named.group(1).lower()} {shown(named.group(2), 60)}" if named else None
    return ScenarioError(f"the URDF parser (urdfdom) complains: {one_line(detail, 160)}", source=source, field=element)


# --------------------------------------------------------------------------
# a free body (the object) and exact grasps, for the coming spatial plant
# --------------------------------------------------------------------------
def add_free_body(model, name, mass, inertia):
    """A rigid body on a free-flyer joint from the universe; its frame origin is its centre of mass.

    Parameters
    ----------
    inertia : sequence of 3 float
        Principal moments about the centre of mass, along the body's axes (kg m^2).

    Returns
    -------
    joint : int
    frame : int
        The body frame ``name``.
    """
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), name)
    model.appendBodyToJoint(jid, pin.Inertia(float(mass), np.zeros(3), np.diag(np.asarray(inertia, float))), pin.SE3.Identity())
    return jid, model.addFrame(pin.Frame(name, jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))


@dataclass(frozen=True)
class Grasp:
    """An exact grasp between an end-effector frame and a grasp frame on the object.

    ``kind`` "pivot" (a spherical joint: the two origins coincide, 3 rows) or
    "rigid" (a weld: the frames coincide, 6 rows).
    """

    ee_frame: int
    grasp_frame: int
    kind: str


_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def grasp_rows(model, data, v, grasps, baumgarte):
    """The constraint Jacobian J_c and Pinocchio's right-hand side gamma (J_c qdd = -gamma) of exact grasps.

    Call after ``pin.computeAllTerms`` and ``pin.updateFramePlacements`` at
    (q, v). Baumgarte stabilisation at natural frequency ``baumgarte``
    (rad/s), critically damped: the violation e obeys e'' + 2 w e' + w^2 e = 0.
    The angular violation of a weld is log3(R_g^T R_e), expressed in the world.

    Returns
    -------
    Jc : ndarray, shape (m, nv)
    gamma : ndarray, shape (m,)
    violation : ndarray, shape (m,)
    """
    rows_J, rows_g, rows_e = [], [], []
    bg_d, bg_p = 2.0 * baumgarte, baumgarte**2
    for g in grasps:
        Je = pin.getFrameJacobian(model, data, g.ee_frame, _LWA)
        Jg = pin.getFrameJacobian(model, data, g.grasp_frame, _LWA)
        drift = (pin.getFrameClassicalAcceleration(model, data, g.ee_frame, _LWA).vector
                 - pin.getFrameClassicalAcceleration(model, data, g.grasp_frame, _LWA).vector)
        e = grasp_violation(data.oMf[g.ee_frame], data.oMf[g.grasp_frame], g.kind)
        n = len(e)
        dJ = (Je - Jg)[:n]
        rows_J.append(dJ)
        rows_g.append(drift[:n] + bg_d * (dJ @ v) + bg_p * e)
        rows_e.append(e)
    if not rows_J:
        return np.zeros((0, model.nv)), np.zeros(0), np.zeros(0)
    return np.vstack(rows_J), np.concatenate(rows_g), np.concatenate(rows_e)


def grasp_violation(Me, Mg, kind):
    """An exact grasp's violation between the end-effector and grasp placements: the position gap (pivot, shape (3,)),
    and for a weld also the angular one, Mg.R log3(Mg.R^T Me.R) in the world frame (shape (6,))."""
    gap = Me.translation - Mg.translation
    if kind == "pivot":
        return gap
    return np.concatenate([gap, Mg.rotation @ pin.log3(Mg.rotation.T @ Me.rotation)])


def independent_rows(Jc, gamma, rank_tol=1e-10):
    """J_c and gamma reduced to J_c's row space when its rows are dependent, for the KKT solve.

    Planar arms welded to a free object constrain its out-of-plane motion
    twice; the rows are replaced by their projection on the row space
    (singular values above ``rank_tol`` times the largest), which consistent
    constraints lose nothing by. Returns ``(Jc, gamma, U)`` with ``U`` None
    when nothing was removed, else the basis (multipliers of the original
    rows: ``U @ lambda``).
    """
    U, sv, _ = np.linalg.svd(Jc, full_matrices=False)
    keep = sv > rank_tol * sv[0]
    if keep.all():
        return Jc, gamma, None
    U = U[:, keep]
    return U.T @ Jc, U.T @ gamma, U


def constrained_acceleration(model, data, q, v, tau, grasps, baumgarte=50.0, rank_tol=1e-10):
    """qdd of M qdd + b = tau + J_c^T lambda under the exact grasps (Pinocchio's KKT solve), shape (nv,).

    Redundant rows are removed first: planar arms welded to a spatial object
    constrain its out-of-plane motion twice, and a rank-deficient J_c would
    make the KKT system singular. The rows are replaced by their projection
    on J_c's row space (singular values above ``rank_tol`` times the largest);
    consistent constraints lose nothing by it.
    """
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    Jc, gamma, _ = grasp_rows(model, data, v, grasps, baumgarte)
    if not len(gamma):
        return pin.aba(model, data, q, v, tau).copy()
    Jc, gamma, _ = independent_rows(Jc, gamma, rank_tol)
    return pin.forwardDynamics(model, data, tau, Jc, gamma).copy()


def rkmk4_step(model, q, v, h, acceleration):
    """One fourth-order Runge-Kutta-Munthe-Kaas step on the configuration manifold.

    The configuration is written q(t) = integrate(q_n, delta(t)) with delta in
    the tangent space at q_n, and RK4 integrates the Euclidean system

        delta' = J(delta)^-1 v,   v' = acceleration(integrate(q_n, delta), v),

    J = d integrate(q_n, delta) / d delta (Pinocchio's ``dIntegrate``, second
    argument), from delta = 0. On Euclidean joints J = I and this is plain
    RK4; on a free-flyer it keeps fourth order, which averaging tangent
    vectors taken at different configurations would not.

    Parameters
    ----------
    acceleration : callable
        ``(q, v) -> qdd``, shape (nv,).

    Returns
    -------
    q, v : ndarray
    """
    def rates(delta, vel):
        qq = pin.integrate(model, q, delta)
        J = pin.dIntegrate(model, q, delta, pin.ArgumentPosition.ARG1)
        return np.linalg.solve(J, vel), acceleration(qq, vel)

    d0 = np.zeros(model.nv)
    k1d, k1v = rates(d0, v)
    k2d, k2v = rates(d0 + h / 2 * k1d, v + h / 2 * k1v)
    k3d, k3v = rates(d0 + h / 2 * k2d, v + h / 2 * k2v)
    k4d, k4v = rates(d0 + h * k3d, v + h * k3v)
    delta = h / 6 * (k1d + 2 * k2d + 2 * k3d + k4d)
    return pin.integrate(model, q, delta), v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
