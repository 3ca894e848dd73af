"""Per-step geometry of the loop: the witness list and the insertion candidates.

Two ways to find the insertion candidates (``SimConfig.geometry``):

* ``"kinetic"`` (default): the Delaunay triangulation carried in the loop state is
  repaired by edge flips (:func:`~jaxnodule.internal.repair_triangulation`); its edges
  closer than d_max are the candidates. O(N) per step.
* ``"certified"``: the certified witness-list pairs (:mod:`jaxnodule._geometry`) are
  completed exactly by :func:`~jaxnodule.voronoi_candidates`, every step.

Either way linked pairs are removed by a sorted-key lookup. The witness list itself is
still kept for the soft core's pair list (``_step_solve``) when repulsion is on.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._geometry import (
    CellGrid,
    NeighborList,
    Triangulation,
    build_code,
    cell_grid,
    delaunay_triangulation,
    neighbor_list,
    pending_triangulation,
    repair_or_request,
    repair_triangulation,
    triangulation_edges,
    voronoi_candidates,
)
from ._config import SimConfig
from ._gradients import squared_length
from ._params import Params
from ._state import Links, State


def uses_kinetic(config: SimConfig) -> bool:
    """Whether the run keeps a triangulation (kinetic geometry with insertion on)."""
    if config.geometry not in ("kinetic", "certified"):
        raise ValueError(
            f"SimConfig.geometry={config.geometry!r} is not known: use 'kinetic' (the "
            "default, a maintained Delaunay triangulation) or 'certified'"
        )
    if config.rebuild not in ("auto", "callback", "host"):
        raise ValueError(
            f"SimConfig.rebuild={config.rebuild!r} is not known: use 'auto' (the default), "
            "'callback' (Qhull inside the loop) or 'host' (the driver rebuilds between calls)"
        )
    return config.mechanisms.insertion and config.geometry == "kinetic"


def host_rebuild(config: SimConfig) -> bool:
    """Whether the loop leaves the triangulation's rebuild to the host driver."""
    return uses_kinetic(config) and config.rebuild == "host"


def uses_witness_list(config: SimConfig) -> bool:
    """Whether the run keeps a witness list (soft core, or certified insertion geometry)."""
    m = config.mechanisms
    return m.repulsion or (m.insertion and not uses_kinetic(config))


def initial_triangulation(r, config: SimConfig) -> Triangulation | None:
    """The run's first triangulation (``None`` unless :func:`uses_kinetic`).

    With the host rebuild, a placeholder that makes the first step request the build.
    """
    if host_rebuild(config):
        return pending_triangulation(r.shape[0])
    return delaunay_triangulation(r) if uses_kinetic(config) else None


def make_grid(config: SimConfig) -> CellGrid | None:
    """Neighbour-search grid over the box plus a 0.5 d0 margin (static).

    The margin is kept small on purpose: outside the grid nothing exists (a particle there
    raises ``out_of_grid``), which certifies the empty circles of hull edges; margin cells
    that are never inside a particle's 3x3 block would be unseen space instead.
    """
    if not uses_witness_list(config):
        return None
    lo, hi = -0.5, config.box + 0.5
    return cell_grid((lo, lo), (hi, hi), config.grid_cell, config.cell_capacity)


def _build(r, config: SimConfig, grid):
    return neighbor_list(r, grid, per_sector=config.per_sector)


class Candidates(NamedTuple):
    """Unlinked Voronoi pairs closer than d_max: the insertion candidates of one step.

    Attributes:
        ij: (P, 2) int32 pairs (i, j), i < j; the first N·K rows follow the witness list
            ((i, nbrs.idx[i, k]) row-major), the last E are the exact fallback's extras.
        ok: (P,) bool, valid and not linked.
    """

    ij: jax.Array
    ok: jax.Array


