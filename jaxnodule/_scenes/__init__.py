"""TODO docstring."""

from ._continuum_scene import FLOAT32_MIN_RTOL as FLOAT32_MIN_RTOL
from ._continuum_scene import ContinuumScene as ContinuumScene
from ._continuum_scene import with_params as with_params
from ._scene import SUMMARIES as SUMMARIES
from ._scene import KymographLine as KymographLine
from ._scene import Numerics as Numerics
from ._scene import Output as Output
from ._scene import Scan as Scan
from ._scene import Scene as Scene
from ._scene import SceneError as SceneError
from ._scene import ScheduleStep as ScheduleStep
from ._scene import _scene_dir as _scene_dir
from ._scene import expand_scan as expand_scan
from ._scene import list_scenes as list_scenes
from ._scene import load_scene as load_scene
from ._scene import loads_scene as loads_scene
from ._scene import params_at as params_at
from ._scene import scene_to_toml as scene_to_toml
from ._scene import schedule_breakpoints as schedule_breakpoints
from ._scene import schedule_segments as schedule_segments
from ._scene import sim_config as sim_config
from ._scene import t_end_units as t_end_units
from ._scene import validate_scene as validate_scene
