from .load import bundled_robots, load_spec
from .robot import Robot, load_robot
from .spec import RobotSpec

__all__ = ["Robot", "RobotSpec", "bundled_robots", "load_robot", "load_spec"]
