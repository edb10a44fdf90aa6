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

import os
import tempfile
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError
from micbench.scenario.reading import read_text_file

__all__ = ["new_model", "DHLink", "dh_transform", "add_dh_arm", "add_urdf_arm", "add_free_body", "Grasp", "grasp_rows", "grasp_violation",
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

    Raises
    ------
    ScenarioError
        When the file cannot be parsed, has a joint that is not revolute, or
        has no link ``ee_link``.
    """
    # checked here first: UTF-8 XML whose root is <robot> (urdfdom would print its own parse errors, lines of them,
    # straight to the terminal before failing)
    text = read_text_file(urdf_path, what="URDF file", max_bytes=10_000_000)
    try:
        root = ElementTree.fromstring(text)
    except (ElementTree.ParseError, ValueError, RecursionError) as exc:
        raise ScenarioError(f"not a URDF file: not well-formed XML ({str(exc).splitlines()[0][:100]})", source=str(urdf_path)) from None
    if root.tag != "robot":
        raise ScenarioError(f"not a URDF file: its root element is <{root.tag[:40]}>, not <robot>", source=str(urdf_path))

    # urdfdom writes its diagnostics to the process's stderr: they are caught here, and the first becomes the reason
    with tempfile.TemporaryFile() as caught:
        saved = os.dup(2)
        try:
            os.dup2(caught.fileno(), 2)
            try:
                arm = pin.buildModelFromUrdf(str(urdf_path))
                error = None
            except (RuntimeError, ValueError) as exc:
                error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        said = [line.strip() for line in caught.read().decode(errors="replace").splitlines() if line.strip()]
    if error is not None:
        detail = said[0].removeprefix("Error:").strip() if said else str(error).splitlines()[0]
        raise ScenarioError(f"not a URDF Pinocchio can read ({detail[:120]})", source=str(urdf_path)) from None
    for j in range(1, arm.njoints):
        if arm.joints[j].shortname() not in ("JointModelRZ", "JointModelRX", "JointModelRY", "JointModelRevoluteUnaligned"):
            raise ScenarioError(f"joint {arm.names[j]!r} is {arm.joints[j].shortname()}; micbench arms are revolute chains",
                                source=str(urdf_path))
    if not arm.existFrame(ee_link):
        raise ScenarioError(f"has no link {ee_link!r} for the end-effector", source=str(urdf_path))
    for j in range(1, arm.njoints):
        arm.names[j] = f"{prefix}_{arm.names[j]}"
    for f in arm.frames:
        f.name = f"{prefix}_{f.name}"
    combined = pin.appendModel(model, arm, parent_frame, mount)
    combined.gravity = model.gravity  # appendModel takes the URDF model's default (Earth) gravity
    joints = [combined.getJointId(arm.names[j]) for j in range(1, arm.njoints)]
    return combined, joints, combined.getFrameId(f"{prefix}_{ee_link}")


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
