"""Public pair list: compacted Voronoi-neighbour pairs and the host check of its flags.

:func:`delaunay_pairs` (exact by default: the certified test completed by
:func:`voronoi_candidates`) and :func:`certified_delaunay_pairs` (the certified test alone,
possibly incomplete, flagged) return a :class:`DelaunayPairs`; :func:`raise_on_overflow`
turns its flags into a :class:`~jaxnodule.GeometryError`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import RESULTS, GeometryError, geometry_result
from .._misc import is_concrete
from ._cells import DEFAULT_CELL_FACTOR, CellGrid, _as_float, cell_grid_for
from ._complete import voronoi_candidates
from ._mask import delaunay_mask
from ._witness import DEFAULT_PER_SECTOR, DEFAULT_SECTORS, neighbor_list

__all__ = ["DelaunayPairs", "certified_delaunay_pairs", "delaunay_pairs", "raise_on_overflow"]


class DelaunayPairs(NamedTuple):
    """Compacted Voronoi-neighbour pairs closer than ``max_distance``.

    From :func:`delaunay_pairs` (exact, the default) the valid entries are exactly the
    Delaunay edges shorter than ``max_distance`` unless a flag is set; from
    :func:`certified_delaunay_pairs` every valid entry is a Delaunay edge, but edges may be
    missing, and then ``insufficient_witnesses`` (or ``degenerate``) is set. With
    ``cell_overflow`` or ``out_of_grid`` set (candidates lost) neither list is reliable.

    Attributes:
        i: (P,) int32 first particle, ``i < j``; padded with ``N``.
        j: (P,) int32 second particle; padded with ``N``.
        mask: (P,) bool, valid entries (the first ``count``), sorted by ``(i, j)``.
        count: () int32 number of pairs found (may exceed P: see ``pair_overflow``).
        ambiguous_count: () int32 number of undecided pairs (not in the list): those the
            certified test could not certify (certified kernel), or those the exact test
            against all N particles leaves undecided, co-circular within round-off (exact).
        pair_overflow: () bool, more pairs than the capacity P.
        cell_overflow: () bool, a grid cell exceeded its capacity.
        out_of_grid: () bool, a particle lies outside the grid.
        insufficient_witnesses: () bool, a certificate failed (raise ``per_sector``);
            certified kernel only (the exact path settles those pairs; always False there).
        degenerate: () bool, near co-circular pairs left undecided.
        fallback_overflow: () bool, exact path only: a capacity of the exact completion
            (``fallback_rows``, ``global_rows``, ``fallback_pairs``, or the 16 pre-filter
            survivors of a row) was exceeded, so pairs may be missing. Always False for the
            certified kernel.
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
    fallback_overflow: jax.Array

    @property
    def overflow(self) -> jax.Array:
        """Any capacity or coverage problem (everything except ``degenerate``)."""
        return (
            self.pair_overflow
            | self.cell_overflow
            | self.out_of_grid
            | self.insufficient_witnesses
            | self.fallback_overflow
        )


def _compact(ok, pi, pj, n, capacity):
    """The pairs ``(pi, pj)[ok]`` in ``capacity`` slots sorted by ``(i, j)``, and their count."""
    count = jnp.sum(ok, dtype=jnp.int32)
    (sel,) = jnp.nonzero(ok, size=capacity, fill_value=ok.shape[0])
    keep = sel < ok.shape[0]
    sel_c = jnp.minimum(sel, ok.shape[0] - 1)
    pi = jnp.where(keep, pi[sel_c], n).astype(jnp.int32)
    pj = jnp.where(keep, pj[sel_c], n).astype(jnp.int32)
    pi, pj = jax.lax.sort((pi, pj), num_keys=2)
    return pi, pj, count


def _pairs_core(positions, max_distance, grid, per_sector, sectors, capacity, fallback):
    """Certified pairs (``fallback`` None) or exact pairs (``fallback`` the static
    ``(fallback_rows, global_rows, fallback_pairs)`` of :func:`voronoi_candidates`)."""
    n = positions.shape[0]
    nbrs = neighbor_list(positions, grid, per_sector=per_sector, sectors=sectors)
    kk = nbrs.idx.shape[1]
    rows = jnp.repeat(jnp.arange(n, dtype=jnp.int32), kk)
    if fallback is None:
        res = delaunay_mask(positions, nbrs, max_distance)
        pi, pj, count = _compact(res.mask.reshape(-1), rows, nbrs.idx.reshape(-1), n, capacity)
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
            fallback_overflow=jnp.array(False),
        )
    f_rows, f_global, f_pairs = fallback
    vc = voronoi_candidates(
        positions,
        nbrs,
        max_distance,
        fallback_rows=f_rows,
        fallback_pairs=f_pairs,
        global_rows=f_global,
    )
    pi, pj, count = _compact(
        jnp.concatenate([vc.mask.reshape(-1), vc.extra_mask]),
        jnp.concatenate([rows, vc.extra_i]),
        jnp.concatenate([nbrs.idx.reshape(-1), vc.extra_j]),
        n,
        capacity,
    )
    return DelaunayPairs(
        i=pi,
        j=pj,
        mask=pi < n,
        count=count,
        ambiguous_count=vc.undecided,
        pair_overflow=count > capacity,
        cell_overflow=vc.cell_overflow,
        out_of_grid=vc.out_of_grid,
        insufficient_witnesses=jnp.array(False),
        degenerate=vc.undecided > 0,
        fallback_overflow=vc.fallback_overflow,
    )


_pairs_jit = jax.jit(_pairs_core, static_argnums=(3, 4, 5, 6))


