"""rfl_codegen: robust feedback linearization of robot manipulators, emitted as C."""

from ._version import __version__
from .errors import BuildError, DesignError, GenerationError, LinearizationError, RflError, SpecError
from .model import Robot, RobotSpec, bundled_robots, load_robot, load_spec

__all__ = [
    "BuildError",
    "DesignError",
    "GenerationError",
    "LinearizationError",
    "RflError",
    "Robot",
    "RobotSpec",
    "SpecError",
    "__version__",
    "bundled_robots",
    "load_robot",
    "load_spec",
]
