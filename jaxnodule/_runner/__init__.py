"""The runner layer: scenes to run files, summaries and figures. No argv parsing here."""

from ._continuum import run_continuum_scene as run_continuum_scene
from ._run import Interrupted as Interrupted
from ._run import is_complete as is_complete
from ._run import on_sigterm as on_sigterm
from ._run import output_paths as output_paths
from ._run import run_one as run_one
from ._run import run_scan as run_scan
