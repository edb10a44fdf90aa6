"""The plant: physics of base, arms, object, grasps and walls (no control)."""

from micbench.plant.model import *  # noqa: F401,F403
from micbench.plant.model import __all__ as _model_all
from micbench.plant.spatial_plant import SpatialPlant

__all__ = list(_model_all) + ["make_plant"]


def make_plant(scenario, *, source=None):
    """The plant of a scenario: :class:`Plant` (planar) or :class:`~micbench.plant.spatial_plant.SpatialPlant` (``space: spatial``)."""
    if getattr(scenario, "space", "planar") == "spatial":
        return SpatialPlant(scenario, source=source)
    return Plant(scenario)  # noqa: F405
