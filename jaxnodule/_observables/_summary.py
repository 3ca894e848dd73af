"""All scalar pattern observables of a configuration or a run, as JSON-ready dicts.

These observables quantify the paper's claims about the patterns (Figs. param, Ftgt,
adhAdj) beyond the single number S of :mod:`jaxnodule._observables`:

* smaller substrate-adhesion drift α gives smaller and closer clusters: :func:`clusters`
  (count, mean size, centroid spacing) and :func:`characteristic_spacing` (dominant
  wavelength of the density field);
* for F* < F0 dense clusters sit at the edges of cell-free areas, for F* > F0 the density
  is more uniform: :func:`hole_mask`, :func:`hole_fraction` and :func:`edge_contrast`;
* Y27632 makes nodules flatten and spread laterally: the cell-free area fraction
  (:func:`hole_fraction`; spreading re-covers the substrate), the upper percentiles of
  :func:`local_density` (thinning piles) and the clusters' radius of gyration and area
  (:class:`ClusterStats` ``mean_rg``, ``mean_area``) over the frames.

Units: positions and lengths in d0 (10 µm, one cell diameter), densities in cells per d0²
(1 cell/d0² is the default layer density N/L² = 400/20²), areas in d0². The box is the
square [0, L]², not periodic (the simulated layer has a fixed boundary band).

The definitions (the paper gives none) and the reasons for the defaults are in the
modules of the observables: :mod:`._density`, :mod:`._clusters`, :mod:`._holes`,
:mod:`._rim` and :mod:`._spectrum`.

Neighbour queries use cell lists (grid hashing) and the pixel work is per particle or per
pixel, so every function is O(N + (L/grid)²) in time and memory for a bounded density;
:func:`summarize` of N = 25,000 points in L = 158 takes ≈ 0.5 s on one core.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._clusters import clusters
from ._holes import hole_areas, hole_mask
from ._rim import edge_contrast, rim_stats
from ._spatial import _check_box, _points
from ._spectrum import characteristic_spacing

__all__ = ["summarize", "summarize_series"]


def _num(x: Any, nan_as_none: bool):
    x = float(x)
    return None if (nan_as_none and not math.isfinite(x)) else x


def summarize(r: Any, box: float, *, nan_as_none: bool = True, **kwargs: Any) -> dict:
    """All scalar observables of one configuration, as a JSON-ready dict.

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        nan_as_none: write undefined values (NaN) as None, so ``json.dumps`` gives
            strict JSON (null).
        **kwargs: passed on: ``density_threshold``, ``threshold_factor``,
            ``link_distance``, ``min_size``, ``radius``, ``area_grid`` (clusters and
            densities); ``cell_radius`` (cluster footprints and holes);
            ``grid``, ``empty_radius`` (holes); ``width`` (edge
            contrast); ``bin``, ``min_wavelength``, ``max_wavelength`` (spacing).

    Returns:
        dict: n, box, mean_density (cells/d0²); cluster_count, cluster_mean_size (cells),
        cluster_fraction, cluster_mean_rg (d0), cluster_mean_area (d0²),
        cluster_max_size (cells), cluster_spacing (d0), density_threshold, link_distance,
        min_size, radius; hole_fraction, hole_area (d0²), hole_count, edge_contrast,
        rim_enrichment, interior_fraction, density_cv (:func:`rim_stats`);
        characteristic_spacing (d0).
    """
    ckeys = ("density_threshold", "threshold_factor", "link_distance", "min_size", "radius")
    ckeys += ("cell_radius", "area_grid")
    hkeys = ("grid", "empty_radius", "cell_radius")
    skeys = ("bin", "min_wavelength", "max_wavelength")
    known = set(ckeys) | set(hkeys) | set(skeys) | {"width"}
    unknown = set(kwargs) - known
    if unknown:
        raise TypeError(f"summarize() got unexpected keyword(s) {sorted(unknown)}")
    p = _points(r)
    box = _check_box(box)
    cs = clusters(p, box, **{k: kwargs[k] for k in ckeys if k in kwargs})
    mask = hole_mask(p, box, **{k: kwargs[k] for k in hkeys if k in kwargs})
    areas = hole_areas(mask, box)
    ec = edge_contrast(p, box, width=kwargs.get("width", 1.0), radius=cs.radius, holes=mask)
    rim = rim_stats(p, box, width=kwargs.get("width", 1.0), radius=cs.radius, holes=mask)
    lam = characteristic_spacing(p, box, **{k: kwargs[k] for k in skeys if k in kwargs})
    f = lambda x: _num(x, nan_as_none)  # noqa: E731
    return {
        "n": int(len(p)),
        "box": box,
        "mean_density": f(len(p) / box**2),
        "cluster_count": cs.count,
        "cluster_mean_size": f(cs.mean_size),
        "cluster_max_size": int(cs.sizes.max()) if cs.count else 0,
        "cluster_fraction": f(cs.fraction),
        "cluster_mean_rg": f(cs.mean_rg),
        "cluster_mean_area": f(cs.mean_area),
        "cluster_spacing": f(cs.spacing),
        "density_threshold": f(cs.density_threshold),
        "link_distance": cs.link_distance,
        "min_size": cs.min_size,
        "radius": cs.radius,
        "hole_fraction": f(mask.mean()),
        "hole_area": f(areas.sum()),
        "hole_count": int(areas.size),
        "edge_contrast": f(ec),
        "rim_enrichment": f(rim.rim_enrichment),
        "interior_fraction": f(rim.interior_fraction),
        "density_cv": f(rim.density_cv),
        "characteristic_spacing": f(lam),
    }


def summarize_series(rs: Any, box: float, **kwargs: Any) -> dict:
    """:func:`summarize` of every frame: a dict of lists (e.g. ``Frames.r``, (F, N, 2)).

    Use it for time courses, e.g. the Y27632 spread: ``cluster_mean_rg`` and
    ``cluster_mean_area`` against the frame times (pass a fixed ``density_threshold``).
    """
    rs = np.asarray(rs, dtype=np.float64)
    if rs.ndim != 3:
        raise ValueError(f"frames must have shape (F, N, 2), got {rs.shape}")
    rows = [summarize(x, box, **kwargs) for x in rs]
    return {k: [row[k] for row in rows] for k in (rows[0] if rows else {})}
