"""1D self-tensioned Maxwell fluid (paper section "Linear stability analysis").

∂σ/∂t = Ẽ ∂v/∂x − C̃ (σ − σ*(ρ)),  ∂σ/∂x = α̃ v,  ∂ρ/∂t + ∂(vρ)/∂x = D_ρ ∂²ρ/∂x².
See ``docs/continuum.md`` for the derivation of the dispersion relation and the bridge to
the particle model.
"""

from ._discretise import Grid as Grid
from ._discretise import rhs as rhs
from ._discretise import velocity as velocity
from ._dispersion import discrete_wavenumber_squared as discrete_wavenumber_squared
from ._dispersion import dispersion_relation as dispersion_relation
from ._dispersion import growth_rate_plateau as growth_rate_plateau
from ._dispersion import semi_discrete_dispersion_relation as semi_discrete_dispersion_relation
from ._growth import DEFAULT_POINTS_PER_WAVELENGTH as DEFAULT_POINTS_PER_WAVELENGTH
from ._growth import measure_growth_rates as measure_growth_rates
from ._params import COEFFICIENTS as COEFFICIENTS
from ._params import PARAM_NAMES as PARAM_NAMES
from ._params import LinearStress as LinearStress
from ._params import MaxwellParams as MaxwellParams
from ._params import SaturatingStress as SaturatingStress
from ._results import RESULTS as RESULTS
from ._solve import DEFAULT_SOLVER as DEFAULT_SOLVER
from ._solve import SOLVERS as SOLVERS
from ._solve import ConcentrationReport as ConcentrationReport
from ._solve import Solution as Solution
from ._solve import solve as solve
from ._steps import CourantController as CourantController
from ._steps import NonNegative as NonNegative
from ._steps import stiffest_rate as stiffest_rate
from ._threads import limit_blas_threads as limit_blas_threads
