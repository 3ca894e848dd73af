"""The scenes layer: declarative TOML scene files, read, checked, written and expanded.

One scene file describes a whole run (or a scan of runs): size, mechanisms, parameters,
numerics, a schedule of parameter changes, output and seeds; a file with ``[scene] model
= "continuum"`` describes the 1D continuum dispersion check instead. Built-in scenes are
package data in ``jaxnodule/scenes/*.toml``.

Modules, each importing only those above it:

* ``_toml``: TOML reading and writing, and the value checks both scene kinds share;
* ``_particle``: the particle scene types (:class:`Scene` and its parts) and constants;
* ``_scan``, ``_schedule``: what a validated scene implies for its runs (scan points,
  the SimConfig, constant-parameter segments);
* ``_validate``: a particle scene's tables checked into a :class:`Scene`;
* ``_continuum``: :class:`ContinuumScene`, its loader and its writer;
* ``_write``: :func:`scene_to_toml`; ``_load``: :func:`loads_scene`, :func:`load_scene`,
  :func:`list_scenes`, :func:`validate_scene`, dispatching on the scene kind.

Every error is a :class:`jaxnodule.SceneError` naming the table, the key, the bad value
and the fix.
"""

from .._errors import SceneError as SceneError
from ._continuum import FLOAT32_MIN_RTOL as FLOAT32_MIN_RTOL
from ._continuum import ContinuumScene as ContinuumScene
from ._continuum import with_params as with_params
from ._load import _scene_dir as _scene_dir
from ._load import list_scenes as list_scenes
from ._load import load_scene as load_scene
from ._load import loads_scene as loads_scene
from ._load import validate_scene as validate_scene
from ._particle import SUMMARIES as SUMMARIES
from ._particle import KymographLine as KymographLine
from ._particle import Numerics as Numerics
from ._particle import Output as Output
from ._particle import Scan as Scan
from ._particle import Scene as Scene
from ._particle import ScheduleStep as ScheduleStep
from ._scan import expand_scan as expand_scan
from ._scan import sim_config as sim_config
from ._schedule import params_at as params_at
from ._schedule import schedule_breakpoints as schedule_breakpoints
from ._schedule import schedule_segments as schedule_segments
from ._schedule import t_end_units as t_end_units
from ._write import scene_to_toml as scene_to_toml
