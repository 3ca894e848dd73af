"""Sector witness list: the per-particle witnesses of the edge test and their coverage.

The plane around particle ``i`` is cut into ``sectors`` equal angular sectors and the
``per_sector`` nearest candidates of each sector are kept as *witnesses*; for each sector the
distance of the nearest candidate that was *not* kept is recorded (the *coverage*). A list
stays usable after particles move: :func:`_stale_coverage` and :func:`_known_region` say
what a stale list still vouches for (bounds widened by the largest displacement, a skin).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._cells import CellGrid, _as_float, _cell_candidates

__all__ = ["DEFAULT_PER_SECTOR", "DEFAULT_SECTORS", "NeighborList", "neighbor_list"]

DEFAULT_SECTORS = 8
DEFAULT_PER_SECTOR = 3
#: Angular half-widths, as fractions of a sector, of the bands along sector edges whose
#: nearest non-witness the list records (``NeighborList.edge_coverage``): a stale list whose
#: particles moved by delta uses the narrowest band that a turn of asin(2 delta / coverage)
#: cannot leave. At most a quarter sector, so a direction is near one edge only.
_EDGE_BANDS = (1 / 4, 1 / 16, 1 / 64)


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
    positions = _as_float(positions)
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
