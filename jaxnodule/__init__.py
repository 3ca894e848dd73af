"""jaxnodule: a jitted, differentiable model of contractile cell layers forming nodules.

Implements the 2D cell-resolved elasto-plastic particle model of Tárnoki-Zách et al.,
"Myosin-II dependent cell contractility contributes to spontaneous nodule formation of
mesothelioma cells". Units: length d0 = 10 µm, time 1/B = 10 min, force F0.
"""

from ._api import Trajectory as Trajectory
from ._api import init_ensemble as init_ensemble
from ._api import simulate as simulate
from ._api import simulate_ensemble as simulate_ensemble
from ._api import stack as stack
from ._clusters import ClusterStats as ClusterStats
from ._clusters import characteristic_spacing as characteristic_spacing
from ._clusters import clusters as clusters
from ._clusters import edge_contrast as edge_contrast
from ._clusters import hole_fraction as hole_fraction
from ._clusters import hole_mask as hole_mask
from ._clusters import local_density as local_density
from ._clusters import summarize as summarize
from ._energy import Mechanisms as Mechanisms
from ._energy import bending_energy as bending_energy
from ._energy import energy_fn as energy_fn
from ._energy import forces_and_torques as forces_and_torques
from ._energy import hooke_energy as hooke_energy
from ._energy import link_tension as link_tension
from ._energy import pack as pack
from ._energy import repulsion_energy as repulsion_energy
from ._energy import substrate_energy as substrate_energy
from ._energy import unpack as unpack
from ._equilibrium import TangentSolve as TangentSolve
from ._equilibrium import equilibrate as equilibrate
from ._equilibrium import solve_equilibrium as solve_equilibrium
from ._geometry import CellGrid as CellGrid
from ._geometry import DelaunayPairs as DelaunayPairs
from ._geometry import NeighborList as NeighborList
from ._geometry import VoronoiCandidates as VoronoiCandidates
from ._geometry import cell_grid as cell_grid
from ._geometry import delaunay_mask as delaunay_mask
from ._geometry import delaunay_pairs as delaunay_pairs
from ._geometry import neighbor_list as neighbor_list
from ._geometry import raise_on_overflow as raise_on_overflow
from ._geometry import voronoi_candidates as voronoi_candidates
from ._init import PackingError as PackingError
from ._init import init_state as init_state
from ._init import random_packing as random_packing
from ._kymograph import Kymograph as Kymograph
from ._kymograph import continuum_kymograph as continuum_kymograph
from ._kymograph import line_density as line_density
from ._kymograph import particle_kymograph as particle_kymograph
from ._kymograph import save_kymograph as save_kymograph
from ._minimise import FIRE as FIRE
from ._minimise import LBFGS as LBFGS
from ._minimise import NewtonCG as NewtonCG
from ._minimise import SolverInfo as SolverInfo
from ._observables import density_counts as density_counts
from ._observables import density_std as density_std
from ._params import D0_UM as D0_UM
from ._params import PER_HOUR as PER_HOUR
from ._params import TIME_UNIT_MIN as TIME_UNIT_MIN
from ._params import Params as Params
from ._params import replace_params as replace_params
from ._params import validate_params as validate_params
from ._rate import KymographError as KymographError
from ._rate import RateResult as RateResult
from ._rate import contraction_rate as contraction_rate
from ._rate import otsu_threshold as otsu_threshold
from ._rate import read_kymograph_image as read_kymograph_image
from ._rate import soft_contraction_rate as soft_contraction_rate
from ._rate import soft_extent as soft_extent
from ._scene import KymographLine as KymographLine
from ._scene import Numerics as Numerics
from ._scene import Output as Output
from ._scene import Scan as Scan
from ._scene import Scene as Scene
from ._scene import SceneError as SceneError
from ._scene import ScheduleStep as ScheduleStep
from ._scene import expand_scan as expand_scan
from ._scene import list_scenes as list_scenes
from ._scene import load_scene as load_scene
from ._scene import loads_scene as loads_scene
from ._scene import params_at as params_at
from ._scene import scene_to_toml as scene_to_toml
from ._scene import schedule_breakpoints as schedule_breakpoints
from ._scene import schedule_segments as schedule_segments
from ._scene import sim_config as sim_config
from ._scene import validate_scene as validate_scene
from ._simulate import Counters as Counters
from ._simulate import Frames as Frames
from ._simulate import SimConfig as SimConfig
from ._simulate import SimulationError as SimulationError
from ._simulate import Status as Status
from ._state import Links as Links
from ._state import Particles as Particles
from ._state import State as State
from ._state import default_capacity as default_capacity

__version__ = "0.1.0"
