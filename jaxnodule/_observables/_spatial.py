"""Spatial primitives of the pattern observables (NumPy, host side).

Checks of the positions and the box, neighbour pairs by cell lists (grid hashing),
connected components by vectorised union-find, and the pixel grid over the box with the
stencil loop that visits the pixel centres near each particle. :mod:`._density`,
:mod:`._clusters`, :mod:`._holes`, :mod:`._rim` and :mod:`._spectrum` build on them.

Units: positions and lengths in d0 (10 µm, one cell diameter). The box is the square
[0, L]², not periodic (the simulated layer has a fixed boundary band).

Neighbour queries use cell lists (grid hashing) and the pixel work is per particle or per
pixel, so every observable built on these is O(N + (L/grid)²) in time and memory for a
bounded density.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

_OFFSETS_HALF = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))
_OFFSETS_FULL = tuple((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1))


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
