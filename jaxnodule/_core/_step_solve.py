"""Per-step equilibrium of the loop, with the soft-core pair list kept valid during the solve."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._blocks import Blocks, build_blocks, empty_blocks
from ._config import SimConfig
from ._energy import Pairs, pack
from ._equilibrium import equilibrate
from ._factor import Factor, factorise, restricted_coo
from ._gradients import squared_length
from ._hessian import hessian_blocks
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
    d2 = squared_length(r[jj] - r[i])
    # from row i if i < j, or if i is missing from row j (witness lists are not symmetric)
    in_other = jnp.any(idx[jj] == i[:, None], axis=1)
    keep = valid & (d2 < cutoff**2) & ((i < j) | ~in_other)
    (sel,) = jnp.nonzero(keep, size=capacity, fill_value=n * kk)
    ok = sel < n * kk
    sel = jnp.minimum(sel, n * kk - 1)
    pairs = Pairs(jnp.where(ok, i[sel], n), jnp.where(ok, j[sel], n))
    return pairs, jnp.sum(keep) > capacity


def uses_factor(config: SimConfig) -> bool:
    """Whether the loop carries a preconditioner (``NewtonCG(preconditioner=...)`` "lu" or
    "blocks")."""
    solver = config.solver
    return getattr(solver, "preconditioner", "jacobi") in ("lu", "blocks") and getattr(
        solver, "precondition", False
    )


def empty_factor(state: State, config: SimConfig) -> Factor | Blocks | None:
    """The carried preconditioner with nothing built yet, of the loop's fixed shapes.

    A :class:`Factor` (token 0) for ``"lu"``, a :class:`Blocks` for ``"blocks"``, or None.
    """
    if not uses_factor(config):
        return None
    if config.solver.preconditioner == "blocks":
        r = state.particles.r
        return empty_blocks(r.shape[0], config.solver.block_size, r.dtype)
    n, m = state.particles.r.shape[0], state.links.i.shape[0]
    p = config.pair_capacity * n if config.mechanisms.repulsion else 0
    e = 36 * m + 16 * p + 3 * n
    dt = state.particles.r.dtype
    zi = jnp.zeros((e,), jnp.int32)
    return Factor(jnp.zeros((), jnp.int32), zi, zi, jnp.zeros((e,), dt), jnp.zeros((), jnp.int32))


def _refreshed(factor: Factor | None, particles, links, params, config: SimConfig, pairs):
    """The factor, rebuilt at this configuration if it is missing or went stale."""
    if factor is None:
        return None
    m = config.mechanisms
    is_blocks = isinstance(factor, Blocks)
    missing = ~factor.built if is_blocks else factor.token == 0
    limit = config.solver.refresh_evals
    if limit is None:  # the measured defaults (NewtonCG.refresh_evals)
        limit = 80 if is_blocks else 30
    need = missing | (factor.last > limit)

    def refresh():
        # the preconditioner is not differentiated (only CG's directions use it)
        p, lk, prm = jax.lax.stop_gradient((particles, links, params))
        h = hessian_blocks(m)(pack(p.r, p.phi), p, lk, prm, pairs)
        free = ~p.fixed if m.fixed_boundary else jnp.ones_like(p.fixed)
        rows, cols, vals = restricted_coo(h, free)
        if is_blocks:
            b = config.solver.block_size
            new = build_blocks(rows, cols, vals, p.r, b, factor.last)
            return new._replace(inv=new.inv.astype(factor.inv.dtype))
        tok = factorise(jnp.zeros((), jnp.int32), rows, cols, vals)
        return Factor(tok, rows, cols, vals.astype(factor.vals.dtype), factor.last)

    return jax.lax.cond(need, refresh, lambda: factor)


def _precond_arg(f):
    """What the minimiser's ``lu`` argument takes: the LU token, or the blocks."""
    if f is None:
        return None
    return f if isinstance(f, Blocks) else f.token


def _equilibrate(state: State, params, config: SimConfig, nbrs, active=None, factor=None):
    """Equilibrium solve; with the soft core, on a compact pair list kept valid.

    Args:
        factor: the carried LU preconditioner (:func:`empty_factor`), or None. It is
            refreshed before the solve if missing or stale (:mod:`._factor`).

    Returns:
        (particles, info, pair_problem, factor): ``pair_problem`` flags a pair-list
        overflow or a solve that kept moving particles farther than the list covers;
        ``factor`` is the (possibly refreshed) preconditioner with ``last`` set to this
        solve's evaluations.
    """
    m = config.mechanisms

    def done(f, info):
        return None if f is None else f._replace(last=info.evaluations.astype(jnp.int32))

    if not m.repulsion:
        f = _refreshed(factor, state.particles, state.links, params, config, None)
        particles, info = equilibrate(
            state.particles,
            state.links,
            params,
            m,
            neighbors=None,
            solver=config.solver,
            active=active,
            lu=_precond_arg(f),
        )
        return particles, info, jnp.array(False), done(f, info)
    n = state.particles.r.shape[0]
    cap = config.pair_capacity * n
    cutoff = params.d_core + 2 * PAIR_MARGIN

    def solve(particles, f):
        pairs, over = repulsion_pairs(particles.r, nbrs.idx, cutoff, cap)
        f = _refreshed(f, particles, state.links, params, config, pairs)
        p2, info = equilibrate(
            particles,
            state.links,
            params,
            m,
            neighbors=pairs,
            solver=config.solver,
            active=active,
            lu=_precond_arg(f),
        )
        moved = jnp.max(squared_length(p2.r - particles.r))
        return p2, info, over, moved > PAIR_MARGIN**2, done(f, info)

    def cond(c):
        _, _, _, stale, tries, _, _ = c
        return stale & (tries < 5)

    def body(c):
        particles, _, over, _, tries, evals, f = c
        p2, info, o2, stale, f = solve(particles, f)
        return p2, info, over | o2, stale, tries + 1, evals + info.evaluations, f

    p1, info1, over1, stale1, f1 = solve(state.particles, factor)
    particles, info, over, stale, _, evals, f = jax.lax.while_loop(
        cond, body, (p1, info1, over1, stale1, jnp.ones((), jnp.int32), info1.evaluations, f1)
    )
    f = None if f is None else f._replace(last=evals.astype(jnp.int32))
    return particles, info._replace(evaluations=evals), over | stale, f
