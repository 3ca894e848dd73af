"""Per-step equilibrium of the loop, with the soft-core pair list kept valid during the solve."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._config import SimConfig
from ._energy import Pairs
from ._equilibrium import equilibrate
from ._state import State

PAIR_MARGIN = 0.15


def repulsion_pairs(r, idx, cutoff, capacity: int):
    """Witness-list pairs closer than ``cutoff``, each unordered pair once, compacted.

    Args:
        r: (N, 2) positions, d0.
        idx: (N, K) witness list (padding N).
        cutoff: pair distance cutoff, d0.
        capacity: static number of pair slots P.

    Returns:
        (:class:`~jaxnodule.Pairs` of shape (P,), overflow flag).
    """
    n, kk = idx.shape
    i = jnp.repeat(jnp.arange(n, dtype=jnp.int32), kk)
    j = idx.reshape(-1).astype(jnp.int32)
    valid = j < n
    jj = jnp.where(valid, j, 0)
    d2 = jnp.sum((r[jj] - r[i]) ** 2, axis=-1)
    # from row i if i < j, or if i is missing from row j (witness lists are not symmetric)
    in_other = jnp.any(idx[jj] == i[:, None], axis=1)
    keep = valid & (d2 < cutoff**2) & ((i < j) | ~in_other)
    (sel,) = jnp.nonzero(keep, size=capacity, fill_value=n * kk)
    ok = sel < n * kk
    sel = jnp.minimum(sel, n * kk - 1)
    pairs = Pairs(jnp.where(ok, i[sel], n), jnp.where(ok, j[sel], n))
    return pairs, jnp.sum(keep) > capacity


def _equilibrate(state: State, params, config: SimConfig, nbrs, active=None):
    """Equilibrium solve; with the soft core, on a compact pair list kept valid.

    Returns:
        (particles, info, pair_problem): ``pair_problem`` flags a pair-list overflow or a
        solve that kept moving particles farther than the list covers.
    """
    m = config.mechanisms
    if not m.repulsion:
        particles, info = equilibrate(
            state.particles,
            state.links,
            params,
            m,
            neighbors=None,
            solver=config.solver,
            active=active,
        )
        return particles, info, jnp.array(False)
    n = state.particles.r.shape[0]
    cap = config.pair_capacity * n
    cutoff = params.d_core + 2 * PAIR_MARGIN

    def solve(particles):
        pairs, over = repulsion_pairs(particles.r, nbrs.idx, cutoff, cap)
        p2, info = equilibrate(
            particles, state.links, params, m, neighbors=pairs, solver=config.solver, active=active
        )
        moved = jnp.max(jnp.sum((p2.r - particles.r) ** 2, axis=-1))
        return p2, info, over, moved > PAIR_MARGIN**2

    def cond(c):
        _, _, _, stale, tries, _ = c
        return stale & (tries < 5)

    def body(c):
        particles, _, over, _, tries, evals = c
        p2, info, o2, stale = solve(particles)
        return p2, info, over | o2, stale, tries + 1, evals + info.evaluations

    p1, info1, over1, stale1 = solve(state.particles)
    particles, info, over, stale, _, evals = jax.lax.while_loop(
        cond, body, (p1, info1, over1, stale1, jnp.ones((), jnp.int32), info1.evaluations)
    )
    return particles, info._replace(evaluations=evals), over | stale
