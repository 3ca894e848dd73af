"""Bridge layer: the particle model's continuum limit, measured by virtual experiments.

* :mod:`._virial`: window-averaged virial (Irving–Kirkwood) stress, every force from
  ``jax.grad`` of the model's energy.
* :mod:`._affine`: closed forms (triangular lattice, affine bound) for the elastic
  constants.
* :mod:`._diffusion`: D_ρ, the cells' random walk relative to their neighbourhood.
* :mod:`._growth`: the particle model's own dispersion relation: a remodelled layer,
  the drift switched on, growth rates of Hann-tapered density modes (:func:`mode_growth`).
* :mod:`._modulus`: :func:`elastic_modulus`, the uniaxial step-strain experiment that
  measures the layer's Ẽ(ρ) = λ + 2μ; :func:`layer_modulus` on the paper's random layer.

Imports only :mod:`jaxnodule._core` and :mod:`jaxnodule._errors` (and NumPy).
"""

from ._affine import AffineEstimate as AffineEstimate
from ._affine import Moduli as Moduli
from ._affine import affine_moduli as affine_moduli
from ._affine import triangular_lattice_moduli as triangular_lattice_moduli
from ._diffusion import DiffusivityResult as DiffusivityResult
from ._diffusion import relative_diffusivity as relative_diffusivity
from ._drag import DRAG_MECHANISMS as DRAG_MECHANISMS
from ._drag import DragResult as DragResult
from ._drag import drag_predicted_rate as drag_predicted_rate
from ._drag import drag_relaxation as drag_relaxation
from ._ensemble import mean_se as mean_se
from ._ensemble import summarise as summarise
from ._growth import GrowthRun as GrowthRun
from ._growth import ModeGrowth as ModeGrowth
from ._growth import density_modes as density_modes
from ._growth import grow_layer as grow_layer
from ._growth import mode_growth as mode_growth
from ._growth import prepare_layer as prepare_layer
from ._growth import shells as shells
from ._growth import taper_kernel as taper_kernel
from ._growth import window_modes as window_modes
from ._growth import windowed_rate as windowed_rate
from ._modulus import MODULUS_MECHANISMS as MODULUS_MECHANISMS
from ._modulus import ModulusResult as ModulusResult
from ._modulus import default_window as default_window
from ._modulus import elastic_modulus as elastic_modulus
from ._modulus import layer_modulus as layer_modulus
from ._relaxation import RELAXATION_MECHANISMS as RELAXATION_MECHANISMS
from ._relaxation import RelaxationResult as RelaxationResult
from ._relaxation import fit_exponential as fit_exponential
from ._relaxation import stress_relaxation as stress_relaxation
from ._steady import STEADY_MECHANISMS as STEADY_MECHANISMS
from ._steady import SteadyTensionResult as SteadyTensionResult
from ._steady import steady_tension as steady_tension
from ._summary import BridgeMeasurement as BridgeMeasurement
from ._summary import Coefficient as Coefficient
from ._summary import assumed_bridge as assumed_bridge
from ._summary import measure_bridge as measure_bridge
from ._virial import WindowStress as WindowStress
from ._virial import segment_fraction as segment_fraction
from ._virial import window_stress as window_stress
