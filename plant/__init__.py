"""Pure numerical model of the planar space robot with elastic base and flexible links
(Eqs. 1-18 of the paper). No FMI imports here."""
from .parameters import ParameterError, PlantParameters, StateLayout
from .model import SpaceRobotModel

__all__ = ["ParameterError", "PlantParameters", "StateLayout", "SpaceRobotModel"]
