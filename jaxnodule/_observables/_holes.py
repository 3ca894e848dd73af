"""Cell-free areas (holes) of a particle configuration (NumPy, host side).

For F* < F0 dense clusters sit at the edges of cell-free areas (Fig. Ftgt); Y27632 makes
nodules spread and re-cover the substrate. :func:`hole_mask` rasterises the cell-free
area, :func:`hole_fraction` its share of the box and :func:`hole_areas` the areas of its
connected regions; the density along their edges is in :mod:`._rim`.

Definition (the paper gives none; the choice and its reasons):

* **Cell-free area** (:func:`hole_mask`): cells are discs of radius ``cell_radius``
  (0.5 d0) around the particles; a point is cell-free if it lies in a disc of radius
  ``empty_radius − cell_radius`` that overlaps no cell, i.e. whose centre is farther than
  ``empty_radius`` (1 d0) from every particle. With the defaults a hole is a place where a
  whole cell would fit but none is; gaps between neighbours of a uniform layer
  (spacing ≈ 1 d0, largest gap centre ≈ 0.7 d0 from the nearest cell) are not holes.
  The edge of a hole runs ``cell_radius`` from the centres of the cells that bound it.

Units: positions and lengths in d0 (10 µm), areas in d0². The box is the square [0, L]².
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._spatial import _check_box, _components, _grid, _pixel_loop, _points

__all__ = ["hole_areas", "hole_fraction", "hole_mask"]


def _dilate(mask: np.ndarray, reach_px: float) -> np.ndarray:
    """Union of discs of radius ``reach_px`` (pixels) about the True pixels."""
    m = int(math.floor(reach_px))
    if m < 1 or not mask.any():
        return mask.copy()
    nx, ny = mask.shape
    pad = np.pad(mask, m)
    out = np.zeros_like(mask)
    for di in range(-m, m + 1):
        for dj in range(-m, m + 1):
            if di * di + dj * dj <= reach_px * reach_px:
                out |= pad[m + di : m + di + nx, m + dj : m + dj + ny]
    return out


def hole_mask(
    r: Any, box: float, *, grid: float = 0.5, empty_radius: float = 1.0, cell_radius: float = 0.5
) -> np.ndarray:
    """Cell-free area on a pixel grid over the box.

    The grid has n = round(L/grid) pixels per side (pixel size h = L/n ≈ ``grid``),
    pixel (a, b) centred at ((a + ½) h, (b + ½) h); ``mask[a, b]`` is indexed (x, y).
    A pixel is *empty* if its centre is farther than ``empty_radius`` from every particle.
    Cells are discs of ``cell_radius`` about the particles, so a disc of radius
    ``empty_radius − cell_radius`` about an empty centre overlaps no cell; the cell-free
    area is the union of those discs (the empty pixels dilated by that radius), whose edge
    runs ``cell_radius`` from the particles that bound it. With the defaults (1 and 0.5
    d0) a hole is any place a whole cell would fit without overlapping one; a uniform
    layer at 1 cell/d0² has none.

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        grid: pixel size (approximate), d0.
        empty_radius: clearance from every particle that makes a pixel empty, d0.
        cell_radius: cell radius, d0; ``empty_radius ≤ cell_radius`` gives the empty
            pixels undilated.

    Returns:
        (n, n) bool, True where cell-free.
    """
    p = _points(r)
    box = _check_box(box)
    n, h = _grid(box, grid)
    covered = np.zeros((n, n), bool)
    for _, ix, iy, _d in _pixel_loop(p, box, n, empty_radius):
        covered[ix, iy] = True
    return _dilate(~covered, (empty_radius - cell_radius) / h)


def hole_fraction(r: Any, box: float, **kwargs: Any) -> float:
    """Fraction of the box area that is cell-free (``kwargs`` of :func:`hole_mask`)."""
    return float(hole_mask(r, box, **kwargs).mean())


def hole_areas(mask: np.ndarray, box: float) -> np.ndarray:
    """Areas of the connected cell-free regions (4-connected pixels), d0², largest first.

    Args:
        mask: (n, n) bool from :func:`hole_mask`.
        box: side length L, d0.

    Returns:
        (H,) float64 areas, H = number of holes.
    """
    mask = np.asarray(mask, bool)
    n = mask.shape[0]
    idx = np.flatnonzero(mask.ravel())
    if idx.size == 0:
        return np.zeros(0)
    node = np.full(mask.size, -1, np.int64)
    node[idx] = np.arange(idx.size)
    grid = node.reshape(mask.shape)
    ei, ej = [], []
    for a, b in ((grid[1:, :], grid[:-1, :]), (grid[:, 1:], grid[:, :-1])):
        ok = (a >= 0) & (b >= 0)
        ei.append(a[ok])
        ej.append(b[ok])
    root = _components(idx.size, np.concatenate(ei), np.concatenate(ej))
    _, count = np.unique(root, return_counts=True)
    return np.sort(count)[::-1] * (box / n) ** 2
