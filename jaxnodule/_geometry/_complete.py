"""Exact completion of the certified mask (:func:`voronoi_candidates`).

:func:`delaunay_mask` never reports a wrong pair but leaves rows ``incomplete`` and pairs
``ambiguous``. This module settles them exactly: incomplete rows are recomputed among their
cell block's candidates (or against all N particles where the block cannot settle them), and
the remaining open pairs are tested as edges against all N particles. Only an exceeded
capacity or float degeneracy can remain, and both are flagged.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._cells import _as_float
from ._mask import delaunay_mask
from ._predicates import _centre, _edge_test, _in_known
from ._witness import NeighborList, _known_region

__all__ = ["VoronoiCandidates", "voronoi_candidates"]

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
            are still all correct; some may be missing. Equals
            ``fallback_overflow | (undecided > 0)``.
        cell_overflow: () bool, propagated from the neighbour list: candidates were dropped
            and even ``mask`` is unreliable (raise ``CellGrid.capacity``).
        out_of_grid: () bool, a particle lies outside the grid: as ``cell_overflow``.
        fallback_overflow: () bool, the capacity part of ``unresolved``: more incomplete
            rows than ``fallback_rows``, more rows the block cannot settle than
            ``global_rows``, more open pairs than ``fallback_pairs``, or a row recomputed
            against all N with more than 16 survivors of the pre-filter. Some pairs may be
            missing.
        undecided: () int32, the degeneracy part of ``unresolved``: pairs that even the
            test against all N particles leaves undecided (co-circular within float
            round-off; no Voronoi edge exists for exactly co-circular points). Not reported.
    """

    mask: jax.Array
    extra_i: jax.Array
    extra_j: jax.Array
    extra_mask: jax.Array
    unresolved: jax.Array
    cell_overflow: jax.Array
    out_of_grid: jax.Array
    fallback_overflow: jax.Array
    undecided: jax.Array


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
    positions = _as_float(positions)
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
    exceeded = jnp.sum(inc) > nr
    undecided = jnp.zeros((), jnp.int32)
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
        exceeded = exceeded | (jnp.sum(fail) > ng)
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
            exceeded = exceeded | jnp.any(gok & over)
            undecided = undecided + jnp.sum(gkeep & ~q_yes & ~q_no, dtype=jnp.int32)
            ex_i.append(glo_.reshape(-1))
            ex_j.append(ghi_.reshape(-1))
            ex_ok.append((gkeep & q_yes).reshape(-1))

    # All-N pair test of the ambiguous witness pairs and the recomputed rows' open pairs.
    src_i, src_j, src_want = (jnp.concatenate(x) for x in zip(*pair_src, strict=True))
    exceeded = exceeded | (jnp.sum(src_want) > npairs)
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
        undecided = undecided + jnp.sum(sok & ~p_yes & ~p_no, dtype=jnp.int32)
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
        unresolved=exceeded | (undecided > 0),
        cell_overflow=res.cell_overflow,
        out_of_grid=res.out_of_grid,
        fallback_overflow=exceeded,
        undecided=undecided,
    )
