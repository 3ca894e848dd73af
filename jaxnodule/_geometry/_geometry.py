"""Voronoi (Delaunay) neighbour pairs computed inside ``jit``.

Link insertion events need the set of Voronoi-neighbour pairs closer than ``d_max``
(paper, section "Computational model"), recomputed as particles move. This module finds
them with fixed-size arrays only, so it runs under ``jax.jit``/``jax.vmap``, costs O(N), and
never drops an answer silently: every result that could not be certified is flagged.

Pipeline (all shapes static):

1. **Cell list** (:class:`CellGrid`): particles are sorted by cell id into a
   ``(n_cells, capacity)`` table; each particle gathers the particles of its 3x3 cell block
   as *candidates* (``C = 9 * capacity``). Cell overflow and particles outside the grid are
   flagged. An O(N^2) brute-force candidate path exists for small N and tests.
2. **Sector witness list** (:func:`neighbor_list`): the plane around particle ``i`` is cut
   into ``sectors`` equal angular sectors and the ``per_sector`` nearest candidates of each
   sector are kept as *witnesses* (``K = sectors * per_sector`` per particle). For each
   sector the distance of the nearest candidate that was *not* kept is recorded (the
   *coverage*). Unlike a fixed-radius list, K does not grow when particles cluster, and a
   particle at the rim of a dense cluster still sees the few particles across a hole.
3. **Edge test** (:func:`delaunay_mask`): every witness ``j`` of ``i`` is tested as an edge
   against all other witnesses ``k``. Circles through ``i`` and ``j`` have centres
   ``c(t) = m + t * perp(j - i)``; witness ``k`` is inside circle(t) iff ``a_k < t b_k`` with
   (``i`` at the origin, ``v = j - i``, ``p = k - i``) ``a_k = p.(p - v)`` and
   ``b_k = 2 v x p``. The edge is a Voronoi edge iff
   ``t_lo = max_{b<0} a/b  <  t_hi = min_{b>0} a/b`` (strictly: four co-circular points share a
   Voronoi *vertex*, not an edge), with collinear points on the open segment blocking it.
4. **Certificates.** Witnesses are real particles, so "not an edge" is always final. "Edge"
   is reported only if (a) the smallest empty circle through ``i`` and ``j`` lies inside the
   region where *all* particles are known (witnesses, plus coverage per sector, plus the
   cell block), and (b) row ``i`` is *complete*: the "flower" of ``i`` (union of the
   circumcircles of its witness-Voronoi cell, which contains every point that could still be
   a Voronoi neighbour) holds no unseen particle closer than ``max_distance``.
5. **Second chance.** Up to ``fallback_capacity`` pairs (near-degenerate or uncertified)
   are re-tested against all candidates of both ends' cell blocks, and up to as many
   incomplete rows have their actual unseen candidates checked against the flower (the
   nearest few tested as edges). What still fails sets ``insufficient_witnesses`` (raise
   ``per_sector`` or the cell size); nothing is dropped silently.
6. **Reuse.** A :class:`NeighborList` stays usable after particles move: bounds are widened
   by the largest displacement (a skin), so the per-event call is :func:`delaunay_mask`
   alone, and the list is rebuilt only when flags rise.

Floating-point robustness (w.r.t. the input coordinates taken as exact):

* Each ratio ``a_k/b_k`` carries a forward error bound (coordinate differences, products
  and the division are all accounted for). The side of ``k`` (``b`` vs. its bound) and the
  comparison ``t_lo < t_hi`` are decided on intervals, so a decided answer is the answer of
  exact arithmetic.
* When the intervals overlap (near co-circular points) the two extreme witnesses
  ``k_L, k_R`` are, if provably unique, handed to the in-circle determinant
  ``incircle(i, j, k_L, k_R)`` evaluated in coordinates relative to ``i`` with Shewchuk's
  stage-A error bound ``(10 + 96u) u * permanent`` (``u`` = unit round-off). Its sign, when
  outside the bound, is exact.
* Anything still undecided is *ambiguous*: reported in ``ambiguous`` and the
  ``degenerate`` flag, never in ``mask``. In float64 this only happens for points
  co-circular to ~1e-13 relative (e.g. exact lattices, where no Voronoi edge exists and
  ``scipy``/Qhull picks an arbitrary diagonal); in float32 the band is ~1e-5 relative.
  Certificates use a relative safety margin of ``64 * eps``.
* FMA contraction by XLA only removes roundings, so the bounds remain valid.

Units: positions and distances in the simulation length unit ``d0`` (cell size).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import GeometryError

__all__ = [
    "CellGrid",
    "DelaunayMask",
    "DelaunayPairs",
    "NeighborList",
    "VoronoiCandidates",
    "cell_grid",
    "cell_grid_for",
    "delaunay_mask",
    "delaunay_pairs",
    "neighbor_list",
    "raise_on_overflow",
    "voronoi_candidates",
]

DEFAULT_SECTORS = 8
DEFAULT_PER_SECTOR = 3
#: Default cell size relative to ``max_distance``. It must exceed 1 so that the 3x3 block
#: always covers the disc of radius ``max_distance`` (completeness); the extra room lets
#: the empty circles of edges along holes be certified.
DEFAULT_CELL_FACTOR = 1.5
#: Angular half-widths, as fractions of a sector, of the bands along sector edges whose
#: nearest non-witness the list records (``NeighborList.edge_coverage``): a stale list whose
#: particles moved by delta uses the narrowest band that a turn of asin(2 delta / coverage)
#: cannot leave. At most a quarter sector, so a direction is near one edge only.
_EDGE_BANDS = (1 / 4, 1 / 16, 1 / 64)


# ----------------------------------------------------------------------------------------
# Cell grid
# ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """Uniform cell grid used to gather candidates (a pytree).

    ``shape`` and ``capacity`` are static (they fix array shapes); ``origin`` and
    ``cell_size`` are array leaves, so a grid can be passed straight into a jitted function
    and moved/rescaled without recompiling.

    Attributes:
        origin: (2,) lower-left corner of cell (0, 0), length units.
        lo: (2,) lower corner of the box all particles must lie in (checked:
            ``out_of_grid``). Space outside the box counts as known to be empty, which lets
            edges on the layer boundary be certified.
        hi: (2,) upper corner of that box.
        cell_size: () cell edge length, length units. Should exceed ``max_distance``
            (see :data:`DEFAULT_CELL_FACTOR`); smaller cells are legal but raise the
            ``insufficient_witnesses`` flag whenever the block is too small.
        shape: (nx, ny) number of cells, static.
        capacity: maximum number of particles per cell, static. Exceeding it sets
            ``cell_overflow``.
    """

    origin: jax.Array
    cell_size: jax.Array
    lo: jax.Array
    hi: jax.Array
    shape: tuple[int, int]
    capacity: int


jax.tree_util.register_dataclass(
    CellGrid, data_fields=["origin", "cell_size", "lo", "hi"], meta_fields=["shape", "capacity"]
)


def cell_grid(lo, hi, cell_size: float, capacity: int) -> CellGrid:
    """Grid covering the box ``[lo, hi]`` (host helper, e.g. for the simulation box).

    Args:
        lo: (2,) lower corner of the region particles may occupy.
        hi: (2,) upper corner.
        cell_size: cell edge length (>= ``max_distance``; ``1.5 * max_distance`` is a good
            default).
        capacity: particles per cell. For a layer that may compress to local spacing
            ``s``, ``~1.3 * cell_size**2 / s**2`` (hexagonal packing plus headroom).

    Returns:
        A :class:`CellGrid`. The grid is padded by one cell-size fraction on each side so
        that particles exactly on ``hi`` are inside.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    cell_size = float(cell_size)
    pad = 1e-6 * cell_size + 1e-9 * float(np.max(np.abs(np.concatenate([lo, hi]))))
    origin = lo - pad
    shape = tuple(int(n) for n in np.floor((hi + pad - origin) / cell_size).astype(int) + 1)
    return CellGrid(
        origin=jnp.asarray(origin),
        cell_size=jnp.asarray(cell_size),
        lo=jnp.asarray(lo),
        hi=jnp.asarray(hi),
        shape=(max(shape[0], 1), max(shape[1], 1)),
        capacity=int(capacity),
    )


