"""The real robots a scenario's arm may name (``robot: panda``): their URDF files in the ``example-robot-data`` package.

``example-robot-data`` (the optional extra ``micbench[robots]``, about 130 MB with its meshes) installs the URDF
files under ``cmeel.prefix/share/example-robot-data/robots/`` of the environment's site-packages; they are found
through the package's installed metadata, so no import of it is needed (it has no Python module). The arm is read
from its URDF like any ``urdf:`` arm (:func:`micbench.plant.building.add_urdf_arm`): its real kinematics, masses,
inertias, joint limits and torque limits (``<limit effort>``), the joints off the chain from the URDF's root to
the end-effector link (a gripper's fingers) locked, their links fixed mass on the chain.

Each entry gives the file, the default end-effector link (``ee_link`` overrides it) and a neutral posture: the
start and the secondary target of the solver that closes the grasps when ``q0`` is left out
(:mod:`micbench.plant.closing`), overridden by the arm's ``posture``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from micbench.errors import ScenarioError

__all__ = ["Robot", "ROBOTS", "robot_urdf", "robots_missing", "ROBOTS_EXTRA"]

#: what to install when the robot models are missing (one line, in every message that needs it)
ROBOTS_EXTRA = "pip install 'micbench[robots]'"

#: the package's folder of robot descriptions, inside its distribution
_ROBOTS_DIR = "cmeel.prefix/share/example-robot-data/robots"


@dataclass(frozen=True)
class Robot:
    """A robot of the catalogue.

    Attributes
    ----------
    name : str
        The value of ``robot:``.
    title : str
        Maker and model, for messages and docs.
    urdf : str
        The file, relative to the package's robots folder.
    ee_link : str
        The default end-effector link.
    joints : int
        How many joints the arm has (the chain to ``ee_link``).
    posture : tuple of float
        A neutral configuration away from singularities and limits (rad).
    """

    name: str
    title: str
    urdf: str
    ee_link: str
    joints: int
    posture: tuple


_PI = math.pi
ROBOTS = {r.name: r for r in (
    # Franka Emika Panda: 7 joints; its hand (0.73 kg) is fixed to link 8 and its two fingers (prismatic, 15 g each)
    # are locked closed; the end-effector is the tool centre point between the fingertips, 0.1034 m beyond the hand's
    # flange. The posture is Franka's "ready" pose.
    Robot("panda", "Franka Emika Panda", "panda_description/urdf/panda.urdf", "panda_hand_tcp", 7,
          (0.0, -_PI / 4, 0.0, -3 * _PI / 4, 0.0, _PI / 2, _PI / 4)),
    # Universal Robots UR5 (the ROS-Industrial description, joint limits +-2 pi, the elbow +-pi): 6 joints; the
    # end-effector is tool0, the flange frame (z out of the flange). The posture is the usual "home", elbow bent.
    Robot("ur5", "Universal Robots UR5", "ur_description/urdf/ur5_robot.urdf", "tool0", 6,
          (0.0, -_PI / 2, _PI / 2, -_PI / 2, -_PI / 2, 0.0)),
    # UFACTORY xArm7: 7 joints, no gripper in this description; the end-effector is link_eef, the flange. The zero
    # configuration stands straight up (the elbow singular): the posture bends the elbow and the wrist.
    Robot("xarm7", "UFACTORY xArm7", "xarm_description/urdf/xarm7.urdf", "link_eef", 7,
          (0.0, 0.0, 0.0, _PI / 2, 0.0, _PI / 2, 0.0)),
    # Kinova Jaco 2 (j2s6s200: 6 joints, spherical wrist, two fingers fixed in this description); joints 1, 4 and 6
    # are continuous (unbounded) and become revolute joints without limits. The posture is Kinova's home position.
    Robot("jaco2", "Kinova Jaco 2 (j2s6s200)", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", 6,
          (4.8046852, 2.92482, 1.002, 4.2031852, 1.4458, 1.3233)),
)}


def _distribution():
    """The installed example-robot-data distribution (importlib.metadata's), or None."""
    from importlib import metadata  # noqa: PLC0415 (only where a robot arm is loaded: micbench --help stays fast)

    try:
        return metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        return None


def robots_missing():
    """Why the robot models cannot be read (one line saying what to install), or ``""`` where they can."""
    if _distribution() is None:
        return f"the robot models need the robots extra: {ROBOTS_EXTRA}"
    return ""


def robot_urdf(name, *, source=None, field=None) -> Path:
    """The URDF file of the catalogue's robot ``name``, in the installed ``example-robot-data`` package.

    Raises
    ------
    ScenarioError
        One line naming ``field``: the package is not installed (what to install), or its files are not where this
        version of micbench looks for them.
    """
    robot = ROBOTS[name]
    dist = _distribution()
    if dist is None:
        raise ScenarioError(robots_missing(), source=source, field=field)
    path = Path(dist.locate_file(f"{_ROBOTS_DIR}/{robot.urdf}"))
    if not path.is_file():
        raise ScenarioError(f"example-robot-data {dist.version} has no {robot.urdf} (looked in {path.parent}); reinstall it: "
                            f"{ROBOTS_EXTRA}", source=source, field=field)
    return path
