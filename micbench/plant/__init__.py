"""The plant: physics of base, arms, object, grasps and walls, in the plane or in 3-D (no control).

:class:`~micbench.plant.plant.Plant` is the one plant, with the interface
:class:`~micbench.plant.plant.PlantInterface` declares; the scenario's
Pinocchio model comes from :func:`~micbench.plant.model.build_model` (the
controllers build their own models of the robot and the object there too);
:mod:`~micbench.plant.building` holds the building blocks (DH and URDF
arms, exact grasps).
"""

from micbench.plant.model import Layout, ObjectModel, RobotModel, build_model
from micbench.plant.plant import Plant, PlantEvaluation, PlantInterface, PortWrench

__all__ = ["Plant", "PlantEvaluation", "PlantInterface", "PortWrench", "Layout", "build_model", "RobotModel", "ObjectModel", "make_plant"]


def make_plant(scenario, *, source=None):
    """The plant of a scenario (planar or spatial): a :class:`Plant`."""
    return Plant(scenario, source=source)
