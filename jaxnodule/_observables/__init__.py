"""Observables layer: what is measured on configurations, runs and kymographs (no I/O).

Array code only, on top of :mod:`jaxnodule._core` (NumPy on the host for the pattern
observables, JAX where a measurement must be jittable or differentiable); it imports
neither :mod:`jaxnodule._io` nor :mod:`jaxnodule._plot`, nor Pillow or matplotlib.
Reading and writing kymograph images is :mod:`jaxnodule._io._image`, kymograph figures
and ``save_kymograph`` are :mod:`jaxnodule._plot._kymograph`.

Modules, each on the ones before it:

* :mod:`._spatial`: input checks, cell-list neighbour pairs, union-find, pixel grids.
* :mod:`._density`: local number density ρ_i (box- and hole-corrected).
* :mod:`._clusters`: dense clusters (nodules), :class:`ClusterStats`.
* :mod:`._holes`: cell-free areas (hole mask, fraction, areas).
* :mod:`._rim`: density along the holes' rims (edge contrast, :class:`RimStats`).
* :mod:`._spectrum`: structure factor and characteristic spacing.
* :mod:`._summary`: all scalar pattern observables as JSON-ready dicts.
* :mod:`._kymograph`: :class:`Kymograph`, line densities, particle and continuum
  kymographs (JAX, differentiable with smoothing).
* :mod:`._threshold`: levels that separate aggregates from background (Otsu, per-frame
  detection threshold) and frame corrections (smoothing, bleach correction).
* :mod:`._tracks`: kymograph rows cut into aggregates, tracks split at fusion and fission
  (:class:`TopologyEvent`).
* :mod:`._rate`: contraction rate of aggregates from kymographs (:class:`RateResult`,
  Otsu threshold) and its differentiable counterpart (soft extent and rate).

:class:`KymographError` lives in :mod:`jaxnodule._errors` and is re-exported here for the
importers that still take it from this package.
"""

from .._errors import KymographError as KymographError
from ._clusters import ClusterStats as ClusterStats
from ._clusters import clusters as clusters
from ._density import _disc_box_area as _disc_box_area
from ._density import local_density as local_density
from ._holes import hole_areas as hole_areas
from ._holes import hole_fraction as hole_fraction
from ._holes import hole_mask as hole_mask
from ._kymograph import Kymograph as Kymograph
from ._kymograph import continuum_kymograph as continuum_kymograph
from ._kymograph import line_density as line_density
from ._kymograph import particle_kymograph as particle_kymograph
from ._rate import RateResult as RateResult
from ._rate import _combine as _combine
from ._rate import _ols as _ols
from ._rate import contraction_rate as contraction_rate
from ._rate import soft_contraction_rate as soft_contraction_rate
from ._rate import soft_extent as soft_extent
from ._rim import RimStats as RimStats
from ._rim import edge_contrast as edge_contrast
from ._rim import rim_stats as rim_stats
from ._spatial import _components as _components
from ._spatial import _pairs as _pairs
from ._spectrum import characteristic_spacing as characteristic_spacing
from ._spectrum import structure_factor as structure_factor
from ._summary import summarize as summarize
from ._summary import summarize_series as summarize_series
from ._threshold import _background_thresholds as _background_thresholds
from ._threshold import _bleach_corrected as _bleach_corrected
from ._threshold import _frame_thresholds as _frame_thresholds
from ._threshold import _smooth_rows as _smooth_rows
from ._threshold import otsu_threshold as otsu_threshold
from ._tracks import TopologyEvent as TopologyEvent