def cell_grid_for(positions, cell_size: float, capacity: int | None = None) -> CellGrid:
    """Grid fitted to concrete ``positions`` (host helper; not for traced values).

    Args:
        positions: (N, 2) concrete array.
        cell_size: cell edge length.
        capacity: particles per cell; default ``max(8, ceil(1.5 * max occupancy) + 2)``.

    Returns:
        A :class:`CellGrid` covering the bounding box of ``positions``.
    """
    p = np.asarray(positions, dtype=np.float64)
    grid = cell_grid(p.min(axis=0), p.max(axis=0), cell_size, capacity or 1)
    if capacity is None:
        c = np.floor((p - np.asarray(grid.origin)) / cell_size).astype(np.int64)
        c = np.clip(c, 0, np.asarray(grid.shape) - 1)
        occ = np.bincount(c[:, 0] * grid.shape[1] + c[:, 1]).max() if len(p) else 0
        grid = dataclasses.replace(grid, capacity=max(8, math.ceil(1.5 * occ) + 2))
    return grid


# ----------------------------------------------------------------------------------------
# Sector witness list
# ----------------------------------------------------------------------------------------


class NeighborList(NamedTuple):
    """Per-particle sector witness list.

    Attributes:
        idx: (N, K) int32 witness indices, ``K = sectors * per_sector``, slot
            ``s * per_sector + r`` is the r-th nearest particle in sector ``s``; padded
            with ``N``.
        coverage: (N, S) squared distance of the nearest candidate of each sector that is
            *not* a witness (``inf`` if none): every particle in sector ``s`` closer than
            this and inside the block is a witness.
        block_lo: (N, 2) lower corner of the region where all particles were known at
            build time (the 3x3 cell block), absolute, shrunk by a rounding tolerance;
            ``-inf`` at the grid border or for the brute-force path.
        block_hi: (N, 2) upper corner, as ``block_lo``.
        cell_overflow: () bool, some cell held more than ``capacity`` particles (some
            candidates were dropped: results are unreliable).
        out_of_grid: () bool, some particle lies outside the grid (or is not finite).
        edge_coverage: (N, S, L) squared distance of the nearest non-witness candidate
            whose direction lies within ``_EDGE_BANDS[l]`` sectors of the lower edge of
            sector ``s`` (on either side; ``inf`` if none). It lets a slightly stale list
            keep most of its coverage (see :func:`delaunay_mask`): a particle that was
            not a witness can only have crossed into a sector from such a band.
        candidates: (N, C) int32 all particles of the cell block (padded with ``N``),
            used to settle the few cases the sector coverage cannot certify.
        grid_lo: (2,) ``CellGrid.lo`` enlarged by a rounding tolerance; no particle lies
            outside the box (else ``out_of_grid``), so that space counts as seen.
            ``-inf`` for the brute-force path.
        grid_hi: (2,) upper corner, as ``grid_lo``.
        reference: (N, 2) positions the list was built from. :func:`delaunay_mask` may be
            called with moved positions: it widens every bound by the largest displacement
            (like a neighbour-list skin), so a stale list is never wrong, only flagged more
            often; rebuild when ``insufficient_witnesses`` fires.
    """

    idx: jax.Array
    coverage: jax.Array
    edge_coverage: jax.Array
    block_lo: jax.Array
    block_hi: jax.Array
    cell_overflow: jax.Array
    out_of_grid: jax.Array
    candidates: jax.Array
    grid_lo: jax.Array
    grid_hi: jax.Array
    reference: jax.Array


def _sector(x, y, sectors: int):
    return _sector_of(jnp.arctan2(y, x), sectors)


def _sector_of(ang, sectors: int):
    s = jnp.floor(ang * (sectors / (2 * math.pi))).astype(jnp.int32)
    return jnp.clip(jnp.mod(s, sectors), 0, sectors - 1)


def _cell_candidates(positions, grid: CellGrid):
    """Candidates from the 3x3 cell block: (N, 9*cap) idx, block bounds, flags."""
    n = positions.shape[0]
    dt = positions.dtype
    nx, ny = grid.shape
    cap = grid.capacity
    ncell = nx * ny
    nvec = jnp.array([nx, ny], jnp.int32)
    origin = jnp.asarray(grid.origin, dt)
    cs = jnp.asarray(grid.cell_size, dt)

    f = (positions - origin) / cs
    finite = jnp.all(jnp.isfinite(f), axis=1)
    # Clip before the int cast: casting huge/NaN floats is undefined.
    fc = jnp.clip(jnp.floor(jnp.where(finite[:, None], f, 0)), -1, nvec.astype(dt))
    ci = fc.astype(jnp.int32)
    inside = finite & jnp.all((ci >= 0) & (ci < nvec), axis=1)
    inside = inside & jnp.all((positions >= grid.lo) & (positions <= grid.hi), axis=1)
    ci = jnp.clip(ci, 0, nvec - 1)
    cid = ci[:, 0] * ny + ci[:, 1]

    order = jnp.argsort(cid, stable=True).astype(jnp.int32)
    counts = jnp.bincount(cid, length=ncell)
    starts = jnp.cumsum(counts) - counts
    r = jnp.arange(cap)
    slot = jnp.clip(starts[:, None] + r[None, :], 0, max(n - 1, 0))
    table = jnp.where(r[None, :] < counts[:, None], order[slot], n).astype(jnp.int32)
    table = jnp.concatenate([table, jnp.full((1, cap), n, jnp.int32)], axis=0)

    off = jnp.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], jnp.int32)
    nb = ci[:, None, :] + off[None, :, :]
    ok = jnp.all((nb >= 0) & (nb < nvec), axis=-1)
    ncid = jnp.where(ok, nb[..., 0] * ny + nb[..., 1], ncell)
    cand = table[ncid].reshape(n, 9 * cap)

    # Bounds of the block where every particle is known. Cells beyond the grid are empty
    # (all particles are inside, else flagged), so the block is open there.
    cif = ci.astype(dt)
    # A block that reaches the outermost cell row is open on that side too: nothing lies
    # beyond the grid (else ``out_of_grid`` is flagged).
    lo = jnp.where(ci >= 2, origin + (cif - 1) * cs, -jnp.inf)
    hi = jnp.where(ci <= nvec - 3, origin + (cif + 2) * cs, jnp.inf)
    eps = jnp.finfo(dt).eps
    tol = 16 * eps * (jnp.abs(origin) + (jnp.max(nvec) + 2) * cs + jnp.abs(positions))
    block_lo = lo + tol
    block_hi = hi - tol
    overflow = jnp.any(counts > cap)
    return cand, block_lo, block_hi, overflow, ~jnp.all(inside)


