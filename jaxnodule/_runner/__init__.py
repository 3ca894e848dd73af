"""The runner layer: scenes to run files, summaries and figures. No argv parsing here.

:mod:`._task` is one (scene point, seed) run to a file; :mod:`._executor` says where tasks
run (in process, or on Dask); :mod:`._cache` is the per-machine compilation cache.
"""

from ._bridge_tasks import ModulusTask as ModulusTask
from ._bridge_tasks import modulus_ensemble as modulus_ensemble
from ._bridge_tasks import run_modulus_task as run_modulus_task
from ._cache import enable_compile_cache as enable_compile_cache
from ._cache import machine_key as machine_key
from ._continuum import run_continuum_scene as run_continuum_scene
from ._executor import DaskExecutor as DaskExecutor
from ._executor import InProcessExecutor as InProcessExecutor
from ._executor import make_executor as make_executor
from ._run import Interrupted as Interrupted
from ._run import is_complete as is_complete
from ._run import mode_description as mode_description
from ._run import on_sigterm as on_sigterm
from ._run import output_paths as output_paths
from ._run import run_one as run_one
from ._scan import run_scan as run_scan
from ._task import RunTask as RunTask
from ._task import run_task as run_task
