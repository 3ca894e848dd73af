"""Local number density of a particle configuration (NumPy, host side).

Definition (the paper gives none; the choice and its reasons):

* **Local density** ρ_i (:func:`local_density`): the number of particles within
  ``radius`` (default 1.5 d0) of particle i, itself included, divided by the area of the
  disc of that radius inside the box (and, optionally, outside the cell-free area). 1.5 d0
  holds the first shell of neighbours (≈ 7 cells at the layer density), so it resolves
  clusters of a few d0 while averaging over single-cell packing. Counting the particle
  itself makes the estimate unbiased for hard-core layers (each cell occupies its own
  ≈ 1/ρ of area): on a lattice the count is the Gauss circle count ≈ ρ π R². (For
  uncorrelated Poisson points it reads high by 1/(π R²) ≈ 0.14 cells/d0².)

Its upper percentiles track thinning piles (Y27632 makes nodules flatten and spread).

Units: positions and lengths in d0 (10 µm, one cell diameter), densities in cells per d0²
(1 cell/d0² is the default layer density N/L² = 400/20²), areas in d0². The box is the
square [0, L]², not periodic.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._spatial import _check_box, _pairs, _pixel_loop, _points


def _quadrant_area(x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """Signed ∫_0^x ∫_0^y 1[u² + v² < R²] dv du (a 2D antiderivative of the disc)."""
    s = np.sign(x) * np.sign(y)
    x = np.minimum(np.abs(x), radius)
    y = np.minimum(np.abs(y), radius)
    r2 = radius * radius
    xs = np.sqrt(np.maximum(r2 - y * y, 0.0))

    def prim(u):  # ∫_0^u sqrt(R² − t²) dt
        return 0.5 * (u * np.sqrt(np.maximum(r2 - u * u, 0.0)) + r2 * np.arcsin(u / radius))

    inside = x <= xs
    xe = np.where(inside, xs, x)
    area = np.where(inside, x * y, y * xs + prim(xe) - prim(xs))
    return s * area


def _disc_box_area(p: np.ndarray, box: float, radius: float) -> np.ndarray:
    """(N,) area of the disc of ``radius`` about each point inside [0, box]², d0².

    Points outside the box are clipped onto it first, so the area is ≥ π R²/4 when
    R ≤ L/2.
    """
    q = np.clip(p, 0.0, box)
    x0, y0 = -q[:, 0], -q[:, 1]
    x1, y1 = box - q[:, 0], box - q[:, 1]
    f = _quadrant_area
    return f(x1, y1, radius) - f(x0, y1, radius) - f(x1, y0, radius) + f(x0, y0, radius)


def local_density(
    r: Any, box: float, radius: float = 1.5, *, holes: np.ndarray | None = None
) -> np.ndarray:
    """Per-particle number density from the neighbours within ``radius``.

    ρ_i = (1 + #{j ≠ i : |r_j − r_i| < radius}) / A_i, where A_i is the area of the disc
    of ``radius`` about r_i inside the box [0, L]² (exact, closed form; particles outside
    the box are clipped onto it for the area). With ``holes`` the cell-free area inside
    the disc (pixels of the mask whose centres lie within ``radius``) is removed from A_i
    too, so particles at the edge of a hole are not diluted by the empty space; A_i is
    kept ≥ the area of the disc of radius min(0.5, radius) (never cell-free by the
    definition of :func:`hole_mask` with its default cell radius).

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        radius: neighbourhood radius, d0 (default 1.5: the first neighbour shell).
        holes: optional (n, n) bool cell-free mask of :func:`hole_mask` on the same box.

    Returns:
        (N,) float64 densities, cells per d0².
    """
    p = _points(r)
    box = _check_box(box)
    if not radius > 0:
        raise ValueError(f"radius {radius} must be positive")
    n = len(p)
    i, j = _pairs(p, None, radius)
    count = 1.0 + np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    area = _disc_box_area(p, box, radius)
    if holes is not None and n:
        holes = np.asarray(holes, bool)
        if holes.ndim != 2 or holes.shape[0] != holes.shape[1]:
            raise ValueError(f"holes must be a square (n, n) mask, got {holes.shape}")
        npx = holes.shape[0]
        h2 = (box / npx) ** 2
        cut = np.zeros(n)
        for idx, ix, iy, d in _pixel_loop(np.clip(p, 0.0, box), box, npx, radius):
            sel = holes[ix, iy] & (d < radius)
            cut += np.bincount(idx[sel], minlength=n) * h2
        floor = _disc_box_area(p, box, min(0.5, radius))
        area = np.maximum(area - cut, floor)
    return count / area