def neighbor_list(
    positions: jax.Array,
    grid: CellGrid | None = None,
    *,
    per_sector: int = DEFAULT_PER_SECTOR,
    sectors: int = DEFAULT_SECTORS,
) -> NeighborList:
    """Sector witness list (jittable, O(N * 9 * capacity * sectors)).

    Args:
        positions: (N, 2) particle positions, float32 or float64, length units.
        grid: cell grid; ``None`` uses all other particles as candidates (O(N^2), exact
            coverage, for small N and tests).
        per_sector: witnesses kept per angular sector (static).
        sectors: number of angular sectors (static, >= 4 so each sector spans < pi).

    Returns:
        A :class:`NeighborList` with ``K = sectors * per_sector`` witnesses per particle.
    """
    if sectors < 4:
        raise ValueError("sectors must be >= 4")
    positions = jnp.asarray(positions)
    if not jnp.issubdtype(positions.dtype, jnp.floating):
        positions = positions.astype(jnp.result_type(float))
    n = positions.shape[0]
    dt = positions.dtype
    if grid is None:
        cand = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), (n, n))
        cand = jnp.where(cand == jnp.arange(n)[:, None], n, cand)
        block_lo = jnp.full((n, 2), -jnp.inf, dt)
        block_hi = jnp.full((n, 2), jnp.inf, dt)
        overflow = jnp.array(False)
        out = ~jnp.all(jnp.isfinite(positions))
        grid_lo = jnp.full((2,), -jnp.inf, dt)
        grid_hi = jnp.full((2,), jnp.inf, dt)
    else:
        cand, block_lo, block_hi, overflow, out = _cell_candidates(positions, grid)
        glo, ghi = jnp.asarray(grid.lo, dt), jnp.asarray(grid.hi, dt)
        gtol = 16 * jnp.finfo(dt).eps * (jnp.abs(glo) + jnp.abs(ghi))
        grid_lo = glo - gtol
        grid_hi = ghi + gtol
        cand = jnp.where(cand == jnp.arange(n, dtype=jnp.int32)[:, None], n, cand)
    m = per_sector
    if cand.shape[1] < m + 1:
        pad = jnp.full((n, m + 1 - cand.shape[1]), n, jnp.int32)
        cand = jnp.concatenate([cand, pad], axis=1)

    pos_pad = jnp.concatenate([positions, jnp.zeros((1, 2), dt)], axis=0)
    rel = pos_pad[cand] - positions[:, None, :]
    valid = cand < n
    d2 = rel[..., 0] ** 2 + rel[..., 1] ** 2
    ang = jnp.arctan2(rel[..., 1], rel[..., 0])
    sec = _sector_of(ang, sectors)
    in_sec = sec[:, None, :] == jnp.arange(sectors)[None, :, None]
    # Per-sector selection by m+1 rounds of a plain min over integer keys: the bit pattern
    # of a non-negative float is monotone, and its low bits are replaced by the candidate
    # slot, so one min yields both the (slightly rounded-down, hence conservative) squared
    # distance and a unique slot. Much faster on CPU than top_k or sort.
    c = cand.shape[1]
    ibits = 64 if dt == jnp.float64 else 32
    ity = jnp.int64 if ibits == 64 else jnp.int32
    slot_bits = max(1, (c - 1).bit_length())
    low = (1 << slot_bits) - 1
    big = jnp.iinfo(ity).max
    kbits = jax.lax.bitcast_convert_type(d2, ity)
    kbits = (kbits & ~low) | jnp.arange(c, dtype=ity)
    key = jnp.where(valid[:, None, :] & in_sec, kbits[:, None, :], big)
    picks = []
    for _ in range(m + 1):
        kmin = jnp.min(key, axis=-1)
        picks.append(kmin)
        key = jnp.where(key == kmin[..., None], big, key)
    picks = jnp.stack(picks, axis=-1)  # (N, S, m+1)
    found = picks < big
    slot = (picks & low).astype(jnp.int32)
    widx = jnp.where(
        found[..., :m],
        jnp.take_along_axis(cand, slot[..., :m].reshape(n, -1), 1).reshape(n, sectors, m),
        n,
    ).astype(jnp.int32)
    cov_d2 = jax.lax.bitcast_convert_type(picks[..., m] & ~low, dt)
    coverage = jnp.where(found[..., m], cov_d2, jnp.inf)

    # Edge bands: for each sector edge, the nearest non-witness within each band of it.
    # Without them a stale list must assume that any non-witness of a neighbouring sector
    # may have crossed, so its coverage drops to the minimum over three sectors the moment
    # anything moves (measured on the 16 h layer: 50 -> 138 of 400 rows incomplete after a
    # 1e-4 d0 move, which overflowed the fallback and forced a rebuild on every event).
    wslot = slot[..., :m].reshape(n, -1)
    is_wit = (
        jnp.zeros((n, c), bool)
        .at[jnp.arange(n)[:, None], wslot]
        .max(found[..., :m].reshape(n, -1), mode="drop")
    )
    u = ang * (sectors / (2 * math.pi))
    edge = jnp.round(u)
    off = jnp.abs(u - edge) * (2 * math.pi / sectors)  # angle to the nearest sector edge
    edge = jnp.mod(edge.astype(jnp.int32), sectors)
    # rounded down a little, as `coverage` (the bound must not exceed the true distance)
    far = jnp.where(valid & ~is_wit, d2 * (1 - 16 * jnp.finfo(dt).eps), jnp.inf)
    rows_c = jnp.broadcast_to(jnp.arange(n)[:, None], edge.shape)
    edge_cov = jnp.stack(
        [
            jnp.full((n, sectors), jnp.inf, dt)
            .at[rows_c, edge]
            .min(jnp.where(off < frac * (2 * math.pi / sectors), far, jnp.inf))
            for frac in _EDGE_BANDS
        ],
        axis=-1,
    )
    return NeighborList(
        idx=widx.reshape(n, sectors * m),
        coverage=coverage,
        edge_coverage=edge_cov,
        block_lo=block_lo,
        block_hi=block_hi,
        cell_overflow=overflow,
        out_of_grid=out,
        candidates=cand,
        grid_lo=grid_lo,
        grid_hi=grid_hi,
        reference=positions,
    )


# ----------------------------------------------------------------------------------------
# Edge test
# ----------------------------------------------------------------------------------------


class DelaunayMask(NamedTuple):
    """Result of :func:`delaunay_mask`, aligned with ``NeighborList.idx``.

    Attributes:
        mask: (N, K) bool, ``(i, idx[i, k])`` is a certified Voronoi/Delaunay edge with
            distance ``< max_distance`` and ``i < idx[i, k]`` (each pair once).
        ambiguous: (N, K) bool, same pair selection but the decision is not certified
            (near co-circular points, or empty circle reaching unseen space). Disjoint from
            ``mask``.
        incomplete: (N,) bool, row ``i`` may miss a neighbour closer than
            ``max_distance`` (witness list too short or cell block too small).
        degenerate: () bool, some pair is near co-circular (float round-off).
        insufficient_witnesses: () bool, some certificate failed (raise ``per_sector``,
            ``sectors`` or the cell size).
        cell_overflow: () bool, propagated from the neighbour list.
        out_of_grid: () bool, propagated from the neighbour list.
    """

    mask: jax.Array
    ambiguous: jax.Array
    incomplete: jax.Array
    degenerate: jax.Array
    insufficient_witnesses: jax.Array
    cell_overflow: jax.Array
    out_of_grid: jax.Array


def _extent(cx, cy, sectors: int):
    """Radial extent, per sector, of circles through the origin with centre (cx, cy).

    In polar coordinates such a circle is r(phi) = 2 c.e(phi); over a sector it peaks at
    the centre direction if that lies inside, else at the nearer sector edge.
    """
    ang = 2 * math.pi * np.arange(sectors + 1) / sectors
    ex = jnp.asarray(np.cos(ang), cx.dtype)
    ey = jnp.asarray(np.sin(ang), cx.dtype)
    dots = cx[..., None] * ex + cy[..., None] * ey
    ext = jnp.maximum(jnp.maximum(dots[..., :-1], dots[..., 1:]), 0)
    sec = _sector(cx, cy, sectors)
    inside = sec[..., None] == jnp.arange(sectors)
    ext = jnp.where(inside, jnp.sqrt(cx * cx + cy * cy)[..., None], ext)
    return 2 * ext


def _halfplane_hits(wx, wy, sectors: int):
    """Whether each sector meets the open half-plane {p : w.p > 0}. Sectors span < pi, so
    checking the two edge rays suffices."""
    ang = 2 * math.pi * np.arange(sectors + 1) / sectors
    dots = wx[..., None] * jnp.asarray(np.cos(ang), wx.dtype) + wy[..., None] * jnp.asarray(
        np.sin(ang), wx.dtype
    )
    return (dots[..., :-1] > 0) | (dots[..., 1:] > 0)


def _stale_coverage(nbrs: NeighborList, delta) -> jax.Array:
    """(N, S) squared coverage of a list whose particles moved by at most ``delta`` since
    it was built: every particle now in sector s of row i and closer than it is a witness
    (inside the build-time block; :func:`_known_region` handles the rest).

    A non-witness q was at distance >= coverage in its build-time sector; after moves of at
    most delta each it is >= that - 2 delta away, and it turned by at most
    asin(2 delta / |q|). If that turn is less than one sector it is at most one sector
    over (the three-sector minimum); if it is less than an edge band, it could only have
    crossed into sector s from that band along one of s's edges, and is no nearer than
    the band's edge coverage. The second bound keeps the coverage continuous as delta -> 0.
    """
    sectors = nbrs.coverage.shape[1]
    cov_r = jnp.sqrt(nbrs.coverage)
    min_cov = jnp.min(cov_r, -1, keepdims=True)  # |q| >= min_cov for every non-witness
    cov3 = jnp.minimum(jnp.minimum(jnp.roll(cov_r, 1, -1), cov_r), jnp.roll(cov_r, -1, -1))
    angle_ok = 2 * delta < math.sin(2 * math.pi / sectors) * min_cov
    cov_eff = jnp.where(angle_ok, cov3, 0)
    edge_r = jnp.sqrt(nbrs.edge_coverage)  # (N, S, L); edge s is the lower edge of sector s
    for lvl, frac in enumerate(_EDGE_BANDS):
        band_ok = 2 * delta < math.sin(frac * 2 * math.pi / sectors) * min_cov
        lower, upper = edge_r[..., lvl], jnp.roll(edge_r[..., lvl], -1, -1)
        fine = jnp.minimum(cov_r, jnp.minimum(lower, upper))
        cov_eff = jnp.maximum(cov_eff, jnp.where(band_ok, fine, 0))
    moved = jnp.maximum(cov_eff - 2 * delta, 0) ** 2
    return jnp.where(delta > 0, moved, nbrs.coverage)


