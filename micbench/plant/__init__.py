"""The plant: physics of base, arms, object, grasps and walls (no control)."""

from .model import *  # noqa: F401,F403
from .model import __all__  # noqa: F401
