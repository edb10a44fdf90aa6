"""The space a scenario lives in: the plane as a special case of 3-D.

Every body is a Pinocchio body in 3-D; the plane only selects rows and
coordinates. :class:`Space` is what the two differ in, in one place, for
the schema (the sizes of poses, points and wrenches), the plant (which rows
of Pinocchio's 6-D motion and force vectors a grasp or a task uses), the
controllers, the loop's record and the metrics (the labels of the
columns):

=================  ==========================  ==========================================
                   planar                      spatial
=================  ==========================  ==========================================
position           (x, y)                      (x, y, z)
orientation        theta (about z)             (roll, pitch, yaw), R = Rz Ry Rx
pose               (x, y, theta)               (x, y, z, roll, pitch, yaw)
wrench             (f_x, f_y, n_z)             (f_x, f_y, f_z, n_x, n_y, n_z)
6-D rows used      linear 0, 1; angular 5      linear 0, 1, 2; angular 3, 4, 5
=================  ==========================  ==========================================

A rate is the pose's time derivative (the Euler-angle rates in 3-D, the
angular velocity omega = S(delta) delta' by Eq. 10 of the paper); a
force-only grasp (pivot, RCC) passes the linear rows, a weld all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Space", "PLANAR", "SPATIAL", "SPACES", "space_named"]


@dataclass(frozen=True)
class Space:
    """What one space is: sizes, labels and the rows of Pinocchio's 6-D (linear; angular) vectors it uses.

    Attributes
    ----------
    name : {"planar", "spatial"}
    dim : int
        Size of a position (2 or 3).
    pose_labels : tuple of str
        The pose's coordinates, position first (``pose_size`` of them).
    wrench_labels : tuple of str
        A wrench's components about a point, force first (``pose_size`` of them).
    linear_rows, angular_rows : tuple of int
        The rows of a 6-D motion or force vector (v, omega) or (f, n) that
        the space's positions and orientations use.
    """

    name: str
    dim: int
    pose_labels: tuple
    wrench_labels: tuple
    linear_rows: tuple
    angular_rows: tuple

    @property
    def pose_size(self) -> int:
        """Size of a pose, a rate and a wrench: 3 in the plane, 6 in space."""
        return len(self.pose_labels)

    @property
    def rotation_size(self) -> int:
        """Orientation coordinates: 1 (theta) in the plane, 3 (roll, pitch, yaw) in space."""
        return self.pose_size - self.dim

    @property
    def task_rows(self) -> tuple:
        """The rows of a 6-D vector a full pose uses: linear, then angular."""
        return self.linear_rows + self.angular_rows

    def grasp_rows(self, kind) -> tuple:
        """The 6-D rows a grasp of ``kind`` passes: a weld (``rigid``) all of the space's, force-only grasps the linear ones."""
        return self.task_rows if kind == "rigid" else self.linear_rows

    def grasp_size(self, kind) -> int:
        """Components of the wrench a grasp of ``kind`` passes (2 or 3 planar, 3 or 6 spatial)."""
        return len(self.grasp_rows(kind))

    def zeros(self, what="pose") -> tuple:
        """A zero pose (or position: ``what="point"``) of this space, as a tuple."""
        return (0.0,) * (self.dim if what == "point" else self.pose_size)


PLANAR = Space("planar", 2, ("x", "y", "theta"), ("x", "y", "n"), (0, 1), (5,))
SPATIAL = Space("spatial", 3, ("x", "y", "z", "roll", "pitch", "yaw"), ("x", "y", "z", "nx", "ny", "nz"), (0, 1, 2), (3, 4, 5))
#: every space, by the name a scenario's ``space:`` key gives
SPACES = {s.name: s for s in (PLANAR, SPATIAL)}


def space_named(name) -> Space:
    """The :class:`Space` called ``name`` ("planar" or "spatial")."""
    return SPACES[name]