def delaunay_pairs(
    positions: jax.Array,
    max_distance,
    *,
    grid: CellGrid | None | str = "auto",
    capacity: int | None = None,
    per_sector: int = DEFAULT_PER_SECTOR,
    sectors: int = DEFAULT_SECTORS,
    exact: bool = True,
    fallback_rows: int | None = None,
    global_rows: int | None = None,
    fallback_pairs: int | None = None,
) -> DelaunayPairs:
    """Voronoi (Delaunay) neighbour pairs closer than ``max_distance``; jittable.

    Guarantee (``exact=True``, the default): unless ``overflow`` is set, the valid entries
    are exactly the Delaunay edges with distance ``< max_distance``, each once, decided in
    exact arithmetic on the input coordinates, except that pairs co-circular within float
    round-off (where no unique Delaunay triangulation exists, e.g. exact square lattices)
    are left out and counted in ``ambiguous_count``, with ``degenerate`` set. The sector
    witness list and its certified edge test (:func:`delaunay_mask`) are completed exactly
    by :func:`voronoi_candidates`, the path the simulation uses per event: rows the
    certified test leaves ``incomplete`` are recomputed among their cell block's
    candidates, or against all N particles where the block cannot settle them, and the
    remaining open pairs are tested against all N particles. Its static capacities
    (``fallback_rows``, ``global_rows``, ``fallback_pairs``) bound that work; exceeding one
    sets ``fallback_overflow`` (part of ``overflow``), never drops a pair silently.

    Without ``vmap`` the exact path's cost follows the rows and pairs that need it (blocks
    of 8 under ``lax.cond``); under ``vmap`` every block runs, so the cost grows with the
    capacities (``O(global_rows * N)`` and ``O(fallback_pairs * N)``).

    ``exact=False`` is :func:`certified_delaunay_pairs`: the certified test alone, cheaper,
    whose list may be incomplete (then ``insufficient_witnesses`` or ``degenerate`` is set).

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
        exact: static; ``True`` completes the certified list exactly (see above).
        fallback_rows: static, exact path: incomplete rows recomputed in their cell block;
            default ``N`` (every row, so this capacity cannot be exceeded).
        global_rows: static, exact path: rows recomputed against all N particles when the
            block cannot settle them; default ``max(8, N // 8)``.
        fallback_pairs: static, exact path: open pairs tested against all N particles;
            default ``2 * N`` (an exact square lattice leaves two undecided diagonals per
            square).

    Returns:
        :class:`DelaunayPairs`. Check ``overflow`` (or call :func:`raise_on_overflow`)
        before trusting the list; ``degenerate`` pairs are left out.
    """
    positions = _as_float(positions)
    n = positions.shape[0]
    if capacity is None:
        capacity = max(3 * n, 1)
    if exact:
        fallback = (
            n if fallback_rows is None else int(fallback_rows),
            max(8, n // 8) if global_rows is None else int(global_rows),
            max(16, 2 * n) if fallback_pairs is None else int(fallback_pairs),
        )
    elif (fallback_rows, global_rows, fallback_pairs) != (None, None, None):
        raise ValueError("fallback_rows, global_rows and fallback_pairs need exact=True")
    else:
        fallback = None
    concrete = is_concrete(positions) and is_concrete(max_distance)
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
    return fn(positions, max_distance, grid, per_sector, sectors, capacity, fallback)


def certified_delaunay_pairs(
    positions: jax.Array,
    max_distance,
    *,
    grid: CellGrid | None | str = "auto",
    capacity: int | None = None,
    per_sector: int = DEFAULT_PER_SECTOR,
    sectors: int = DEFAULT_SECTORS,
) -> DelaunayPairs:
    """Certified, possibly incomplete, Voronoi-neighbour pairs closer than ``max_distance``.

    The certified witness-list test (:func:`delaunay_mask`) alone, compacted:
    :func:`delaunay_pairs` with ``exact=False`` (same arguments, see there). Every valid
    entry is a Delaunay edge shorter than ``max_distance`` (decided exactly); edges whose
    certificate fails are *left out* and flagged: ``insufficient_witnesses`` (raise
    ``per_sector`` or the cell size), ``degenerate`` (near co-circular), and the capacity
    flags. On plain random layers ``insufficient_witnesses`` is common (a sector holding
    more neighbours than ``per_sector``); use :func:`delaunay_pairs` for the complete list.

    Returns:
        :class:`DelaunayPairs` (``fallback_overflow`` always False).
    """
    return delaunay_pairs(
        positions,
        max_distance,
        grid=grid,
        capacity=capacity,
        per_sector=per_sector,
        sectors=sectors,
        exact=False,
    )


def raise_on_overflow(result, *, degenerate: str = "ignore", throw: bool = True) -> RESULTS:
    """Host helper: the flags of a result as :class:`jaxnodule.RESULTS`; raise if any is set.

    Args:
        result: :class:`DelaunayPairs` or :class:`DelaunayMask` (concrete, unbatched or
            batched: any set flag counts).
        degenerate: ``"ignore"`` or ``"raise"`` for near co-circular pairs.
        throw: raise on a set flag (the default); ``False`` returns the code.

    Returns:
        The :class:`jaxnodule.RESULTS` bits of the flags that are set.

    Raises:
        GeometryError: (a ``RuntimeError``) naming each capacity or parameter to raise.
    """
    if degenerate not in ("ignore", "raise"):
        raise ValueError(f"degenerate={degenerate!r}: use 'ignore' or 'raise'")
    code = geometry_result(result, degenerate=degenerate == "raise")
    where = "delaunay_pairs"
    if code & RESULTS.pair_capacity:
        where += f" (pair count {int(np.max(result.count))})"
    return RESULTS.error_if(code, throw=throw, where=where, exception=GeometryError)
