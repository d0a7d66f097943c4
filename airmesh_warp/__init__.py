"""airmesh-warp: air meshes for robust collision handling (Mueller, Chentanez, Kim, Macklin 2015) in NVIDIA Warp.

The pipeline: build the scene (:class:`SceneBuilder`) -> tessellate the air (``finalize``) -> solve
(:class:`Solver`) -> remesh (:class:`Remesher`) -> write (:class:`StageWriter`).
:class:`Simulation` runs all of it for a scene definition.
"""

__version__ = "0.1.0"

from .builder import SceneBuilder
from .errors import InputError, SimulationError
from .model import Control, Model, State
from .runner import record_run
from .scene import SceneDef
from .scenes_api import list_scenes, load_scene
from .simulation import FrameMetrics, RunSummary, Simulation
from .params import SolverSettings
from .solver import Solver

__all__ = [
    "Control",
    "FrameMetrics",
    "InputError",
    "Model",
    "RunSummary",
    "SceneBuilder",
    "SceneDef",
    "Simulation",
    "SimulationError",
    "Solver",
    "SolverSettings",
    "State",
    "__version__",
    "list_scenes",
    "load_scene",
    "record_run",
]
