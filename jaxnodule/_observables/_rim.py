"""Density at the rims of cell-free areas (NumPy, host side).

For F* < F0 dense clusters sit at the edges of cell-free areas, for F* > F0 the density
is more uniform (Fig. Ftgt): :func:`edge_contrast` and :func:`rim_stats` compare the
local density of the cells along the holes of :func:`._holes.hole_mask` with that of the
others.

Definition (the paper gives none; the choice and its reasons):

* **Edge contrast** (:func:`edge_contrast`): the mean local density of particles within
  ``width`` (1 d0) of a hole, divided by that of particles farther than 2 ``width`` from
  every hole. The local density is corrected for the cell-free area inside the
  neighbourhood disc (as for the box edge), so a uniform layer with a hole gives ≈ 1 and
  dense rims give > 1. NaN if there is no hole or either group is empty.

Units: positions and lengths in d0 (10 µm), densities in cells per d0².
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ._density import local_density
from ._holes import hole_mask
from ._spatial import _check_box, _pixel_loop, _points

__all__ = ["RimStats", "edge_contrast", "rim_stats"]


def _distance_to_mask(p: np.ndarray, mask: np.ndarray, box: float, reach: float) -> np.ndarray:
    """(N,) distance from each particle to the nearest True pixel centre (inf if > reach)."""
    n = mask.shape[0]
    best = np.full(len(p), np.inf)
    for idx, ix, iy, d in _pixel_loop(np.clip(p, 0.0, box), box, n, reach):
        sel = mask[ix, iy]
        np.minimum.at(best, idx[sel], d[sel])
    return best


def _hole_distances(r, box, width, grid, empty_radius, cell_radius, holes):
    """Points, box, cell-free mask and each point's distance to it (None without holes).

    Distances are exact up to 2 ``width`` plus a pixel, ``inf`` beyond (all that the rim
    and interior groups of :func:`edge_contrast` and :func:`rim_stats` need).
    """
    p = _points(r)
    box = _check_box(box)
    if holes is None:
        holes = hole_mask(p, box, grid=grid, empty_radius=empty_radius, cell_radius=cell_radius)
    holes = np.asarray(holes, bool)
    if not holes.any():
        return p, box, holes, None
    return p, box, holes, _distance_to_mask(p, holes, box, 2.0 * width + box / holes.shape[0])


def edge_contrast(
    r: Any,
    box: float,
    *,
    width: float = 1.0,
    radius: float = 1.5,
    grid: float = 0.5,
    empty_radius: float = 1.0,
    cell_radius: float = 0.5,
    holes: np.ndarray | None = None,
) -> float:
    """Density at the edges of cell-free areas relative to the density away from them.

    ⟨ρ_i⟩ over particles within ``width`` of the cell-free area, divided by ⟨ρ_i⟩ over
    particles farther than 2 ``width`` from it. Distances are to the nearest cell-free
    pixel centre; ρ_i is :func:`local_density` with the cell-free area removed from the
    neighbourhood disc (like the box edge), so a uniform layer with a hole in it gives ≈ 1,
    dense rims around holes (F* < F0) give > 1. With ``width`` = 1 d0 the near group is
    the first row of cells along the hole edge (which lies 0.5 d0 from their centres).

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        width: w, d0.
        radius: neighbourhood radius of the local density, d0.
        grid, empty_radius, cell_radius: of :func:`hole_mask` (ignored with ``holes``).
        holes: precomputed (n, n) cell-free mask of this configuration.

    Returns:
        The ratio; NaN if there is no cell-free area or no particle in either group.
    """
    p, box, holes, dist = _hole_distances(r, box, width, grid, empty_radius, cell_radius, holes)
    if dist is None or len(p) == 0:
        return math.nan
    near = dist <= width
    far = dist > 2.0 * width
    if not near.any() or not far.any():
        return math.nan
    rho = local_density(p, box, radius, holes=holes)
    return float(rho[near].mean() / rho[far].mean())


class RimStats(NamedTuple):
    """How cells are distributed about the cell-free areas (Fig. Ftgt).

    Attributes:
        rim_enrichment: ⟨ρ_i⟩ over the cells within ``width`` of a cell-free area,
            divided by ⟨ρ_i⟩ over all cells (the same estimator on both sides, so its
            self-count and lattice biases cancel). ≈ 1 for a uniform layer with holes
            cut into it; > 1 when dense clusters line the holes (the paper's F* < F0
            morphology). NaN without holes or rim cells.
        interior_fraction: fraction of the cells farther than 2 ``width`` from every
            cell-free area: the layer "far from such boundaries" (the paper's asterisk).
            Near 0 when every cell sits in a strand or nodule next to a hole (F* > F0).
        density_cv: standard deviation over mean of ρ_i over all cells: 0 for a uniform
            layer (holes do not count, their area is removed from each disc); larger
            when dense rims coexist with sparse interiors ("for F* > F0 the density is
            more uniformly high").
    """

    rim_enrichment: float
    interior_fraction: float
    density_cv: float


def rim_stats(
    r: Any,
    box: float,
    *,
    width: float = 1.0,
    radius: float = 1.5,
    grid: float = 0.5,
    empty_radius: float = 1.0,
    cell_radius: float = 0.5,
    holes: np.ndarray | None = None,
) -> RimStats:
    """Rim density against all cells, the fraction of cells far from holes, and the CV.

    Unlike :func:`edge_contrast`, whose reference group (cells farther than 2 ``width``
    from a hole) can be a few per cent of the cells in strongly patterned layers, the
    reference here is every cell, so layers at equal S can be compared whatever their
    hole geometry. ρ_i is :func:`local_density` with the cell-free area removed from each
    disc.

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        width: rim width w, d0 (1: the first row of cells along a hole edge).
        radius: neighbourhood radius of the local density, d0.
        grid, empty_radius, cell_radius: of :func:`hole_mask` (ignored with ``holes``).
        holes: precomputed (n, n) cell-free mask of this configuration.

    Returns:
        :class:`RimStats`.
    """
    p, box, holes, dist = _hole_distances(r, box, width, grid, empty_radius, cell_radius, holes)
    if len(p) == 0:
        return RimStats(math.nan, math.nan, math.nan)
    rho = local_density(p, box, radius, holes=holes)
    cv = float(rho.std() / rho.mean())
    if dist is None:
        return RimStats(math.nan, 1.0, cv)
    near = dist <= width
    rim = float(rho[near].mean() / rho.mean()) if near.any() else math.nan
    return RimStats(rim, float(np.mean(dist > 2.0 * width)), cv)
