"""Semi-public internals for tests, benchmarks, notebooks and tools.

In the style of ``equinox.internal``: these names are used by the project's own tests and
benchmarks and are stable enough for notebooks, but, unlike the names in
:mod:`jaxnodule`, they may change between minor versions without a deprecation period.
Names that are private inside the package (a leading underscore) are re-exported here under
the same name, so that a test's ``from jaxnodule.internal import _known_region`` reads as
what it is: a look inside.
"""

from ._bridge import MODULUS_MECHANISMS as MODULUS_MECHANISMS
from ._bridge import RELAXATION_MECHANISMS as RELAXATION_MECHANISMS
from ._bridge import AffineEstimate as AffineEstimate
from ._bridge import Moduli as Moduli
from ._bridge import ModulusResult as ModulusResult
from ._bridge import RelaxationResult as RelaxationResult
from ._bridge import WindowStress as WindowStress
from ._bridge import affine_moduli as affine_moduli
from ._bridge import default_window as default_window
from ._bridge import drag_predicted_rate as drag_predicted_rate
from ._bridge import drag_relaxation as drag_relaxation
from ._bridge import elastic_modulus as elastic_modulus
from ._bridge import fit_exponential as fit_exponential
from ._bridge import layer_modulus as layer_modulus
from ._bridge import mean_se as mean_se
from ._bridge import segment_fraction as segment_fraction
from ._bridge import steady_tension as steady_tension
from ._bridge import stress_relaxation as stress_relaxation
from ._bridge import summarise as summarise
from ._bridge import triangular_lattice_moduli as triangular_lattice_moduli
from ._bridge import window_stress as window_stress
from ._core import FIRE as FIRE
from ._core import LBFGS as LBFGS
from ._core import PAIR_MARGIN as PAIR_MARGIN
from ._core import RSA_JAMMING_COVERAGE as RSA_JAMMING_COVERAGE
from ._core import Frames as Frames
from ._core import Links as Links
from ._core import Mechanisms as Mechanisms
from ._core import NewtonCG as NewtonCG
from ._core import Pairs as Pairs
from ._core import Params as Params
from ._core import Particles as Particles
from ._core import SimConfig as SimConfig
from ._core import State as State
from ._core import _as_dtype as _as_dtype
from ._core import _build as _build
from ._core import _equilibrate as _equilibrate
from ._core import _jitted as _jitted
from ._core import _linked as _linked
from ._core import adapt_rest_lengths as adapt_rest_lengths
from ._core import boundary_mask as boundary_mask
from ._core import bounded_exp as bounded_exp
from ._core import check_status as check_status
from ._core import choose_event as choose_event
from ._core import default_capacity as default_capacity
from ._core import diagonal_estimate as diagonal_estimate
from ._core import drift_anchors as drift_anchors
from ._core import energy_fn as energy_fn
from ._core import equilibrate as equilibrate
from ._core import forces_and_torques as forces_and_torques
from ._core import initial_carry as initial_carry
from ._core import leap_events as leap_events
from ._core import link_tension as link_tension
from ._core import log_insertion_rates as log_insertion_rates
from ._core import log_removal_rates as log_removal_rates
from ._core import make_grid as make_grid
from ._core import make_links as make_links
from ._core import n_frames_for as n_frames_for
from ._core import new_link as new_link
from ._core import pack as pack
from ._core import random_packing as random_packing
from ._core import repulsion_pairs as repulsion_pairs
from ._core import rest_length_noise as rest_length_noise
from ._core import run_frames as run_frames
from ._core import step_geometry as step_geometry
from ._core import waiting_time as waiting_time
from ._errors import RESULTS as RESULTS
from ._errors import FitError as FitError
from ._errors import GeometryError as GeometryError
from ._errors import GeometryWarning as GeometryWarning
from ._errors import JaxnoduleError as JaxnoduleError
from ._errors import KymographError as KymographError
from ._errors import PackingError as PackingError
from ._errors import SceneError as SceneError
from ._errors import SimulationError as SimulationError
from ._errors import geometry_result as geometry_result
from ._fit import MODEL_NAMES as MODEL_NAMES
from ._fit import ContinuumSetup as ContinuumSetup
from ._fit import PatchSetup as PatchSetup
from ._fit import _cond_table as _cond_table
from ._fit import _continuum_fns as _continuum_fns
from ._fit import _halton as _halton
from ._fit import _laplace as _laplace
from ._fit import _table_arrays as _table_arrays
from ._fit import concat_rate_data as concat_rate_data
from ._fit import continuum_rate as continuum_rate
from ._fit import continuum_rates as continuum_rates
from ._fit import finite_difference_gradient as finite_difference_gradient
from ._fit import fit as fit
from ._fit import fit_kymograph as fit_kymograph
from ._fit import fit_particle as fit_particle
from ._fit import identifiability as identifiability
from ._fit import kymograph_identifiability as kymograph_identifiability
from ._fit import model_kymograph as model_kymograph
from ._fit import parse_rates_csv as parse_rates_csv
from ._fit import particle_rates as particle_rates
from ._fit import patch_rate as patch_rate
from ._fit import patch_state as patch_state
from ._fit import patch_width as patch_width
from ._fit import rate_and_gradient as rate_and_gradient
from ._fit import rate_data as rate_data
from ._fit import rates_and_gradients as rates_and_gradients
from ._fit import rates_from_images as rates_from_images
from ._fit import read_rates_csv as read_rates_csv
from ._fit import simulate_condition as simulate_condition
from ._fit import window_weights as window_weights
from ._geometry import DelaunayMask as DelaunayMask
from ._geometry import _known_region as _known_region
from ._geometry import _stale_coverage as _stale_coverage
from ._geometry import cell_grid as cell_grid
from ._geometry import certified_delaunay_pairs as certified_delaunay_pairs
from ._geometry import delaunay_mask as delaunay_mask
from ._geometry import delaunay_pairs as delaunay_pairs
from ._geometry import neighbor_list as neighbor_list
from ._geometry import raise_on_overflow as raise_on_overflow
from ._geometry import voronoi_candidates as voronoi_candidates
from ._io import META_KEY as META_KEY
from ._io import read_kymograph_image as read_kymograph_image
from ._io import read_run as read_run
from ._io import write_kymograph_image as write_kymograph_image
from ._io import write_run as write_run
from ._misc import is_concrete as is_concrete
from ._observables import Kymograph as Kymograph
from ._observables import _components as _components
from ._observables import _disc_box_area as _disc_box_area
from ._observables import _pairs as _pairs
from ._observables import characteristic_spacing as characteristic_spacing
from ._observables import clusters as clusters
from ._observables import continuum_kymograph as continuum_kymograph
from ._observables import contraction_rate as contraction_rate
from ._observables import edge_contrast as edge_contrast
from ._observables import hole_areas as hole_areas
from ._observables import hole_fraction as hole_fraction
from ._observables import hole_mask as hole_mask
from ._observables import line_density as line_density
from ._observables import local_density as local_density
from ._observables import otsu_threshold as otsu_threshold
from ._observables import particle_kymograph as particle_kymograph
from ._observables import rim_stats as rim_stats
from ._observables import soft_contraction_rate as soft_contraction_rate
from ._observables import soft_extent as soft_extent
from ._observables import structure_factor as structure_factor
from ._observables import summarize as summarize
from ._observables import summarize_series as summarize_series
from ._plot import plot_configuration as plot_configuration
from ._plot import save_kymograph as save_kymograph
from ._runner import ModulusTask as ModulusTask
from ._runner import RunTask as RunTask
from ._runner import enable_compile_cache as enable_compile_cache
from ._runner import is_complete as is_complete
from ._runner import machine_key as machine_key
from ._runner import make_executor as make_executor
from ._runner import modulus_ensemble as modulus_ensemble
from ._runner import output_paths as output_paths
from ._runner import run_modulus_task as run_modulus_task
from ._runner import run_one as run_one
from ._runner import run_scan as run_scan
from ._runner import run_task as run_task
from ._scenes import SUMMARIES as SUMMARIES
from ._scenes import ContinuumScene as ContinuumScene
from ._scenes import Scene as Scene
from ._scenes import ScheduleStep as ScheduleStep
from ._scenes import _scene_dir as _scene_dir
from ._scenes import expand_scan as expand_scan
from ._scenes import list_scenes as list_scenes
from ._scenes import load_scene as load_scene
from ._scenes import loads_scene as loads_scene
from ._scenes import params_at as params_at
from ._scenes import scene_to_toml as scene_to_toml
from ._scenes import schedule_breakpoints as schedule_breakpoints
from ._scenes import schedule_segments as schedule_segments
from ._scenes import sim_config as sim_config
from ._scenes import validate_scene as validate_scene
from .cli import main as cli_main
from .cli._dispersion import main as dispersion_main
from .cli._fit import main as fit_main
from .cli._rate import main as rate_main
from .cli._run import main as run_main


def __getattr__(name):
    # The NumPy/SciPy baseline needs scipy (a test extra): imported on first use, so that
    # `import jaxnodule.internal` works on the core install.
    if name == "baseline_numpy":
        from ._bench import _baseline_numpy

        return _baseline_numpy
    raise AttributeError(f"module 'jaxnodule.internal' has no attribute {name!r}")
