"""Clusters, holes and pattern length scales of a particle configuration (NumPy, host side).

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

Definitions (the paper gives none; the choices and their reasons):

* **Local density** ρ_i (:func:`local_density`): the number of particles within
  ``radius`` (default 1.5 d0) of particle i, itself included, divided by the area of the
  disc of that radius inside the box (and, optionally, outside the cell-free area). 1.5 d0
  holds the first shell of neighbours (≈ 7 cells at the layer density), so it resolves
  clusters of a few d0 while averaging over single-cell packing. Counting the particle
  itself makes the estimate unbiased for hard-core layers (each cell occupies its own
  ≈ 1/ρ of area): on a lattice the count is the Gauss circle count ≈ ρ π R². (For
  uncorrelated Poisson points it reads high by 1/(π R²) ≈ 0.14 cells/d0².)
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
* **Cell-free area** (:func:`hole_mask`): cells are discs of radius ``cell_radius``
  (0.5 d0) around the particles; a point is cell-free if it lies in a disc of radius
  ``empty_radius − cell_radius`` that overlaps no cell, i.e. whose centre is farther than
  ``empty_radius`` (1 d0) from every particle. With the defaults a hole is a place where a
  whole cell would fit but none is; gaps between neighbours of a uniform layer
  (spacing ≈ 1 d0, largest gap centre ≈ 0.7 d0 from the nearest cell) are not holes.
  The edge of a hole runs ``cell_radius`` from the centres of the cells that bound it.
* **Edge contrast** (:func:`edge_contrast`): the mean local density of particles within
  ``width`` (1 d0) of a hole, divided by that of particles farther than 2 ``width`` from
  every hole. The local density is corrected for the cell-free area inside the
  neighbourhood disc (as for the box edge), so a uniform layer with a hole gives ≈ 1 and
  dense rims give > 1. NaN if there is no hole or either group is empty.
* **Characteristic spacing** (:func:`characteristic_spacing`): the dominant wavelength
  2π/k* of the radially averaged structure factor of the binned density field, k* the
  highest peak between wavelengths 2 d0 (single-cell packing excluded) and L/2, refined
  below the shell width 2π/L on the zero-padded transform (the box is not periodic). It
  complements the centroid spacing of :func:`clusters` without any threshold.

Neighbour queries use cell lists (grid hashing) and the pixel work is per particle or per
pixel, so every function is O(N + (L/grid)²) in time and memory for a bounded density;
:func:`summarize` of N = 25,000 points in L = 158 takes ≈ 0.5 s on one core.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ClusterStats",
    "characteristic_spacing",
    "clusters",
    "edge_contrast",
    "hole_areas",
    "hole_fraction",
    "hole_mask",
    "local_density",
    "RimStats",
    "rim_stats",
    "structure_factor",
    "summarize",
    "summarize_series",
]

_OFFSETS_HALF = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))
_OFFSETS_FULL = tuple((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1))


# --------------------------------------------------------------------------- helpers


def _points(r: Any) -> np.ndarray:
    """(N, 2) float64 copy-free view of positions; raises on bad shape or non-finite."""
    p = np.asarray(r, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("positions contain NaN or inf")
    return p


def _check_box(box: float) -> float:
    box = float(box)
    if not box > 0:
        raise ValueError(f"box L={box} must be positive")
    return box


def _pairs(a: np.ndarray, b: np.ndarray | None, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs closer than ``cutoff``, by a hashed cell list of cell size ``cutoff``.

    Args:
        a: (Na, 2) query points.
        b: (Nb, 2) points, or ``None`` for pairs within ``a`` (each unordered pair i ≠ j
            once, in either order).
        cutoff: distance, d0 (strict: |a_i − b_j| < cutoff).

    Returns:
        (i, j) int64 arrays, indices into ``a`` and ``b`` (or both into ``a``).
    """
    same = b is None
    b = a if same else b
    empty = np.zeros(0, np.int64)
    if len(a) == 0 or len(b) == 0 or not cutoff > 0:
        return empty, empty
    lo = np.minimum(a.min(0), b.min(0))
    ca = np.floor((a - lo) / cutoff).astype(np.int64) + 1
    cb = ca if same else np.floor((b - lo) / cutoff).astype(np.int64) + 1
    ny = int(max(ca[:, 1].max(), cb[:, 1].max())) + 2
    kb = cb[:, 0] * ny + cb[:, 1]
    order = np.argsort(kb, kind="stable")
    keys, first, count = np.unique(kb[order], return_index=True, return_counts=True)
    out_i, out_j = [], []
    c2 = cutoff * cutoff
    for dx, dy in _OFFSETS_HALF if same else _OFFSETS_FULL:
        kq = (ca[:, 0] + dx) * ny + (ca[:, 1] + dy)
        pos = np.minimum(np.searchsorted(keys, kq), len(keys) - 1)
        src = np.flatnonzero(keys[pos] == kq)
        if src.size == 0:
            continue
        cnt = count[pos[src]]
        ii = np.repeat(src, cnt)
        within = np.arange(ii.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        jj = order[np.repeat(first[pos[src]], cnt) + within]
        d = a[ii] - b[jj]
        keep = np.einsum("ij,ij->i", d, d) < c2
        if same and dx == 0 and dy == 0:
            keep &= ii < jj
        out_i.append(ii[keep])
        out_j.append(jj[keep])
    if not out_i:
        return empty, empty
    return np.concatenate(out_i), np.concatenate(out_j)


def _components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected components of the graph on n nodes with edges (i, j).

    Vectorised union-find: every round hooks the larger of two different roots of an edge
    onto the smaller (any winner among duplicates is valid) and compresses paths fully.

    Returns:
        (n,) int64 root label of each node (the smallest node index of its component).
    """
    parent = np.arange(n, dtype=np.int64)
    if i.size == 0:
        return parent
    while True:
        pi, pj = parent[i], parent[j]
        diff = pi != pj
        if not diff.any():
            return parent
        lo = np.minimum(pi[diff], pj[diff])
        hi = np.maximum(pi[diff], pj[diff])
        parent[hi] = lo
        while True:
            pp = parent[parent]
            if np.array_equal(pp, parent):
                break
            parent = pp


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


def _grid(box: float, grid: float) -> tuple[int, float]:
    """Pixel count per side and pixel size of a grid tiling [0, box]²."""
    if not grid > 0:
        raise ValueError(f"grid spacing {grid} must be positive")
    n = max(1, int(round(box / grid)))
    return n, box / n


def _stencil(reach: float, h: float) -> np.ndarray:
    """(S, 2) integer pixel offsets covering every pixel centre within ``reach`` of a point
    inside the central pixel."""
    m = int(math.ceil(reach / h)) + 1
    o = np.arange(-m, m + 1)
    return np.stack(np.meshgrid(o, o, indexing="ij"), -1).reshape(-1, 2)


def _pixel_loop(p: np.ndarray, box: float, n: int, reach: float):
    """Yield (particle index, pixel index x, pixel index y, distance) for the pixel centres
    within ``reach`` of each particle (one stencil offset at a time; O(N) memory)."""
    h = box / n
    base = np.floor(p / h).astype(np.int64)
    for di, dj in _stencil(reach, h):
        ix = base[:, 0] + di
        iy = base[:, 1] + dj
        ok = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
        cx = (ix + 0.5) * h - p[:, 0]
        cy = (iy + 0.5) * h - p[:, 1]
        d = np.hypot(cx, cy)
        ok &= d <= reach
        idx = np.flatnonzero(ok)
        if idx.size:
            yield idx, ix[idx], iy[idx], d[idx]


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


# ---------------------------------------------------------------------- local density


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


# -------------------------------------------------------------------------- clusters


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


# ----------------------------------------------------------------------------- holes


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


# ------------------------------------------------------------------ structure factor


def _spectrum(p: np.ndarray, box: float, bin: float, pad: int = 1):
    """|FFT|²/N of the binned, mean-subtracted density field, zero-padded ``pad`` times.

    Returns:
        (|k| flat, power flat, Δk = 2π/L, bins per side n).
    """
    n, h = _grid(box, bin)
    n = max(n, 2)
    h = box / n
    idx = np.clip(np.floor(np.clip(p, 0.0, box) / h).astype(np.int64), 0, n - 1)
    counts = np.bincount(idx[:, 0] * n + idx[:, 1], minlength=n * n).reshape(n, n)
    f = counts - counts.mean()
    power = np.abs(np.fft.fft2(f, s=(pad * n, pad * n))) ** 2 / max(len(p), 1)
    k1 = 2.0 * np.pi * np.fft.fftfreq(pad * n, d=h)
    kk = np.hypot(k1[:, None], k1[None, :])
    return kk.ravel(), power.ravel(), 2.0 * np.pi / box, n


def _shells(kk: np.ndarray, power: np.ndarray, width: float, m: int):
    """Shell averages over |k| ∈ [(j − ½) width, (j + ½) width), j = 0 … m.

    Returns:
        (count, mean |k|, mean power), each (m + 1,).
    """
    shell = np.rint(kk / width).astype(np.int64)
    sel = shell <= m
    cnt = np.bincount(shell[sel], minlength=m + 1)
    k = np.bincount(shell[sel], kk[sel], m + 1) / np.maximum(cnt, 1)
    s = np.bincount(shell[sel], power[sel], m + 1) / np.maximum(cnt, 1)
    return cnt, k, s


def structure_factor(r: Any, box: float, *, bin: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Radially averaged structure factor of the binned density field.

    Particles are counted in square bins of size ≈ ``bin`` tiling [0, L]² (the box is
    not periodic; the mean count is subtracted), S(k) = |FFT(counts − mean)|²/N is
    averaged over shells |k| ∈ [(m − ½)Δk, (m + ½)Δk), Δk = 2π/L, m = 1 … n/2.

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        bin: bin size, d0.

    Returns:
        (k, S): (M,) mean |k| of each shell, rad/d0, and (M,) S(k) (≈ 1 for uncorrelated
        points at small k, lowered at large k by the binning).
    """
    p = _points(r)
    box = _check_box(box)
    kk, power, dk, n = _spectrum(p, box, bin)
    cnt, k, s = _shells(kk, power, dk, n // 2)
    ok = cnt[1:] > 0
    return k[1:][ok], s[1:][ok]


def characteristic_spacing(
    r: Any,
    box: float,
    *,
    bin: float = 0.5,
    min_wavelength: float = 2.0,
    max_wavelength: float | None = None,
    pad: int = 4,
) -> float:
    """Dominant wavelength of the density pattern, 2π/k*, d0.

    1. Peak: the shell m* of :func:`structure_factor` (width Δk = 2π/L) with the highest
       S(k) among wavelengths 2π/(m Δk) in [``min_wavelength``, ``max_wavelength``]
       (2 d0 excludes the packing of single cells; the default L/2 the box scale). It must
       be a local maximum of S(k), else there is no peak.
    2. Refinement: the box is not periodic, so a pattern whose period does not divide L
       has its peak between shells. The field is zero-padded ``pad`` times (the Fourier
       transform of the field in the box sampled at Δk/pad), radially averaged in shells
       Δk/pad wide, and k* is the vertex of the parabola through the highest fine shell
       within (m* ± 1) Δk and its two neighbours.

    For a square lattice of clusters of period P this is P; for a hexagonal one with
    neighbour distance a it is (√3/2) a (the row spacing).

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        bin: density bin size, d0.
        min_wavelength, max_wavelength: wavelength window, d0 (default max L/2).
        pad: zero-padding factor of the refinement (≥ 1; lowered so the padded grid
            stays ≤ 2048 per side).

    Returns:
        The wavelength, d0; NaN if no shell lies in the window, the field is uniform, or
        the highest shell in the window is not a local maximum of S(k) (no peak: e.g. a
        featureless layer, whose S(k) rises towards the cell-packing peak at ≈ 1 d0).
    """
    p = _points(r)
    box = _check_box(box)
    if len(p) == 0:
        return math.nan
    lmax = box / 2.0 if max_wavelength is None else float(max_wavelength)
    kk, power, dk, n = _spectrum(p, box, bin)
    m = n // 2
    cnt, _, s = _shells(kk, power, dk, m)
    shells = np.arange(m + 1)
    lam = 2.0 * np.pi / (np.maximum(shells, 1) * dk)
    ok = (shells >= 1) & (cnt > 0) & (lam >= min_wavelength) & (lam <= lmax)
    if not ok.any() or not s[ok].max() > 1e-12 * s.max():
        return math.nan  # no shell in the window, or no power there (uniform field)
    best = int(shells[ok][np.argmax(s[ok])])
    # a peak must be a local maximum of S(k); a featureless layer's S rises towards the
    # packing peak, so its maximum in the window sits on the window edge and is no peak
    if (best < m and cnt[best + 1] and s[best + 1] > s[best]) or (
        best > 1 and s[best - 1] > s[best]
    ):
        return math.nan
    pad = max(1, min(int(pad), 2048 // n))
    if pad > 1:
        kk, power, _, _ = _spectrum(p, box, bin, pad)
    fine = dk / pad
    cntf, _, sf = _shells(kk, power, fine, (best + 1) * pad + 1)
    j = np.arange(sf.size)
    win = (cntf > 0) & (j >= (best - 1) * pad) & (j <= (best + 1) * pad) & (j >= 1)
    jb = int(j[win][np.argmax(sf[win])])
    x = float(jb)
    if 1 <= jb - 1 and jb + 1 < sf.size and cntf[jb - 1] and cntf[jb + 1]:
        a, b, c = sf[jb - 1], sf[jb], sf[jb + 1]
        den = a - 2.0 * b + c
        if den < 0:
            x += float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return 2.0 * np.pi / (x * fine)


# -------------------------------------------------------------------------- summaries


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
