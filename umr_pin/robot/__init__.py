"""Robot side: the Pinocchio model, registry, T-pose, exterior surface and collision geometry."""

from umr_pin.robot.model import RobotModel
from umr_pin.robot.registry import RobotSpec, list_ids, resolve

__all__ = ["RobotModel", "RobotSpec", "list_ids", "resolve"]