def delaunay_mask(
    positions: jax.Array,
    nbrs: NeighborList,
    max_distance,
    *,
    fallback_capacity: int | None = None,
) -> DelaunayMask:
    """Certified Voronoi-neighbour pairs closer than ``max_distance`` (jittable).

    Gather-only and vectorised: O(N K^2) for the sector witnesses, plus
    O(B C) / O(B C K) for up to ``B = fallback_capacity`` pairs / rows that the sector
    coverage alone cannot certify (checked against all C candidates of the cell block).
    This is the per-event call of the simulation.

    Args:
        positions: (N, 2) positions (float32 or float64), the ones ``nbrs`` was built from
            (or close to them: the certificates are evaluated on these positions, so a
            stale list is never wrong, only more often flagged).
        nbrs: :class:`NeighborList` from :func:`neighbor_list`.
        max_distance: scalar ``d_max`` (length units); pairs with distance ``< d_max``.
        fallback_capacity: static B, default ``max(16, N // 16)`` (pairs, and rows);
            exhausting it only raises ``insufficient_witnesses``.

    Returns:
        :class:`DelaunayMask`; ``mask[i, k]`` refers to the pair ``(i, nbrs.idx[i, k])``.
    """
    positions = jnp.asarray(positions)
    dt = positions.dtype
    n, kk = nbrs.idx.shape
    sectors = nbrs.coverage.shape[1]
    nb_cap = max(16, n // 16) if fallback_capacity is None else int(fallback_capacity)
    eps = jnp.finfo(dt).eps
    safe = 1 + 64 * eps
    inf = jnp.asarray(jnp.inf, dt)
    dmax = jnp.asarray(max_distance, dt)
    idx = nbrs.idx
    valid = idx < n
    rows = jnp.arange(n)

    pos_pad = jnp.concatenate([positions, jnp.zeros((1, 2), dt)], axis=0)
    # Relative coordinates are one rounded subtraction from the inputs, as the error bounds
    # (and Shewchuk's filter, with i as the translated point) assume.
    w = pos_pad[idx] - positions[:, None, :]
    wx, wy = w[..., 0], w[..., 1]

    delta, block_lo, block_hi, glo, ghi = _known_region(positions, nbrs)
    coverage = _stale_coverage(nbrs, delta)
    out_of_grid = nbrs.out_of_grid | ~jnp.all(
        (positions >= nbrs.grid_lo) & (positions <= nbrs.grid_hi)
    )

    # Every witness j as an edge (axis 1) against every other witness k (axis 2).
    pvalid = valid[:, None, :] & ~jnp.eye(kk, dtype=bool)[None]
    et = _edge_test(wx, wy, wx[:, None, :], wy[:, None, :], pvalid, refine=False)
    yes = valid & et.yes
    no = ~valid | et.no

    # Edge certificate: the smallest empty circle must lie where all particles are known.
    cx, cy = _centre(wx, wy, et.t_star)
    star_ok = jnp.all((_extent(cx, cy, sectors) * safe) ** 2 < coverage[:, None, :], axis=-1)
    certified = star_ok & _in_known(
        cx, cy, block_lo[:, None], block_hi[:, None], glo[:, None], ghi[:, None]
    )

    d2 = wx * wx + wy * wy
    pair = valid & (d2 < dmax * dmax) & (idx > rows[:, None])

    # Second chance: near-degenerate pairs and pairs the sector coverage could not certify
    # are re-tested (with the in-circle refinement) against all candidates of the block;
    # then only the block itself limits what is known.
    cands = nbrs.candidates
    flat = (pair & ~no & ~(yes & certified)).reshape(-1)
    (sel,) = jnp.nonzero(flat, size=nb_cap, fill_value=n * kk)
    sel_c = jnp.minimum(sel, n * kk - 1)
    br, bk = sel_c // kk, sel_c % kk
    # Witnesses: the candidates of both ends; the circle must lie in either end's block.
    bj = jnp.minimum(idx[br, bk], n - 1)
    bc = jnp.concatenate([cands[br], cands[bj]], axis=1)
    q = pos_pad[bc] - positions[br][:, None, :]
    qvalid = (bc < n) & (bc != idx[br, bk][:, None]) & (bc != br[:, None])
    et_b = _edge_test(wx[br, bk], wy[br, bk], q[..., 0], q[..., 1], qvalid)
    bcx, bcy = _centre(wx[br, bk], wy[br, bk], et_b.t_star)
    shift = positions[bj] - positions[br]  # circle centre relative to j
    cert_b = et_b.yes & (
        _in_known(bcx, bcy, block_lo[br], block_hi[br], glo[br], ghi[br])
        | _in_known(
            bcx - shift[:, 0], bcy - shift[:, 1], block_lo[bj], block_hi[bj], glo[bj], ghi[bj]
        )
    )
    yes = yes.at[br, bk].set(jnp.where(sel < n * kk, et_b.yes, yes[br, bk]), mode="drop")
    no = no.at[br, bk].set(jnp.where(sel < n * kk, et_b.no, no[br, bk]), mode="drop")
    certified = certified.at[br, bk].set(
        jnp.where(sel < n * kk, cert_b, certified[br, bk]), mode="drop"
    )

    # Completeness of row i: the flower of its witness-Voronoi cell (union of the circles
    # centred on its vertices through i; a missing side is a half-plane) contains every
    # point that could still be a Voronoi neighbour. Vertices are c(t_lo), c(t_hi) of every
    # possible edge.
    maybe = valid & ~et.no
    ends = (
        (et.t_r, et.has_r, -1.0),
        (et.t_l, et.has_l, 1.0),
    )
    f_ext = jnp.zeros(wx.shape + (sectors,), dt)
    for tv, has, sgn in ends:
        ecx, ecy = _centre(wx, wy, jnp.where(has, tv, 0))
        half = jnp.where(_halfplane_hits(-sgn * wy, sgn * wx, sectors), inf, 0)
        f_ext = jnp.maximum(f_ext, jnp.where(has[..., None], _extent(ecx, ecy, sectors), half))
    f_ext = jnp.max(jnp.where(maybe[..., None], f_ext, 0), axis=1) * safe  # (N, S)
    need = jnp.minimum(f_ext, dmax)
    block_dist = jnp.min(jnp.minimum(-block_lo, block_hi), -1)
    block_bad = jnp.max(need, -1) > block_dist
    incomplete = jnp.any(need * need > coverage, -1) | block_bad

    # Second chance for rows: test the actual non-witness candidates against the flower.
    (rsel,) = jnp.nonzero(incomplete, size=nb_cap, fill_value=n)
    rs = jnp.minimum(rsel, n - 1)
    rc = cands[rs]
    rq = pos_pad[rc] - positions[rs][:, None, :]
    qx, qy = rq[..., 0][:, :, None], rq[..., 1][:, :, None]  # (B, C, 1)
    qq = qx * qx + qy * qy
    is_wit = jnp.any(rc[:, :, None] == idx[rs][:, None, :], axis=-1)
    close = (rc < n) & ~is_wit & (qq[..., 0] < dmax * dmax * safe)
    hit = jnp.zeros(rc.shape, bool)
    for tv, has, sgn in ends:
        vx_, vy_ = wx[rs][:, None, :], wy[rs][:, None, :]  # (B, 1, K)
        ecx, ecy = _centre(vx_, vy_, jnp.where(has[rs], tv[rs], 0)[:, None, :])
        qc = qx * ecx + qy * ecy
        tol = 64 * eps * (qq + 2 * jnp.sqrt(qq * (ecx * ecx + ecy * ecy)))
        in_disk = qq - 2 * qc < tol
        qw = sgn * (qy * vx_ - qx * vy_)  # q . (sgn * perp(v))
        in_half = qw > -64 * eps * jnp.sqrt(qq * (vx_ * vx_ + vy_ * vy_))
        inside = jnp.where(has[rs][:, None, :], in_disk, in_half) & maybe[rs][:, None, :]
        hit = hit | jnp.any(inside, axis=-1)
    # The few nearest offending candidates are tested as edges (i, q): if each is certainly
    # not one, the row is complete after all.
    suspect = close & hit
    n_try = min(4, rc.shape[1])
    kd = jnp.where(suspect, qq[..., 0], inf)
    tried = []
    for _ in range(n_try):
        s_k = jnp.argmin(kd, axis=-1)
        tried.append(s_k)
        kd = kd.at[jnp.arange(kd.shape[0]), s_k].set(inf)
    tried = jnp.stack(tried, axis=-1)  # (B, n_try)
    t_ok = jnp.take_along_axis(suspect, tried, -1)
    tq = jnp.take_along_axis(rq, tried[..., None], 1)  # (B, n_try, 2)
    tq_id = jnp.take_along_axis(rc, tried, -1)
    wvalid = (rc < n)[:, None, :] & (rc[:, None, :] != tq_id[..., None])
    et_q = _edge_test(
        tq[..., 0], tq[..., 1], rq[:, None, :, 0], rq[:, None, :, 1], wvalid, refine=False
    )
    # A true edge (i, q) missing here is still reported by row q if q < i lists i (row q
    # then decides it, certified or flagged).
    rows_b = rs[:, None]
    q_id = jnp.minimum(tq_id, n - 1)
    by_q = (tq_id < rows_b) & jnp.any(idx[q_id] == rows_b[..., None], axis=-1)
    cleared = jnp.sum(suspect, -1) <= n_try
    cleared = cleared & jnp.all(~t_ok | et_q.no | by_q, axis=-1)
    still = (jnp.any(suspect, axis=-1) & ~cleared) | block_bad[rs]
    incomplete = incomplete.at[rs].set(jnp.where(rsel < n, still, incomplete[rs]), mode="drop")

    amb = ~yes & ~no
    mask = pair & yes & certified
    ambiguous = pair & (amb | (yes & ~certified))
    return DelaunayMask(
        mask=mask,
        ambiguous=ambiguous,
        incomplete=incomplete,
        degenerate=jnp.any(pair & amb),
        insufficient_witnesses=jnp.any(pair & yes & ~certified) | jnp.any(incomplete),
        cell_overflow=nbrs.cell_overflow,
        out_of_grid=out_of_grid,
    )


class _EdgeTest(NamedTuple):
    yes: jax.Array  # certainly a Voronoi edge w.r.t. the given witnesses
    no: jax.Array  # certainly not
    t_l: jax.Array  # ratio of the binding left witness (t_hi), if has_l
    t_r: jax.Array  # ratio of the binding right witness (t_lo), if has_r
    has_l: jax.Array
    has_r: jax.Array
    t_star: jax.Array  # parameter of the smallest empty circle (where yes)


def _known_region(positions, nbrs: NeighborList):
    """Where every particle is a candidate of its row, for (possibly moved) ``positions``.

    Returns:
        ``(delta, block_lo, block_hi, glo, ghi)``: ``delta`` () bounds every particle's
        displacement since the list was built (with rounding); ``block_lo``/``block_hi``
        (N, 2) are the build-time cell blocks shrunk by ``delta`` (a non-candidate was
        outside the block and moved at most ``delta`` in) and ``glo``/``ghi`` (N, 2) the
        grid box, all relative to each particle's current position.
    """
    dt = positions.dtype
    eps = jnp.finfo(dt).eps
    disp = positions - nbrs.reference.astype(dt)
    delta = jnp.sqrt(jnp.max(disp[:, 0] ** 2 + disp[:, 1] ** 2, initial=0.0))
    delta = jnp.where(delta > 0, delta * (1 + 64 * eps) + 8 * eps * jnp.max(jnp.abs(positions)), 0)
    block_lo = nbrs.block_lo.astype(dt) + delta - positions
    block_hi = nbrs.block_hi.astype(dt) - delta - positions
    glo = nbrs.grid_lo.astype(dt) - positions
    ghi = nbrs.grid_hi.astype(dt) - positions
    return delta, block_lo, block_hi, glo, ghi


def _centre(vx, vy, t):
    """Centre of the circle through 0 and v with parameter t: v/2 + t perp(v)."""
    return vx / 2 - t * vy, vy / 2 + t * vx


def _in_known(cx, cy, lo, hi, glo, ghi, radius=None):
    """Whether the open disc (centre c, through 0 or of ``radius``) avoids unseen space.

    Seen space is the block ``[lo, hi]`` plus everything outside the grid ``[glo, ghi]``
    (no particle lies there, else ``out_of_grid``); so the disc must miss the up to four
    rectangles of grid minus block.
    """
    rad = jnp.sqrt(cx * cx + cy * cy) if radius is None else radius
    rad = rad * (1 + 64 * jnp.finfo(cx.dtype).eps)
    lx, ly, hx, hy = lo[..., 0], lo[..., 1], hi[..., 0], hi[..., 1]
    gx0, gy0, gx1, gy1 = glo[..., 0], glo[..., 1], ghi[..., 0], ghi[..., 1]
    pinf = jnp.inf

    def hits(x0, x1, y0, y1):
        dx = jnp.maximum(jnp.maximum(x0 - cx, cx - x1), 0)
        dy = jnp.maximum(jnp.maximum(y0 - cy, cy - y1), 0)
        # Empty rectangles (open block side) never hit; inf-inf is avoided by the where.
        nonempty = (x0 < x1) & (y0 < y1)
        d2 = jnp.where(nonempty, dx * dx + dy * dy, pinf)
        return d2 < rad * rad

    return ~(
        hits(gx0, lx, gy0, gy1)
        | hits(hx, gx1, gy0, gy1)
        | hits(jnp.maximum(lx, gx0), jnp.minimum(hx, gx1), gy0, ly)
        | hits(jnp.maximum(lx, gx0), jnp.minimum(hx, gx1), hy, gy1)
    )


def _edge_test(vx, vy, px, py, pvalid, refine: bool = True) -> _EdgeTest:
    """Filtered Voronoi-edge test of (0, v) against witnesses p (last axis of px, py).

    ``vx, vy`` have shape (...); ``px, py, pvalid`` broadcast to (..., M). With
    ``refine=False`` only the interval test runs (4 reductions; near-degenerate cases come
    back as neither yes nor no, and ``t_l``/``t_r`` are interval bounds).
    """
    dt = vx.dtype
    eps = jnp.finfo(dt).eps
    u = eps / 2
    inf = jnp.asarray(jnp.inf, dt)
    ex, ey = vx, vy
    vx, vy = vx[..., None], vy[..., None]
    shape = jnp.broadcast_shapes(vx.shape, px.shape, pvalid.shape)
    px, py = jnp.broadcast_to(px, shape), jnp.broadcast_to(py, shape)

    a = px * (px - vx) + py * (py - vy)
    b = 2 * (vx * py - vy * px)
    apx, apy, avx, avy = jnp.abs(px), jnp.abs(py), jnp.abs(vx), jnp.abs(vy)
    # Forward error bounds (~2x the first-order analysis of the input differences,
    # products and sums).
    e_a = 4 * eps * (apx * (apx + avx) + apy * (apy + avy))
    e_b = 8 * eps * (avx * apy + avy * apx)

    # A witness has a known side if |b| > 2 e_b; then 1/(|b| - e_b) <= (1 + 2 e_b/|b|)/|b|
    # and one reciprocal per element suffices (divisions dominate the cost).
    left = pvalid & (b > 2 * e_b)
    right = pvalid & (b < -2 * e_b)
    online = pvalid & ~left & ~right
    rb = 1 / jnp.where(left | right, b, 1)
    t = a * rb
    at = jnp.abs(t)
    arb = jnp.abs(rb)
    err = (e_a + at * e_b) * arb * (1 + 2 * e_b * arb) + 3 * eps * at
    # Witnesses on the line (side unknown, |b| <= 3 e_b): if certainly outside the segment
    # their ratio is at least tt in magnitude on either side (tt uses e_b <= 8 eps sv sp, so
    # the reciprocals are per witness); otherwise they may block anything.
    inv_v = 1 / (jnp.abs(ex) + jnp.abs(ey))
    inv_v = inv_v[..., None]
    tt = (a - e_a) * inv_v * (1 / (apx + apy)) * (1 / (24 * eps))
    on_far = online & (tt > 0)
    on_near = online & ~(tt > 0)

    if not refine:
        # XLA:CPU recomputes a shared producer once per reduction; materialise it.
        t, err, tt, left, right, on_far, on_near = jax.lax.optimization_barrier(
            (t, err, tt, left, right, on_far, on_near)
        )
    # Interval bounds on t_hi = min_left t and t_lo = max_right t.
    lo_l = jnp.min(
        jnp.where(left, t - err, jnp.where(on_far, tt, jnp.where(on_near, -inf, inf))), -1
    )
    hi_l = jnp.min(jnp.where(left, t + err, inf), -1)
    lo_r = jnp.max(jnp.where(right, t - err, -inf), -1)
    hi_r = jnp.max(
        jnp.where(right, t + err, jnp.where(on_far, -tt, jnp.where(on_near, inf, -inf))), -1
    )
    yes_r = lo_l > hi_r
    no_r = hi_l <= lo_r
    zero = (ex == 0) & (ey == 0)
    if not refine:
        yes = ~zero & yes_r
        t_star = jnp.clip(0, hi_r, jnp.maximum(hi_r, lo_l))
        t_star = jnp.where(yes & jnp.isfinite(t_star), t_star, 0)
        return _EdgeTest(
            yes, ~zero & no_r, hi_l, lo_r, jnp.isfinite(hi_l), jnp.isfinite(lo_r), t_star
        )
    far_min = jnp.min(jnp.where(on_far, tt, inf), -1)
    any_near = jnp.any(on_near, -1)

    # Near-degenerate band: decide with the in-circle determinant of the extreme witnesses,
    # provided they are provably the true extremes (their intervals stand apart).
    k_l = jnp.argmin(jnp.where(left, t, inf), -1)
    k_r = jnp.argmax(jnp.where(right, t, -inf), -1)

    def pick(x, k):
        return jnp.take_along_axis(x, k[..., None], -1)[..., 0]

    t_l, e_l = pick(t, k_l), pick(err, k_l)
    t_r, e_r = pick(t, k_r), pick(err, k_r)
    has_l = jnp.any(left, -1)
    has_r = jnp.any(right, -1)
    uniq_l = (jnp.sum(left & (t - err <= (t_l + e_l)[..., None]), -1) == 1) & (far_min > t_l + e_l)
    uniq_r = (jnp.sum(right & (t + err >= (t_r - e_r)[..., None]), -1) == 1) & (
        -far_min < t_r - e_r
    )
    near = ~yes_r & ~no_r & has_l & has_r & uniq_l & uniq_r & ~any_near
    lx, ly = pick(px, k_l), pick(py, k_l)
    rx, ry = pick(px, k_r), pick(py, k_r)
    el = ex * ex + ey * ey
    ll = lx * lx + ly * ly
    rl = rx * rx + ry * ry
    # incircle in coordinates relative to i; det > 0 <=> t_lo < t_hi for (k_L, k_R)
    # (it equals (a_R b_L - a_L b_R) / 2).
    det = el * (lx * ry - rx * ly) + ll * (rx * ey - ex * ry) + rl * (ex * ly - lx * ey)
    perm = (
        (jnp.abs(lx * ry) + jnp.abs(rx * ly)) * el
        + (jnp.abs(rx * ey) + jnp.abs(ex * ry)) * ll
        + (jnp.abs(ex * ly) + jnp.abs(lx * ey)) * rl
    )
    det_err = (10 + 96 * u) * u * perm  # Shewchuk's iccerrboundA
    yes = ~zero & (yes_r | (near & (det > det_err)))
    no = ~zero & (no_r | (near & (det < -det_err)))

    # Smallest circle inside a sub-interval that is certainly empty of witnesses.
    t_lo_s = jnp.where(yes_r, hi_r, t_r)
    t_hi_s = jnp.where(yes_r, lo_l, t_l)
    t_star = jnp.clip(0, t_lo_s, jnp.maximum(t_lo_s, t_hi_s))
    t_star = jnp.where(yes & jnp.isfinite(t_star), t_star, 0)
    return _EdgeTest(yes, no, t_l, t_r, has_l, has_r, t_star)


# ----------------------------------------------------------------------------------------
# Public pair list
# ----------------------------------------------------------------------------------------


class DelaunayPairs(NamedTuple):
    """Compacted Voronoi-neighbour pairs closer than ``max_distance``.

    Attributes:
        i: (P,) int32 first particle, ``i < j``; padded with ``N``.
        j: (P,) int32 second particle; padded with ``N``.
        mask: (P,) bool, valid entries (the first ``count``), sorted by ``(i, j)``.
        count: () int32 number of certified pairs (may exceed P: see ``pair_overflow``).
        ambiguous_count: () int32 number of undecided pairs (not in the list).
        pair_overflow: () bool, more pairs than the capacity P.
        cell_overflow: () bool, a grid cell exceeded its capacity.
        out_of_grid: () bool, a particle lies outside the grid.
        insufficient_witnesses: () bool, a certificate failed (raise ``per_sector``).
        degenerate: () bool, near co-circular pairs left undecided.
    """

    i: jax.Array
    j: jax.Array
    mask: jax.Array
    count: jax.Array
    ambiguous_count: jax.Array
    pair_overflow: jax.Array
    cell_overflow: jax.Array
    out_of_grid: jax.Array
    insufficient_witnesses: jax.Array
    degenerate: jax.Array

    @property
    def overflow(self) -> jax.Array:
        """Any capacity or coverage problem (everything except ``degenerate``)."""
        return (
            self.pair_overflow | self.cell_overflow | self.out_of_grid | self.insufficient_witnesses
        )


def _pairs_core(positions, max_distance, grid, per_sector, sectors, capacity):
    n = positions.shape[0]
    nbrs = neighbor_list(positions, grid, per_sector=per_sector, sectors=sectors)
    res = delaunay_mask(positions, nbrs, max_distance)
    flat = res.mask.reshape(-1)
    count = jnp.sum(flat, dtype=jnp.int32)
    (sel,) = jnp.nonzero(flat, size=capacity, fill_value=flat.shape[0])
    ok = sel < flat.shape[0]
    sel_c = jnp.minimum(sel, flat.shape[0] - 1)
    kk = res.mask.shape[1]
    pi = jnp.where(ok, sel_c // kk, n).astype(jnp.int32)
    pj = jnp.where(ok, nbrs.idx.reshape(-1)[sel_c], n).astype(jnp.int32)
    pi, pj = jax.lax.sort((pi, pj), num_keys=2)
    return DelaunayPairs(
        i=pi,
        j=pj,
        mask=pi < n,
        count=count,
        ambiguous_count=jnp.sum(res.ambiguous, dtype=jnp.int32),
        pair_overflow=count > capacity,
        cell_overflow=res.cell_overflow,
        out_of_grid=res.out_of_grid,
        insufficient_witnesses=res.insufficient_witnesses,
        degenerate=res.degenerate,
    )


_pairs_jit = jax.jit(_pairs_core, static_argnums=(3, 4, 5))


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def delaunay_pairs(
    positions: jax.Array,
    max_distance,
    *,
    grid: CellGrid | None | str = "auto",
    capacity: int | None = None,
    per_sector: int = DEFAULT_PER_SECTOR,
    sectors: int = DEFAULT_SECTORS,
) -> DelaunayPairs:
    """Voronoi (Delaunay) neighbour pairs closer than ``max_distance``; jittable.

    Args:
        positions: (N, 2) positions, float32 or float64 (the predicates run in this
            dtype; float32 widens the ``degenerate`` band to ~1e-5 relative), length
            units.
        max_distance: scalar ``d_max``; only pairs with distance ``< d_max``.
        grid: a :class:`CellGrid` (shape/capacity static, origin/cell size arrays), or
            ``"auto"``: with concrete positions a grid of cell size
            ``1.5 * max_distance`` is fitted to the data; with traced positions (under
            ``jit``/``vmap``) there is no data to fit, so ``"auto"`` falls back to the exact
            O(N^2) candidate search. ``None`` forces the O(N^2) search. For fast jitted
            use build the grid once on the host (:func:`cell_grid`) and pass it in.
        capacity: static pair capacity P; default ``3 * N`` (a planar graph has at most
            ``3N - 6`` edges, so this never overflows).
        per_sector: witnesses per angular sector (static).
        sectors: angular sectors (static).

    Returns:
        :class:`DelaunayPairs`. Check ``overflow`` (or call :func:`raise_on_overflow`)
        before trusting the list; ``degenerate`` pairs are left out.
    """
    positions = jnp.asarray(positions)
    if not jnp.issubdtype(positions.dtype, jnp.floating):
        positions = positions.astype(jnp.result_type(float))
    n = positions.shape[0]
    if capacity is None:
        capacity = max(3 * n, 1)
    concrete = _is_concrete(positions) and _is_concrete(max_distance)
    if isinstance(grid, str):
        if grid != "auto":
            raise ValueError(f"grid must be a CellGrid, None or 'auto', got {grid!r}")
        grid = (
            cell_grid_for(positions, DEFAULT_CELL_FACTOR * float(max_distance))
            if concrete and n > 0
            else None
        )
    max_distance = jnp.asarray(max_distance, positions.dtype)
    fn = _pairs_jit if concrete else _pairs_core
    return fn(positions, max_distance, grid, per_sector, sectors, capacity)


def raise_on_overflow(result, *, degenerate: str = "ignore") -> None:
    """Host helper: turn the flags of a result into a clear error.

    Args:
        result: :class:`DelaunayPairs` or :class:`DelaunayMask` (concrete, unbatched or
            batched: any set flag raises).
        degenerate: ``"ignore"`` or ``"raise"`` for near co-circular pairs.

    Raises:
        GeometryError: (a ``RuntimeError``) naming the capacity or parameter to raise.
    """
    msgs = []
    if bool(np.any(getattr(result, "pair_overflow", False))):
        msgs.append(f"pair capacity exceeded (count={int(np.max(result.count))}): raise `capacity`")
    if bool(np.any(result.cell_overflow)):
        msgs.append("a grid cell exceeded CellGrid.capacity: raise `capacity` of the grid")
    if bool(np.any(result.out_of_grid)):
        msgs.append("particles outside the cell grid (or non-finite): enlarge the grid")
    if bool(np.any(result.insufficient_witnesses)):
        msgs.append(
            "witness coverage insufficient (an empty circle reaches unseen space): raise "
            "`per_sector` and/or CellGrid.cell_size"
        )
    if degenerate == "raise" and bool(np.any(result.degenerate)):
        msgs.append("near co-circular (degenerate) pairs left undecided")
    if msgs:
        raise GeometryError("delaunay_pairs: " + "; ".join(msgs))


# ----------------------------------------------------------------------------------------
# Exact completion of the certified mask
# ----------------------------------------------------------------------------------------

#: Pairs per fallback row that survive the cheap pre-filter and are tested exactly.
#: A Voronoi cell rarely has more than ~12 sides; overflowing only sets ``unresolved``.
_ROW_BLOCK = 8  # fallback rows per conditional block
_ROW_SURVIVORS = 16
#: Nearest particles added to a fallback row's own witnesses for the pre-filter.
_ROW_NEAREST = 16


class VoronoiCandidates(NamedTuple):
    """Result of :func:`voronoi_candidates`: the exact Voronoi pairs closer than ``d_max``.

    The pairs of ``mask`` (aligned with ``NeighborList.idx``) and the valid ``extra_*``
    entries together are the Voronoi (Delaunay) pairs with distance ``< max_distance``,
    each unordered pair exactly once, unless ``unresolved``, ``cell_overflow`` or
    ``out_of_grid`` is set.

    Attributes:
        mask: (N, K) bool, ``(i, idx[i, k])`` is a Voronoi pair closer than
            ``max_distance`` (``i < idx[i, k]``); the certified mask of
            :func:`delaunay_mask`.
        extra_i: (E,) int32 first particle of pairs found by the exact fallback that are not
            in ``mask``; ``extra_i < extra_j``; padded with ``N``.
            ``E = fallback_pairs + (fallback_rows + global_rows) * 16`` (each count
            rounded up to a multiple of 8), in that order.
        extra_j: (E,) int32 second particle, padded with ``N``.
        extra_mask: (E,) bool, valid ``extra_*`` entries (not compacted).
        unresolved: () bool, some pair could not be decided: a fallback capacity was
            exceeded, or points are co-circular within float round-off. The reported pairs
            are still all correct; some may be missing.
        cell_overflow: () bool, propagated from the neighbour list: candidates were dropped
            and even ``mask`` is unreliable (raise ``CellGrid.capacity``).
        out_of_grid: () bool, a particle lies outside the grid: as ``cell_overflow``.
    """

    mask: jax.Array
    extra_i: jax.Array
    extra_j: jax.Array
    extra_mask: jax.Array
    unresolved: jax.Array
    cell_overflow: jax.Array
    out_of_grid: jax.Array


def _blocked(fn, rows, ok, aux=None):
    """``fn`` on blocks of ``_ROW_BLOCK`` entries, each block under its own ``cond``.

    Selected entries come first (``nonzero`` order), so without ``vmap`` the cost follows
    the number of selected entries, not the static capacity. ``fn(rows, ok)`` (or
    ``fn(rows, aux)``) maps a block to a tuple of arrays with a leading block axis.
    """
    nb = rows.shape[0] // _ROW_BLOCK
    second = ok if aux is None else aux
    spec = jax.eval_shape(fn, rows[:_ROW_BLOCK], second[:_ROW_BLOCK])

    def skip(*_):
        return jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), spec)

    def block(args):
        b_rows, b_ok, b_second = args
        return jax.lax.cond(jnp.any(b_ok), fn, skip, b_rows, b_second)

    out = jax.lax.map(block, tuple(x.reshape(nb, _ROW_BLOCK) for x in (rows, ok, second)))
    return jax.tree_util.tree_map(lambda o: o.reshape((nb * _ROW_BLOCK,) + o.shape[2:]), out)


