"""jaxgran: differentiable continuum solver for dense granular flow and mixing, on JAX.

The package is layered; each layer imports only those below it (``tests/test_layers.py``):
``core`` < ``geometry``, ``analysis`` < ``transport`` < ``mechanics`` < ``setup`` < ``io`` <
``run`` < ``fit`` < ``cli``. This module re-exports the public API one name at a time.
"""

from . import io  # noqa: I001 (after the layers it reads)
from .analysis import bed, metrics
from .core.errors import InstabilityError, JaxgranError, ParameterError, UnknownKeyError
from .core.grid import Grid
from .core.motion import Motion
from .core.params import Params
from .core.scheme import Scheme
from .core.state import Kinematics, State
from .core.trajectory import Trajectory
from .core.version import __version__
from .fit.calibrate import FitResult, Target, calibrate
from .fit.sweep import sweep
from .run.driver import simulate, simulate_pure
from .setup import scenefile, scenes
from .setup.scenefile import load_scene_file

__all__ = [
    "FitResult",
    "Grid",
    "InstabilityError",
    "JaxgranError",
    "Kinematics",
    "Motion",
    "ParameterError",
    "Params",
    "Scheme",
    "State",
    "Target",
    "Trajectory",
    "UnknownKeyError",
    "__version__",
    "bed",
    "calibrate",
    "io",
    "load_scene_file",
    "metrics",
    "scenefile",
    "scenes",
    "simulate",
    "simulate_pure",
    "sweep",
]