def step_geometry(
    state: State,
    nbrs: NeighborList | None,
    tri: Triangulation | None,
    params: Params,
    config: SimConfig,
    grid,
):
    """Witness list (reused while valid) and insertion candidates at current positions.

    Kinetic geometry repairs ``tri`` by flips (or rebuilds it by Qhull) and takes its
    edges. Certified geometry completes the witness-list pairs by
    :func:`voronoi_candidates`, which settles uncertified rows and pairs against all
    particles; if even that cannot resolve the step with a stale list, the list is
    rebuilt and the step recomputed.

    Returns:
        (nbrs, tri, cand, bad, uncertain): the list and triangulation (each ``None``
        where not used), :class:`Candidates` (None without insertion), a geometry-problem
        flag (capacity, or a triangulation that could not be built) and an
        unresolved-geometry flag (co-circular candidates, duplicate particles).
    """
    r = state.particles.r
    n = r.shape[0]
    bad = jnp.array(False)
    if nbrs is not None:
        disp = jnp.max(jnp.abs(r - nbrs.reference))
        nbrs = jax.lax.cond(disp > config.skin, lambda: _build(r, config, grid), lambda: nbrs)
        bad = nbrs.cell_overflow | nbrs.out_of_grid
    if not config.mechanisms.insertion:
        return nbrs, tri, None, bad, jnp.array(False)
    if uses_kinetic(config):
        repair = repair_or_request if host_rebuild(config) else repair_triangulation
        tri, ch = repair(r, tri, config.max_flips)
        ij, own = triangulation_edges(tri)
        dij = jnp.sqrt(squared_length(r[ij[:, 1]] - r[ij[:, 0]]))
        valid = own & (dij < params.d_max)
        ok = valid & ~_linked(ij[:, 0], ij[:, 1], state.links, n)
        uncertain = jnp.any(ch.near.reshape(-1) & valid) | (build_code(tri.status) != 0)
        return nbrs, tri, Candidates(ij, ok), bad | ~ch.valid, uncertain

    def pairs(nb):
        # Dense nodules leave many rows with > per_sector neighbours per sector (measured:
        # 50 of 400 rows after 16 h, 918 of 10,000 in a 5 x 5 tiling of that state), so
        # N/4 rows are recomputed in their cell block. That tiling also needed 65-128
        # all-N pair tests (the ambiguous pairs and edges across holes), hence N/32.
        return voronoi_candidates(
            r, nb, params.d_max, fallback_rows=max(8, n // 4), fallback_pairs=max(16, n // 32)
        )

    vc = pairs(nbrs)
    stale = jnp.any(nbrs.reference != r)

    def retry():
        fresh = _build(r, config, grid)
        return fresh, pairs(fresh)

    nbrs, vc = jax.lax.cond(vc.unresolved & stale, retry, lambda: (nbrs, vc))
    links = state.links
    kk = nbrs.idx.shape[1]
    ij = jnp.concatenate(
        [
            jnp.stack([jnp.repeat(jnp.arange(n, dtype=jnp.int32), kk), nbrs.idx.reshape(-1)], 1),
            jnp.stack([vc.extra_i, vc.extra_j], 1),
        ]
    )
    valid = jnp.concatenate([vc.mask.reshape(-1), vc.extra_mask])
    # (M, K): slot l links lo to its k-th witness; candidate pairs have i < j, links may
    # not (user-built states)
    l_lo, l_hi = jnp.minimum(links.i, links.j), jnp.maximum(links.i, links.j)
    eq = (nbrs.idx[l_lo] == l_hi[:, None]) & links.active[:, None]
    linked_w = jnp.zeros(nbrs.idx.shape, bool).at[l_lo].max(eq).reshape(-1)
    linked_x = _linked(vc.extra_i, vc.extra_j, links, n)
    ok = valid & ~jnp.concatenate([linked_w, linked_x])
    ij = jnp.minimum(ij, n - 1)  # padding rows are never ok
    bad = nbrs.cell_overflow | nbrs.out_of_grid
    return nbrs, tri, Candidates(ij, ok), bad, vc.unresolved


def _linked(a, b, links: Links, n: int):
    """(E,) bool: pair (a, b), a < b, is an active link. O((E + M) log M) by sorting.

    The key min(i, j) (N + 1) + max(i, j) identifies an unordered pair; an all-pairs
    comparison would be O(E M), which is O(N²) here (E and M both grow with N).
    """
    wide = n * (n + 1) >= 2**31 - 1
    if wide and not jax.config.jax_enable_x64:
        raise ValueError(
            f"N={n} particles need 64-bit pair keys: enable float64 "
            "(jax.config.update('jax_enable_x64', True)) or use N <= 46,000"
        )
    ity = jnp.int64 if wide else jnp.int32
    big = jnp.iinfo(ity).max
    lo, hi = jnp.minimum(links.i, links.j), jnp.maximum(links.i, links.j)
    lkey = jnp.where(links.active, lo.astype(ity) * (n + 1) + hi, big)
    lkey = jnp.sort(lkey)
    ekey = a.astype(ity) * (n + 1) + b
    pos = jnp.minimum(jnp.searchsorted(lkey, ekey), lkey.shape[0] - 1)
    return lkey[pos] == ekey