def voronoi_candidates(
    positions: jax.Array,
    nbrs: NeighborList,
    max_distance,
    *,
    fallback_rows: int = 8,
    fallback_pairs: int = 16,
    global_rows: int = 8,
) -> VoronoiCandidates:
    """Exact Voronoi-neighbour pairs closer than ``max_distance`` (jittable, vmappable).

    :func:`delaunay_mask` never reports a wrong pair but leaves some undecided: pairs whose
    empty circle reaches unseen space (``ambiguous``) and rows that may miss a neighbour
    (``incomplete``). This function settles those cases exactly, locally where the cell
    block suffices and against *all* N particles where it does not, so that only true
    float degeneracy (or an exceeded capacity, flagged) can remain:

    * up to ``fallback_rows`` incomplete rows ``i`` are recomputed exactly among the
      C candidates of their cell block: every candidate ``q`` closer than
      ``max_distance`` is pre-filtered against row ``i``'s witnesses plus its 16 nearest
      candidates (a "not an edge" against any real particles is final), and the at most
      16 survivors are tested against all C candidates (``O(B_r C (K + 16))``,
      independent of N). An edge is final if its smallest empty circle lies inside the
      block; if not (edges across big holes) the pair goes to the pair test below. This
      settles the rows of dense nodules, where a sector holds more neighbours than
      witnesses;
    * up to ``global_rows`` rows the block cannot settle at all (the d_max disc reaching
      past it, more than 16 survivors, float degeneracy) are recomputed against all N
      particles: every ``q`` closer than ``max_distance`` is searched among all N, so
      neither the cell block nor a stale list can hide one (``O(B_g N (K + 16))``);
    * up to ``fallback_pairs`` pairs, the ambiguous pairs outside those rows and the
      rows' uncertified edges, are tested as edges against all other particles
      (``O(B_p N)``).

    Each stage runs in blocks of 8 under ``jax.lax.cond`` and costs nothing when not
    needed (under ``vmap`` the branches become selects and always run). Gather-only.
    Works with a stale ``nbrs`` (as :func:`delaunay_mask`): the known block is shrunk by
    the largest displacement, and the all-N stages use only current positions.

    Args:
        positions: (N, 2) current positions, float32 or float64, length units.
        nbrs: :class:`NeighborList` built from these or earlier positions.
        max_distance: scalar ``d_max``; only pairs with distance ``< d_max``.
        fallback_rows: static number of incomplete rows recomputed exactly in their cell
            block.
        global_rows: static number of those rows that may be recomputed against all N
            particles when the block cannot settle them.
        fallback_pairs: static number of pairs decided against all N particles.

    Returns:
        :class:`VoronoiCandidates`. Pairs of a fallback row that ``mask`` already holds
        (in either end's row) are not repeated in ``extra_*``, nor is a pair shared by two
        fallback rows.
    """
    positions = jnp.asarray(positions)
    if not jnp.issubdtype(positions.dtype, jnp.floating):
        positions = positions.astype(jnp.result_type(float))
    dt = positions.dtype
    n, kk = nbrs.idx.shape
    nr, npairs = int(fallback_rows), int(fallback_pairs)
    nr = -(-nr // _ROW_BLOCK) * _ROW_BLOCK  # whole blocks
    m2 = min(_ROW_SURVIVORS, max(n - 1, 1))
    res = delaunay_mask(positions, nbrs, max_distance)
    dmax2 = jnp.asarray(max_distance, dt) ** 2
    idx = nbrs.idx
    ar = jnp.arange(n, dtype=jnp.int32)
    pos_pad = jnp.concatenate([positions, jnp.zeros((1, 2), dt)], axis=0)

    # Fallback rows: the first `nr` incomplete rows, in index order (as nonzero picks them).
    inc = res.incomplete
    processed = inc & (jnp.cumsum(inc) <= nr)
    unresolved = jnp.sum(inc) > nr
    proc_pad = jnp.concatenate([processed, jnp.zeros((1,), bool)])

    # Ambiguous pairs with an endpoint in a fallback row are settled by that row (the exact
    # row holds every neighbour), so only the others need the pair fallback.
    amb = res.ambiguous & ~processed[:, None] & ~proc_pad[idx]
    # Pairs for the all-N pair test, from each source: (i, j, wanted).
    pair_src = [
        (
            jnp.repeat(ar, kk),
            jnp.minimum(idx.reshape(-1), n - 1).astype(jnp.int32),
            amb.reshape(-1),
        )
    ]
    ex_i, ex_j, ex_ok = [], [], []

    if nr > 0:
        (rsel,) = jnp.nonzero(processed, size=nr, fill_value=n)
        rok = rsel < n
        rs = jnp.minimum(rsel, n - 1).astype(jnp.int32)
        _, blo, bhi, glo, ghi = _known_region(positions, nbrs)
        cands = nbrs.candidates
        if cands.shape[1] < m2:
            cands = jnp.pad(cands, ((0, 0), (0, m2 - cands.shape[1])), constant_values=n)

        def survivors(rel, cid, cvalid, rs, nw):
            """Candidates closer than d_max that no real particle rules out, nearest first.

            The pre-filter witnesses are row ``rs``'s sector witnesses (spread over all
            directions) and its ``nw`` nearest candidates (the usual blockers); a "no"
            against any real particles is final. Returns slots into the candidate axis.
            """
            rx, ry = rel[..., 0], rel[..., 1]
            d2 = rx * rx + ry * ry
            near = cvalid & (d2 < dmax2)
            _, nearest = jax.lax.top_k(jnp.where(cvalid, -d2, -jnp.inf), nw)
            wid = jnp.concatenate([idx[rs], jnp.take_along_axis(cid, nearest, 1)], axis=1)
            w = pos_pad[wid] - positions[rs][:, None, :]
            wvalid = (wid < n)[:, None, :] & (wid[:, None, :] != cid[:, :, None])  # (B,C,W)
            et1 = _edge_test(rx, ry, w[:, None, :, 0], w[:, None, :, 1], wvalid, refine=False)
            surv = near & ~et1.no
            over = jnp.sum(surv, -1) > m2
            _, qs = jax.lax.top_k(jnp.where(surv, -d2, -jnp.inf), m2)  # (B, m2)
            return qs, jnp.take_along_axis(surv, qs, -1), over

        def row_local(rs, rok):
            # Rows recomputed exactly among the candidates of their cell block: every
            # particle closer than d_max is one (checked: `covered`), and a "no" is final.
            # A "yes" is final if its smallest empty circle lies inside the known block;
            # otherwise (edges across holes) that pair alone goes to the all-N pair test.
            # O(C (K + 16)) per row, independent of N.
            cid = cands[rs]  # (B_r, C)
            cvalid = cid < n
            rel = pos_pad[cid] - positions[rs][:, None, :]
            qs, qok, over = survivors(rel, cid, cvalid, rs, min(_ROW_NEAREST, cid.shape[1]))
            qid = jnp.take_along_axis(cid, qs, -1)
            v = jnp.take_along_axis(rel, qs[..., None], 1)  # (B_r, m2, 2)
            pvalid = cvalid[:, None, :] & (cid[:, None, :] != qid[..., None])
            et2 = _edge_test(v[..., 0], v[..., 1], rel[:, None, :, 0], rel[:, None, :, 1], pvalid)
            cx, cy = _centre(v[..., 0], v[..., 1], et2.t_star)
            lo, hi, g0, g1 = (x[rs][:, None] for x in (blo, bhi, glo, ghi))
            cert = _in_known(cx, cy, lo, hi, g0, g1)
            zero = jnp.zeros((rs.shape[0],), dt)
            covered = _in_known(
                zero, zero, blo[rs], bhi[rs], glo[rs], ghi[rs], radius=jnp.sqrt(dmax2)
            )
            yes, open_ = et2.yes & cert, et2.yes & ~cert
            return qid.astype(jnp.int32), qok, yes, et2.no, open_, over | ~covered

        def row_exact(rs, rok):
            # Rows recomputed against all N particles: neither the cell block nor a stale
            # list can hide a neighbour. O(N (K + 16)) per row.
            rel = positions[None, :, :] - positions[rs][:, None, :]  # (B_r, N, 2)
            self_ = ar[None] == rs[:, None]
            cid = jnp.broadcast_to(ar[None], self_.shape)
            qs, qok, over = survivors(rel, cid, ~self_, rs, min(_ROW_NEAREST, n))
            qs = qs.astype(jnp.int32)
            v = jnp.take_along_axis(rel, qs[..., None], 1)  # (B_r, m2, 2)
            pvalid = ~self_[:, None, :] & (ar[None, None, :] != qs[..., None])
            et2 = _edge_test(
                v[..., 0], v[..., 1], rel[:, None, :, 0], rel[:, None, :, 1], pvalid
            )  # (B_r, m2) against all N
            return qs, qok, et2.yes, et2.no, jnp.zeros_like(qok), over

        def settle(rs, rok, qs, qok):
            """Pairs (lo, hi) of recomputed rows and which of them this row reports."""
            qok = qok & rok[:, None]
            ri = jnp.broadcast_to(rs[:, None], qs.shape)
            lo_, hi_ = jnp.minimum(ri, qs), jnp.maximum(ri, qs)
            # Already in `mask`: the mask holds (lo, hi) in row lo only.
            in_mask = jnp.any(res.mask[lo_] & (idx[lo_] == hi_[..., None]), axis=-1)
            # Shared by two recomputed rows: keep it in the lower row only.
            dup = processed[qs] & (qs < ri)
            return lo_, hi_, qok & ~in_mask & ~dup

        qs, qok, q_yes, q_no, q_open, fail = _blocked(row_local, rs, rok)
        lo_, hi_, keep = settle(rs, rok, qs, qok)
        # Rows the block cannot settle (the d_max disc reaching past it, more survivors
        # than slots, float degeneracy) go to the all-N recomputation.
        fail = rok & (fail | jnp.any(keep & ~q_yes & ~q_no & ~q_open, -1))
        ng = -(-int(global_rows) // _ROW_BLOCK) * _ROW_BLOCK
        unresolved = unresolved | (jnp.sum(fail) > ng)
        ex_i.append(lo_.reshape(-1))
        ex_j.append(hi_.reshape(-1))
        ex_ok.append((keep & q_yes & ~fail[:, None]).reshape(-1))
        pair_src.append(
            (lo_.reshape(-1), hi_.reshape(-1), (keep & q_open & ~fail[:, None]).reshape(-1))
        )
        if ng > 0:
            (gsel,) = jnp.nonzero(fail, size=ng, fill_value=nr)
            gok = gsel < nr
            gs = rs[jnp.minimum(gsel, nr - 1)]
            qs, qok, q_yes, q_no, _, over = _blocked(row_exact, gs, gok)
            glo_, ghi_, gkeep = settle(gs, gok, qs, qok)
            unresolved = unresolved | jnp.any(gok & over) | jnp.any(gkeep & ~q_yes & ~q_no)
            ex_i.append(glo_.reshape(-1))
            ex_j.append(ghi_.reshape(-1))
            ex_ok.append((gkeep & q_yes).reshape(-1))

    # All-N pair test of the ambiguous witness pairs and the recomputed rows' open pairs.
    src_i, src_j, src_want = (jnp.concatenate(x) for x in zip(*pair_src, strict=True))
    unresolved = unresolved | (jnp.sum(src_want) > npairs)
    if npairs > 0:
        npb = -(-npairs // _ROW_BLOCK) * _ROW_BLOCK
        (sel,) = jnp.nonzero(src_want, size=npb, fill_value=src_want.shape[0])
        sok = sel < src_want.shape[0]
        sel_c = jnp.minimum(sel, src_want.shape[0] - 1)
        pi, pj = src_i[sel_c], src_j[sel_c]

        def pair_exact(pi, pj):
            # Relative coordinates are one rounded subtraction from the inputs, as the error
            # bounds of `_edge_test` assume.
            v = positions[pj] - positions[pi]
            p = positions[None, :, :] - positions[pi][:, None, :]  # (B_p, N, 2)
            pvalid = (ar[None] != pi[:, None]) & (ar[None] != pj[:, None])
            et = _edge_test(v[:, 0], v[:, 1], p[..., 0], p[..., 1], pvalid)
            return et.yes, et.no

        p_yes, p_no = _blocked(pair_exact, pi, sok, aux=pj)
        unresolved = unresolved | jnp.any(sok & ~p_yes & ~p_no)
        # The pair results come first, then the rows': the slot order of the insertion
        # candidates (and so the random draw each one gets) is the same as before the
        # rows were made local, whenever no row needs the all-N recomputation.
        ex_i.insert(0, pi)
        ex_j.insert(0, pj)
        ex_ok.insert(0, sok & p_yes)

    if ex_i:
        e_ok = jnp.concatenate(ex_ok)
        e_i = jnp.where(e_ok, jnp.concatenate(ex_i), n).astype(jnp.int32)
        e_j = jnp.where(e_ok, jnp.concatenate(ex_j), n).astype(jnp.int32)
    else:
        e_ok = jnp.zeros((0,), bool)
        e_i = e_j = jnp.zeros((0,), jnp.int32)
    return VoronoiCandidates(
        mask=res.mask,
        extra_i=e_i,
        extra_j=e_j,
        extra_mask=e_ok,
        unresolved=unresolved,
        cell_overflow=res.cell_overflow,
        out_of_grid=res.out_of_grid,
    )
