"""The fit layer: particle-model parameters (F*, α, C) fitted to measured data.

Data (:mod:`._data`: contraction rates per condition, CSV and image readers), the
continuum forward model (:mod:`._model`), results and their Laplace uncertainties
(:mod:`._result`), the optax optimiser (:mod:`._optimise`), kymograph fits
(:mod:`._kymograph`), the particle route's gradient estimator and fit
(:mod:`._particle_grad`, :mod:`._particle_fit`) and the :func:`fit` dispatcher with
:func:`identifiability` (:mod:`._api`).
"""

from .._errors import FitError as FitError
from ._api import _continuum_fns as _continuum_fns
from ._api import fit as fit
from ._api import identifiability as identifiability
from ._bootstrap import jacobian_noise as jacobian_noise
from ._bootstrap import percentile_interval as percentile_interval
from ._bootstrap import seed_bootstrap as seed_bootstrap
from ._calibration import LeaveOneOutCalibration as LeaveOneOutCalibration
from ._calibration import calibrated_intervals as calibrated_intervals
from ._calibration import leave_one_out_calibration as leave_one_out_calibration
from ._data import DEFAULT_AGGREGATE as DEFAULT_AGGREGATE
from ._data import MODEL_NAMES as MODEL_NAMES
from ._data import Aggregate as Aggregate
from ._data import RateData as RateData
from ._data import concat_rate_data as concat_rate_data
from ._data import parse_rates_csv as parse_rates_csv
from ._data import rate_data as rate_data
from ._data import rates_from_images as rates_from_images
from ._data import read_rates_csv as read_rates_csv
from ._kymograph import fit_kymograph as fit_kymograph
from ._kymograph import kymograph_identifiability as kymograph_identifiability
from ._kymograph import model_kymograph as model_kymograph
from ._model import _cond_table as _cond_table
from ._model import _table_arrays as _table_arrays
from ._model import continuum_rate as continuum_rate
from ._model import continuum_rates as continuum_rates
from ._model import simulate_condition as simulate_condition
from ._model import variance_width as variance_width
from ._particle_errors import finish_fit as finish_fit
from ._particle_errors import particle_fit_errors as particle_fit_errors
from ._particle_fit import ParticleFitResult as ParticleFitResult
from ._particle_fit import _halton as _halton
from ._particle_fit import fit_particle as fit_particle
from ._particle_grad import PATCH_DT_CAP as PATCH_DT_CAP
from ._particle_grad import PatchSetup as PatchSetup
from ._particle_grad import finite_difference_gradient as finite_difference_gradient
from ._particle_grad import patch_rate as patch_rate
from ._particle_grad import patch_state as patch_state
from ._particle_grad import patch_width as patch_width
from ._particle_grad import rate_and_gradient as rate_and_gradient
from ._particle_grad import rates_and_gradients as rates_and_gradients
from ._particle_grad import window_weights as window_weights
from ._particle_rates import particle_condition as particle_condition
from ._particle_rates import particle_rates as particle_rates
from ._result import FitResult as FitResult
from ._result import Identifiability as Identifiability
from ._result import _laplace as _laplace
from ._setup import CALIBRATED_BRIDGE as CALIBRATED_BRIDGE
from ._setup import CALIBRATION_POINTS as CALIBRATION_POINTS
from ._setup import CALIBRATION_SPREAD as CALIBRATION_SPREAD
from ._setup import MATCHED_SETUP as MATCHED_SETUP
from ._setup import MEASURED_BRIDGE as MEASURED_BRIDGE
from ._setup import PAPER_BAND_SETUP as PAPER_BAND_SETUP
from ._setup import ContinuumSetup as ContinuumSetup
from ._setup import calibration_applies as calibration_applies
