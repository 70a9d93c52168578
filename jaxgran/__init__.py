"""jaxgran: differentiable continuum solver for dense granular flow and mixing, on JAX."""

__version__ = "0.1.0"

from . import bed, io, metrics, scenefile, scenes
from .calibrate import FitResult, Target, calibrate
from .driver import Trajectory, simulate, simulate_pure
from .errors import InstabilityError, JaxgranError, ParameterError
from .grid import Grid
from .params import Params
from .scenefile import load_scene_file
from .scheme import Scheme
from .state import Kinematics, State
from .sweep import sweep

__all__ = [
    "FitResult",
    "bed",
    "Target",
    "calibrate",
    "sweep",
    "Grid",
    "InstabilityError",
    "JaxgranError",
    "Kinematics",
    "ParameterError",
    "Params",
    "Scheme",
    "State",
    "Trajectory",
    "io",
    "load_scene_file",
    "metrics",
    "scenefile",
    "scenes",
    "simulate",
    "simulate_pure",
]
