"""Dense clusters (nodules) of a particle configuration (NumPy, host side).

Smaller substrate-adhesion drift α gives smaller and closer clusters (Fig. adhAdj):
:func:`clusters` reports their count, mean size and centroid spacing. Y27632 makes
nodules flatten and spread laterally: the clusters' radius of gyration and area
(:class:`ClusterStats` ``mean_rg``, ``mean_area``) over the frames.

Definition (the paper gives none; the choices and their reasons):

* **Clusters** (:func:`clusters`): particles whose ρ_i exceeds ``density_threshold``
  (default 1.5 × the mean density N/L²) are *dense*; clusters are the connected
  components of dense particles linked at distances < ``link_distance`` (default 1.2 d0:
  friends-of-friends), keeping components of at least ``min_size`` (default 3) cells. The
  threshold is relative to N/L², which the dynamics conserves, so it is the same in every
  frame of a run and clusters of different frames are comparable. 1.2 d0 exceeds the
  neighbour spacing inside dense regions (≤ 1/√1.5 ≈ 0.82 d0) with margin, so a nodule is
  one component, but is shorter than the gaps between nodules. ``min_size`` removes
  pairs of cells that are dense by chance. A cluster's size is its number of cells, its
  spread the radius of gyration (R/√2 for a uniform disc of radius R) and its footprint
  area the area covered by its cells' discs of radius ``cell_radius`` = 0.5 d0.

Units: positions and lengths in d0 (10 µm), densities in cells per d0², areas in d0².
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ._density import local_density
from ._spatial import _check_box, _components, _pairs, _points, _stencil

__all__ = ["ClusterStats", "clusters"]


def _nn_distance(c: np.ndarray, box: float) -> np.ndarray:
    """(C,) distance from each point to its nearest other point (C ≥ 2)."""
    n = len(c)
    if n <= 2000:
        d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
        np.fill_diagonal(d, np.inf)
        return d.min(1)
    best = np.full(n, np.inf)
    todo = np.arange(n)
    cut = 2.0 * box / math.sqrt(n)
    while todo.size:
        i, j = _pairs(c[todo], c, cut)
        keep = todo[i] != j
        d = np.hypot(*(c[todo[i[keep]]] - c[j[keep]]).T)
        np.minimum.at(best, todo[i[keep]], d)
        todo = todo[~np.isfinite(best[todo])]
        cut *= 2.0
    return best


class ClusterStats(NamedTuple):
    """Dense clusters of a configuration (see :func:`clusters` for the definition).

    Clusters are numbered 0 … count−1 by decreasing size (ties: lowest particle index).

    Attributes:
        labels: (N,) int64 cluster of each particle, −1 if in none.
        count: number of clusters C.
        sizes: (C,) cells per cluster.
        mean_size: mean cells per cluster (NaN if C = 0).
        centroids: (C, 2) mean positions, d0.
        radius_of_gyration: (C,) sqrt(mean |r − centroid|²) over members, d0.
        mean_rg: mean radius of gyration (NaN if C = 0), d0.
        areas: (C,) footprint: area covered by the members' cell discs (radius
            ``cell_radius``), rasterised on pixels of ``area_grid``; π (R + 0.5)² for a
            dense uniform disc of radius R, d0².
        mean_area: mean cluster area (NaN if C = 0), d0².
        spacing: mean distance from each centroid to its nearest other centroid (NaN if
            C < 2), d0.
        fraction: fraction of all particles that are in a cluster.
        density: (N,) local density ρ_i used, cells per d0².
        density_threshold: threshold used, cells per d0².
        link_distance: friends-of-friends linking length used, d0.
        min_size: smallest cluster kept, cells.
        radius: neighbourhood radius of the local density, d0.
    """

    labels: np.ndarray
    count: int
    sizes: np.ndarray
    mean_size: float
    centroids: np.ndarray
    radius_of_gyration: np.ndarray
    mean_rg: float
    areas: np.ndarray
    mean_area: float
    spacing: float
    fraction: float
    density: np.ndarray
    density_threshold: float
    link_distance: float
    min_size: int
    radius: float
    cell_radius: float


def _footprint(p: np.ndarray, lab: np.ndarray, c: int, cell_radius: float, h: float):
    """(C,) area covered by the discs of radius ``cell_radius`` about the points of each
    label, by counting distinct pixels (size h, unbounded grid) whose centres are covered."""
    if c == 0 or not cell_radius > 0:
        return np.zeros(c)
    base = np.floor(p / h).astype(np.int64)
    lo = base.min(0) - int(math.ceil(cell_radius / h)) - 2
    span = int((base.max(0) - lo).max()) + int(math.ceil(cell_radius / h)) + 3
    codes = []
    for di, dj in _stencil(cell_radius, h):
        ix, iy = base[:, 0] + di, base[:, 1] + dj
        d = np.hypot((ix + 0.5) * h - p[:, 0], (iy + 0.5) * h - p[:, 1])
        ok = d <= cell_radius
        codes.append((lab[ok] * span + (ix[ok] - lo[0])) * span + (iy[ok] - lo[1]))
    pix = np.unique(np.concatenate(codes))
    return np.bincount(pix // (span * span), minlength=c) * h * h


def clusters(
    r: Any,
    box: float,
    *,
    density_threshold: float | None = None,
    threshold_factor: float = 1.5,
    link_distance: float = 1.2,
    min_size: int = 3,
    radius: float = 1.5,
    cell_radius: float = 0.5,
    area_grid: float = 0.25,
) -> ClusterStats:
    """Dense clusters (nodules): friends-of-friends groups of high-density particles.

    1. ρ_i = :func:`local_density` (``radius``, box-edge corrected).
    2. Dense particles: ρ_i > ``density_threshold``, by default ``threshold_factor`` (1.5)
       × the mean density N/L². N/L² is conserved by the dynamics, so the default
       threshold is the same in every frame of a run.
    3. Dense particles closer than ``link_distance`` (1.2 d0) are linked; clusters are the
       connected components with at least ``min_size`` (3) cells.

    Why these defaults: 1.5 × the mean is above the density fluctuations of the initial
    random layer (99 % of its ρ_i, at R = 1.5, are below ≈ 1.4 × the mean, and the rare
    denser spots are too small to make a cluster of 3), yet it is reached
    inside every nodule of the paper's patterns; 1.2 d0 exceeds the neighbour spacing in
    a dense region (≤ 0.82 d0) but not the gaps between nodules; ``min_size`` = 3 drops
    pairs that are dense by chance. For spread over time (Y27632) pass a fixed
    ``density_threshold`` so that all frames use the same one; note that a nodule which
    spreads below the threshold stops being a cluster (watch ``count`` and ``fraction``
    together with ``mean_rg``).

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        density_threshold: absolute threshold, cells per d0² (overrides the factor).
        threshold_factor: threshold in units of N/L² when ``density_threshold`` is None.
        link_distance: linking length, d0.
        min_size: smallest cluster kept, cells (≥ 1).
        radius: neighbourhood radius of the local density, d0.
        cell_radius: cell radius of the footprint areas, d0.
        area_grid: pixel size of the footprint areas, d0.

    Returns:
        :class:`ClusterStats`.
    """
    p = _points(r)
    box = _check_box(box)
    if min_size < 1:
        raise ValueError(f"min_size {min_size} must be >= 1")
    n = len(p)
    rho = local_density(p, box, radius)
    thr = float(threshold_factor * n / box**2 if density_threshold is None else density_threshold)
    dense = np.flatnonzero(rho > thr)
    i, j = _pairs(p[dense], None, link_distance)
    root = _components(dense.size, i, j)
    _, comp, size = np.unique(root, return_inverse=True, return_counts=True)
    big = np.flatnonzero(size >= min_size)
    # order by decreasing size, ties by the lowest member (roots are the lowest members)
    first = np.full(size.size, np.iinfo(np.int64).max)
    np.minimum.at(first, comp, dense)
    big = big[np.lexsort((first[big], -size[big]))]
    relabel = np.full(size.size, -1, np.int64)
    relabel[big] = np.arange(big.size)
    labels = np.full(n, -1, np.int64)
    labels[dense] = relabel[comp]
    c = big.size
    member = np.flatnonzero(labels >= 0)
    lab = labels[member]
    sizes = np.bincount(lab, minlength=c).astype(np.int64)
    if c:
        cx = np.bincount(lab, p[member, 0], c) / sizes
        cy = np.bincount(lab, p[member, 1], c) / sizes
        centroids = np.stack([cx, cy], 1)
        dev = p[member] - centroids[lab]
        rg = np.sqrt(np.bincount(lab, np.einsum("ij,ij->i", dev, dev), c) / sizes)
        areas = _footprint(p[member], lab, c, cell_radius, area_grid)
        spacing = float(_nn_distance(centroids, box).mean()) if c >= 2 else math.nan
        mean_size, mean_rg, mean_area = float(sizes.mean()), float(rg.mean()), float(areas.mean())
    else:
        centroids = np.zeros((0, 2))
        rg = areas = np.zeros(0)
        spacing = mean_size = mean_rg = mean_area = math.nan
    return ClusterStats(
        labels=labels,
        count=int(c),
        sizes=sizes,
        mean_size=mean_size,
        centroids=centroids,
        radius_of_gyration=rg,
        mean_rg=mean_rg,
        areas=areas,
        mean_area=mean_area,
        spacing=spacing,
        fraction=float(member.size / n) if n else math.nan,
        density=rho,
        density_threshold=thr,
        link_distance=float(link_distance),
        min_size=int(min_size),
        radius=float(radius),
        cell_radius=float(cell_radius),
    )
