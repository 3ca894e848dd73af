"""Certified Delaunay edge test of the sector witness list (:func:`delaunay_mask`).

Every witness ``j`` of ``i`` is tested as an edge against all other witnesses. "Not an edge"
is always final; "edge" is reported only if its smallest empty circle lies where all
particles are known and row ``i`` is complete (its witness-Voronoi "flower" holds no unseen
particle closer than ``max_distance``). Pairs and rows that fail get a second chance against
the candidates of the cell block; what still fails is flagged, never dropped silently.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._predicates import _centre, _edge_test, _in_known
from ._witness import NeighborList, _known_region, _sector, _stale_coverage

__all__ = ["DelaunayMask", "delaunay_mask"]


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
