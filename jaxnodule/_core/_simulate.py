"""Event-driven simulation: Gillespie events, deterministic drift, mechanical equilibrium.

One jitted ``lax.while_loop`` runs the whole rule set with no Python per event:

1. Rates, in log space: removal of link l at log A + F^t_l/F0 (eqs. link_removal, fl);
   insertion between unlinked Voronoi neighbours closer than d_max at
   log B + log(1 − d/d_max) (eq. link_insert). ``exp`` is never taken of a rate, so huge
   tensions cannot overflow.
2. Waiting time τ = E/R with E ~ Exp(1) and log R = logsumexp(log rates); the event is
   chosen by Gumbel-max on the log rates (exact categorical sampling).
3. The step is Δt = min(τ, Δt_cap, time to the next frame). If it is cut short, no event
   happens (exact for frozen rates by memorylessness) and the rates are refreshed.
4. Over Δt, with the geometry frozen, rest lengths follow eq. (link_adjust) with noise
   (eq. noise) and anchors drift (eq. alpha and its angular twin). Both are integrated
   exactly for frozen geometry (see :func:`adapt_rest_lengths`, :func:`drift_anchors`),
   which equals the paper's Euler update to first order in Δt and stays stable for any
   C or α.
5. The event is applied, and mechanical equilibrium is solved again (warm start).

Choices where the paper is silent (documented in ``docs/model.md``):

* Links are removed only by the Bell rule. A link that stops being a Voronoi edge or
  stretches past d_max persists: links are cytoskeletal connections, and d_max limits only
  where *new* links can form. Strands of links spanning holes are part of the patterns.
* Rest lengths never drop below ``ell_min``; volume exclusion is a soft core of diameter
  ``d_core`` between any two particles (``Mechanisms.repulsion``).

Nothing is dropped silently: a full link table, a geometry capacity problem, a failed
equilibrium or a non-finite value stops the loop and sets a flag in :class:`Status`; the
host raises :class:`SimulationError` naming the cause and the fix.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._errors import SimulationError
from .._geometry import CellGrid, NeighborList, cell_grid, neighbor_list, voronoi_candidates
from ._density import density_std
from ._energy import Mechanisms, Pairs, link_tension, pack
from ._equilibrium import equilibrate
from ._minimise import NewtonCG
from ._params import Params
from ._state import Links, State

# Status bits (Status.error)
ERR_LINK_CAPACITY = 1
ERR_GEOMETRY = 2
ERR_EQUILIBRIUM = 4
ERR_NONFINITE = 8

_ERROR_TEXT = {
    ERR_LINK_CAPACITY: "the link table is full: an insertion found no free slot; rerun with "
    "a larger link capacity (init_state(capacity=...))",
    ERR_GEOMETRY: "the neighbour search overflowed: a grid cell held more than "
    "SimConfig.cell_capacity particles, a particle left the grid (box + 0.5 d0), or the "
    "soft-core pair list held more than SimConfig.pair_capacity pairs per particle; rerun "
    "with a larger SimConfig(cell_capacity=..., pair_capacity=...) or box",
    ERR_EQUILIBRIUM: "the mechanical equilibrium did not converge to the tolerance; raise "
    "SimConfig.solver max_iter or relax its tol",
    ERR_NONFINITE: "a non-finite value (NaN/inf) appeared in positions, rest lengths or tensions",
}


class SimConfig(NamedTuple):
    """Static settings of a run (hashable; changing them recompiles).

    Attributes:
        box: side length L, d0 (sets the cell grid and the S bins).
        mechanisms: switches; a switched-off mechanism is not traced at all.
        solver: equilibrium minimiser (its fields are static here).
        dt_cap: optional cap on the waiting time Δt (time units); ``None`` = no cap.
        save_every: frame interval, time units (default 1 = 10 min).
        cell_capacity: particles per grid cell of the neighbour search.
        per_sector: witnesses per angular sector of the neighbour search.
        s_bin: bin size of the density S, d0.
        grid_cell: cell size of the neighbour-search grid, d0; must be ≥ d_max
            (1.5 d_max lets the empty circles of edges along holes be certified).
        skin: the witness list is rebuilt when a particle moved more than this (d0)
            since it was built, or when the stale list cannot certify a row. A stale list
            is never wrong (its bounds are widened by the displacement), only more often
            uncertain, so the skin trades list rebuilds against re-tests.
        leap_tau: leap window τ, time units. 0 (default) is exact mode: one Gillespie
            event, then equilibrium. τ > 0 is leap mode: with rates frozen at the start of
            a window of length τ, every link is removed with probability
            −expm1(−R_l τ) and every insertion candidate inserted with −expm1(−R_p τ)
            (each at most once), then equilibrium is solved once. The event statistics
            over a window are exact for frozen rates; the error is that rates do not
            respond to events and tension changes inside the window (O(τ)). Measured in
            ``benchmarks/speed_accuracy.py``.
        pair_capacity: soft-core pair slots per particle. Pairs closer than
            d_core + 0.3 d0 are taken from the witness list before each solve (measured
            1.6 per particle in the nodules at 8 h); the list is rebuilt, and the solve
            continued, if a particle moved more than 0.15 d0 during it. Overflow stops
            the run with a flag.
    """

    box: float = 20.0
    mechanisms: Mechanisms = Mechanisms()
    solver: NewtonCG = NewtonCG()
    dt_cap: float | None = None
    save_every: float = 1.0
    cell_capacity: int = 48
    per_sector: int = 3
    s_bin: float = 2.0
    grid_cell: float = 3.0
    skin: float = 0.2
    leap_tau: float = 0.0
    pair_capacity: int = 4


class Counters(NamedTuple):
    """Cumulative event counts (int32 scalars) and integrated rates.

    Attributes:
        removals, insertions: events applied, by kind.
        refreshes: steps cut short (Δt cap or frame time) without an event.
        solves: equilibrium solves; solver_evaluations: their gradient/HVP evaluations.
        geometry_uncertain: steps whose Voronoi pairs could not all be settled even by
            the exact fallback after a rebuild (more flagged rows than its capacity, or
            float co-circularity); an insertion candidate may be missing in that step.
            Reported as a warning by :func:`jaxnodule.simulate`.
        removal_rate_integral, insertion_rate_integral: ∫ R dt of each kind's total rate
            over the steps taken (in leap mode: Σ over windows and slots of the event
            probability 1 − exp(−R τ)); the event counts minus these are martingales
            with variance at most the integrals (used by the tests).
        log_path: log-probability of the sampled event history given the mechanics
            (exact mode: Σ log R_chosen − ∫ R_total dt; leap mode: Σ over windows and
            slots of log p or log(1 − p), p = 1 − exp(−R τ)). Its derivative with respect
            to the parameters is the score of the score-function gradient estimator
            (:mod:`jaxnodule._particle_grad`); its value is not used by the loop.
    """

    removals: jax.Array
    insertions: jax.Array
    refreshes: jax.Array
    solves: jax.Array
    solver_evaluations: jax.Array
    geometry_uncertain: jax.Array
    removal_rate_integral: jax.Array
    insertion_rate_integral: jax.Array
    log_path: jax.Array


class Frames(NamedTuple):
    """Saved frames; leading axis F = number of frames, at t = k · save_every.

    Attributes:
        t: (F,) time, units of 1/B.
        r: (F, N, 2) positions, d0.
        phi: (F, N) angles.
        link_i, link_j: (F, M) link endpoints.
        active: (F, M) active link slots.
        tension: (F, M) Hooke force F∥ per slot, F0 (0 in free slots).
        S: (F,) coarse-grained density standard deviation.
        n_links: (F,) number of active links.
        removals, insertions, refreshes: (F,) cumulative event counts by kind.
        residual: (F,) equilibrium residual (max |force|, |torque|) of the saved state.
    """

    t: jax.Array
    r: jax.Array
    phi: jax.Array
    link_i: jax.Array
    link_j: jax.Array
    active: jax.Array
    tension: jax.Array
    S: jax.Array
    n_links: jax.Array
    removals: jax.Array
    insertions: jax.Array
    refreshes: jax.Array
    residual: jax.Array


class Status(NamedTuple):
    """Loop diagnostics: ``error`` is a bit set of ``ERR_*``; ``t_stop`` its time."""

    error: jax.Array
    t_stop: jax.Array
    residual: jax.Array


class Carry(NamedTuple):
    state: State
    nbrs: NeighborList | None
    tension: jax.Array
    residual: jax.Array
    counters: Counters
    status: Status


def make_grid(config: SimConfig) -> CellGrid | None:
    """Neighbour-search grid over the box plus a 0.5 d0 margin (static).

    The margin is kept small on purpose: outside the grid nothing exists (a particle there
    raises ``out_of_grid``), which certifies the empty circles of hull edges; margin cells
    that are never inside a particle's 3x3 block would be unseen space instead.
    """
    m = config.mechanisms
    if not (m.insertion or m.repulsion):
        return None
    lo, hi = -0.5, config.box + 0.5
    return cell_grid((lo, lo), (hi, hi), config.grid_cell, config.cell_capacity)


def adapt_rest_lengths(ell, d, params: Params, dt):
    """Rest lengths after Δt of eq. (link_adjust) with the link length d frozen.

    dℓ/dt = C d0 (F^t − F*)/F* with F^t = k max(d − ℓ, 0). For ℓ < d it relaxes
    exponentially to ℓ* = d − F*/k at rate λ = C d0 k/F*; for ℓ ≥ d (compressed, F^t = 0)
    it shrinks at C d0 until ℓ = d, then relaxes. This is the exact solution for frozen d,
    equal to the paper's Euler step (eq. noise without ξ) to O(Δt²), and unconditionally
    stable in C.

    Args:
        ell: (M,) rest lengths, d0.
        d: (M,) current link lengths, d0.
        params: uses C, k, F_star.
        dt: scalar step, time units.
    """
    rate = params.C  # × d0 = 1
    lam = rate * params.k / params.F_star
    ell_star = d - params.F_star / params.k
    t_lin = jnp.where(rate > 0, (ell - d) / jnp.where(rate > 0, rate, 1.0), jnp.inf)
    t_lin = jnp.maximum(t_lin, 0.0)
    lin_part = jnp.minimum(dt, t_lin)
    ell_a = ell - rate * lin_part  # = d if the compressed phase ended inside dt
    rest = dt - lin_part
    return ell_star + (ell_a - ell_star) * jnp.exp(-lam * rest)


def drift_anchors(particles, params: Params, dt):
    """Anchors after Δt of eq. (alpha) and its angular twin, with r, φ frozen.

    dr⁰/dt = α d0/F0 · k0 (r − r⁰) relaxes r⁰ toward r at rate α k0 d0/F0; the exact
    solution uses −expm1(−rate Δt), consistent in Δt and stable for any α.
    """
    fr = -jnp.expm1(-params.alpha * params.k0 / params.F0 * dt)
    fphi = -jnp.expm1(-params.beta * params.g0 / params.F0 * dt)
    return particles._replace(
        r0=particles.r0 + fr * (particles.r - particles.r0),
        phi0=particles.phi0 + fphi * (particles.phi - particles.phi0),
    )


def _bounded_exp(log_x):
    """exp for diagnostics only, clamped so that exp(...) * 0 can never be inf * 0."""
    cap = 0.5 * math.log(jnp.finfo(log_x.dtype).max)
    return jnp.exp(jnp.minimum(log_x, cap))


def _link_lengths(r, links: Links):
    dvec = r[links.j] - r[links.i]
    return jnp.sqrt(jnp.sum(dvec**2, axis=-1))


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


def _geometry(state: State, nbrs: NeighborList, params: Params, config: SimConfig, grid):
    """Witness list (reused while valid) and insertion candidates at current positions.

    The certified witness-list pairs are completed by :func:`voronoi_candidates`, which
    settles uncertified rows and pairs against all particles; if even that cannot resolve
    the step with a stale list, the list is rebuilt and the step recomputed.

    Returns:
        (nbrs, cand, bad, uncertain): the list, :class:`Candidates` (None without
        insertion), a capacity-problem flag and an unresolved-geometry flag.
    """
    r = state.particles.r
    n = r.shape[0]
    disp = jnp.max(jnp.abs(r - nbrs.reference))
    nbrs = jax.lax.cond(disp > config.skin, lambda: _build(r, config, grid), lambda: nbrs)
    if not config.mechanisms.insertion:
        return nbrs, None, nbrs.cell_overflow | nbrs.out_of_grid, jnp.array(False)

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
    return nbrs, Candidates(ij, ok), bad, vc.unresolved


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


def _leap_events(links: Links, particles, logs, cand, dt, key, mech: Mechanisms):
    """Leap mode: all events of a window of length Δt with rates frozen at its start.

    Link l (active) is removed, and candidate pair p inserted, iff E < R Δt with
    E ~ Exp(1) independent per slot/pair, i.e. with probability 1 − exp(−R Δt); the test
    is done in log space (log E < log R + log Δt), so Bell's exp(F/F0) never overflows.
    Removals and insertions act on disjoint sets (active links, unlinked pairs), so they
    cannot conflict. Inserted links take free slots in slot order; more insertions than
    free slots sets the overflow flag (the run stops; nothing is dropped).

    Returns:
        (links, n_removed, n_inserted, overflow, log_prob): ``log_prob`` is the
        log-probability of the window's decisions, Σ_slots [log p if fired else
        log(1 − p) = −Rτ] (see ``Counters.log_path``).
    """
    log_dt = jnp.log(dt)

    def log_prob(fired, log_rate):
        x = _bounded_exp(log_rate + log_dt)  # R τ; 0 for masked slots (log rate −inf)
        xs = jnp.where(fired, x, 1.0)  # keeps log(0) out of the unselected branch
        return jnp.sum(jnp.where(fired, jnp.log(-jnp.expm1(-xs)), -x))

    k_rem, k_ins = jax.random.split(key)
    zero = jnp.zeros((), jnp.int32)
    n_rem, n_ins, overflow = zero, zero, jnp.array(False)
    logp = jnp.zeros((), dt.dtype)
    idx = 0
    if mech.removal:
        log_rem = logs[idx]
        idx += 1
        e = jax.random.exponential(k_rem, log_rem.shape, log_rem.dtype)
        rem = links.active & (jnp.log(e) < log_rem + log_dt)
        logp = logp + log_prob(rem, log_rem)
        links = links._replace(active=links.active & ~rem)
        n_rem = jnp.sum(rem, dtype=jnp.int32)
    if mech.insertion:
        log_ins = logs[idx]
        e = jax.random.exponential(k_ins, log_ins.shape, log_ins.dtype)
        ins = jnp.log(e) < log_ins + log_dt
        logp = logp + log_prob(ins, log_ins)
        m = links.i.shape[0]
        free = ~links.active
        free_idx = jnp.nonzero(free, size=m, fill_value=m)[0]
        n_free = jnp.sum(free, dtype=jnp.int32)
        rank = jnp.cumsum(ins, dtype=jnp.int32) - 1
        fits = ins & (rank < n_free)
        overflow = jnp.any(ins & ~fits)
        slot = jnp.where(fits, free_idx[jnp.clip(rank, 0, m - 1)], m)
        a, b = cand.ij[:, 0], cand.ij[:, 1]
        dvec = particles.r[b] - particles.r[a]
        ang = jnp.arctan2(dvec[:, 1], dvec[:, 0])
        new = (
            a,
            b,
            jnp.sqrt(jnp.sum(dvec**2, axis=-1)),
            ang - particles.phi[a],
            ang + jnp.pi - particles.phi[b],
            jnp.ones(a.shape, bool),
        )
        links = Links(
            *(
                arr.at[slot].set(v.astype(arr.dtype), mode="drop")
                for arr, v in zip(links, new, strict=True)
            )
        )
        n_ins = jnp.sum(fits, dtype=jnp.int32)
    return links, n_rem, n_ins, overflow, logp


def _save(frames: Frames, k, carry: Carry, config: SimConfig, save) -> Frames:
    st = carry.state
    c = carry.counters
    row = Frames(
        t=st.t,
        r=st.particles.r,
        phi=st.particles.phi,
        link_i=st.links.i,
        link_j=st.links.j,
        active=st.links.active,
        tension=carry.tension,
        S=density_std(st.particles.r, config.box, config.s_bin),
        n_links=jnp.sum(st.links.active, dtype=jnp.int32),
        removals=c.removals,
        insertions=c.insertions,
        refreshes=c.refreshes,
        residual=carry.residual,
    )
    return jax.tree_util.tree_map(
        lambda buf, v: buf.at[k].set(jnp.where(save, v, buf[k])), frames, row
    )


def _empty_frames(n_frames: int, carry: Carry) -> Frames:
    st = carry.state
    n, m = st.particles.r.shape[0], st.links.i.shape[0]
    f = st.particles.r.dtype
    z = jnp.zeros
    return Frames(
        t=z((n_frames,), f),
        r=z((n_frames, n, 2), f),
        phi=z((n_frames, n), f),
        link_i=z((n_frames, m), jnp.int32),
        link_j=z((n_frames, m), jnp.int32),
        active=z((n_frames, m), bool),
        tension=z((n_frames, m), f),
        S=z((n_frames,), f),
        n_links=z((n_frames,), jnp.int32),
        removals=z((n_frames,), jnp.int32),
        insertions=z((n_frames,), jnp.int32),
        refreshes=z((n_frames,), jnp.int32),
        residual=z((n_frames,), f),
    )


# A particle may move this far (d0) during one solve before its soft-core pair list is
# rebuilt and the solve continued: pairs are listed out to d_core + 2 · margin.
_PAIR_MARGIN = 0.15


def repulsion_pairs(r, idx, cutoff, capacity: int):
    """Witness-list pairs closer than ``cutoff``, each unordered pair once, compacted.

    Args:
        r: (N, 2) positions, d0.
        idx: (N, K) witness list (padding N).
        cutoff: pair distance cutoff, d0.
        capacity: static number of pair slots P.

    Returns:
        (:class:`~jaxnodule._energy.Pairs` of shape (P,), overflow flag).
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
    cutoff = params.d_core + 2 * _PAIR_MARGIN

    def solve(particles):
        pairs, over = repulsion_pairs(particles.r, nbrs.idx, cutoff, cap)
        p2, info = equilibrate(
            particles, state.links, params, m, neighbors=pairs, solver=config.solver, active=active
        )
        moved = jnp.max(jnp.sum((p2.r - particles.r) ** 2, axis=-1))
        return p2, info, over, moved > _PAIR_MARGIN**2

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


def initial_carry(state: State, params: Params, config: SimConfig) -> Carry:
    """Equilibrate the initial state and set up counters (jittable)."""
    grid = make_grid(config)
    nbrs = _build(state.particles.r, config, grid) if grid else None
    particles, info, pair_bad = _equilibrate(state, params, config, nbrs)
    state = state._replace(particles=particles)
    x = pack(particles.r, particles.phi)
    zero = jnp.zeros((), jnp.int32)
    err = (
        jnp.where(info.converged, 0, ERR_EQUILIBRIUM) | jnp.where(pair_bad, ERR_GEOMETRY, 0)
    ).astype(jnp.int32)
    return Carry(
        state=state,
        nbrs=nbrs,
        tension=link_tension(x, state.links, params.k),
        residual=info.residual,
        counters=Counters(
            zero,
            zero,
            zero,
            zero + 1,
            info.evaluations.astype(jnp.int32),
            zero,
            jnp.zeros((), x.dtype),
            jnp.zeros((), x.dtype),
            jnp.zeros((), x.dtype),
        ),
        status=Status(err, state.t, info.residual),
    )


def run_frames(
    carry: Carry, params: Params, config: SimConfig, n_frames: int, frame0, n_valid=None
):
    """Advance until ``n_frames`` more frames are saved, the first being frame ``frame0``.

    Frame f is at t = f · save_every, computed from the integer index so that the frame
    times, and hence the trajectory, do not depend on how a run is split into chunks
    (bit-for-bit resumable).

    Args:
        carry: loop state (from :func:`initial_carry` or a previous call).
        params: physical parameters (leaves; no recompilation when they change).
        config: static settings.
        n_frames: static number of frames to produce.
        frame0: integer index of the first frame to save (its time ≥ carry.state.t).
        n_valid: dynamic number of frames to produce (≤ n_frames; default n_frames), so
            that a shorter last chunk reuses the same compiled loop.

    Returns:
        (carry, frames). If the run stopped early (``carry.status.error != 0``), frames
        after the stop are left zero; check :func:`check_status`.
    """
    mech = config.mechanisms
    grid = make_grid(config)
    frames = _empty_frames(n_frames, carry)
    save_every = config.save_every
    log_a = jnp.log(params.A)
    log_b = jnp.log(params.B)

    n_valid = n_frames if n_valid is None else n_valid

    def cond(c):
        carry, frames, k = c
        return (k < n_valid) & (carry.status.error == 0)

    def body(c):
        carry, frames, k = c
        st = carry.state
        r = st.particles.r
        t_frame = (frame0 + k).astype(r.dtype) * save_every
        # a frame due now (t == t_frame) is saved before any further step
        key, k_tau, k_evt, k_noise = jax.random.split(st.key, 4)

        need_geom = mech.insertion or mech.repulsion
        if need_geom:
            nbrs, cand, geom_bad, uncertain = _geometry(st, carry.nbrs, params, config, grid)
        else:
            nbrs, cand, geom_bad, uncertain = None, None, jnp.array(False), jnp.array(False)
        logs = []
        zero_rate = jnp.zeros((), r.dtype)
        r_rem, r_ins = zero_rate, zero_rate
        if mech.removal:
            ft = jnp.maximum(carry.tension, 0.0)
            logs.append(jnp.where(st.links.active, log_a + ft / params.F0, -jnp.inf))
            r_rem = _bounded_exp(jax.nn.logsumexp(logs[-1]))
        if mech.insertion:
            dij = jnp.sqrt(jnp.sum((r[cand.ij[:, 1]] - r[cand.ij[:, 0]]) ** 2, axis=-1))
            ok = cand.ok & (dij < params.d_max)
            frac = jnp.where(ok, dij / params.d_max, 0.0)
            logs.append(jnp.where(ok, log_b + jnp.log1p(-frac), -jnp.inf))
            r_ins = _bounded_exp(jax.nn.logsumexp(logs[-1]))
        leap = config.leap_tau > 0
        dt_limit = t_frame - st.t
        if config.dt_cap is not None:
            dt_limit = jnp.minimum(dt_limit, config.dt_cap)
        if leap:
            dt_limit = jnp.minimum(dt_limit, config.leap_tau)
            tau = dt_limit
        elif logs:
            all_log = jnp.concatenate(logs)
            log_total = jax.nn.logsumexp(all_log)
            e1 = jax.random.exponential(k_tau, dtype=r.dtype)
            tau = jnp.where(jnp.isfinite(log_total), e1 * jnp.exp(-log_total), jnp.inf)
            # the waiting time is a sample: its dependence on the parameters enters the
            # score (log_path), not the pathwise derivative
            tau = jax.lax.stop_gradient(tau)
        else:
            tau = jnp.asarray(jnp.inf, r.dtype)
        # Under vmap the body also runs for members that already stopped (their result is
        # discarded by the batched loop). Such a member takes a zero step with no event and
        # its equilibrium solve holds every particle (exits at once), instead of re-running
        # the failing step to max_iter and holding up the whole batch.
        alive = carry.status.error == 0
        event = (tau < dt_limit) & alive
        dt = jnp.where(event, tau, jnp.where(alive, dt_limit, 0.0))
        hits_frame = (~event) & (dt_limit >= t_frame - st.t)  # not cut by cap or leap

        # compensators: expected events of the step (exact mode: R Δt; leap mode: the
        # sum of the per-slot event probabilities 1 − exp(−R Δt))
        if leap:
            log_dt = jnp.log(dt)
            comp = [jnp.sum(-jnp.expm1(-_bounded_exp(lg + log_dt))) for lg in logs]
            comp_rem = comp.pop(0) if mech.removal else zero_rate
            comp_ins = comp.pop(0) if mech.insertion else zero_rate
        else:
            comp_rem, comp_ins = r_rem * dt, r_ins * dt

        # --- deterministic parts over dt, geometry frozen ---
        links = st.links
        particles = st.particles
        if mech.rest_length_adaptation or mech.noise:
            ell = links.ell
            if mech.rest_length_adaptation:
                ell = adapt_rest_lengths(ell, _link_lengths(r, links), params, dt)
            if mech.noise:
                xi = jax.random.normal(k_noise, ell.shape, ell.dtype)
                ell = ell + jnp.sqrt(params.D * dt) * xi
            ell = jnp.maximum(ell, params.ell_min)
            links = links._replace(ell=jnp.where(links.active, ell, links.ell))
        if mech.anchor_drift and mech.substrate:
            particles = drift_anchors(particles, params, dt)

        # --- the event ---
        removals, insertions = carry.counters.removals, carry.counters.insertions
        overflow = jnp.array(False)
        # exact mode: survival −R_total Δt here, plus log R of the chosen event below
        log_path = carry.counters.log_path - (0.0 if leap else (r_rem + r_ins) * dt)
        if logs and leap:
            links, n_rem, n_ins, overflow, log_window = _leap_events(
                links, particles, logs, cand, dt, k_evt, mech
            )
            log_path = log_path + log_window
            removals = removals + n_rem
            insertions = insertions + n_ins
            event = (n_rem + n_ins) > 0
        elif logs:
            all_log = jnp.concatenate(logs)
            g = jax.random.gumbel(k_evt, all_log.shape, all_log.dtype)
            choice = jnp.argmax(all_log + g)
            log_path = log_path + jnp.where(event, all_log[choice], 0.0)
            m_slots = links.i.shape[0]
            n_rem = m_slots if mech.removal else 0
            is_rem = event & (choice < n_rem)
            is_ins = event & (choice >= n_rem)
            if mech.removal:
                slot = jnp.minimum(choice, m_slots - 1)
                links = links._replace(
                    active=links.active.at[slot].set(links.active[slot] & ~is_rem)
                )
                removals = removals + is_rem.astype(jnp.int32)
            if mech.insertion:
                flat = jnp.clip(choice - n_rem, 0, cand.ij.shape[0] - 1)
                a, b = cand.ij[flat, 0], cand.ij[flat, 1]
                free_slot = jnp.argmin(links.active)
                has_free = ~links.active[free_slot]
                overflow = is_ins & ~has_free
                do = is_ins & has_free
                dvec = particles.r[b] - particles.r[a]
                ang = jnp.arctan2(dvec[1], dvec[0])
                new = (
                    a,
                    b,
                    jnp.sqrt(jnp.sum(dvec**2)),
                    ang - particles.phi[a],
                    ang + jnp.pi - particles.phi[b],
                    jnp.array(True),
                )

                def put(arr, v):
                    return arr.at[free_slot].set(jnp.where(do, v, arr[free_slot]))

                links = Links(*(put(arr, v) for arr, v in zip(links, new, strict=True)))
                insertions = insertions + do.astype(jnp.int32)

        st = st._replace(particles=particles, links=links, key=key)
        st = st._replace(t=jnp.where(hits_frame, t_frame, st.t + dt))
        particles, info, pair_bad = _equilibrate(st, params, config, nbrs, active=alive)
        st = st._replace(particles=particles)
        x = pack(particles.r, particles.phi)
        tension = link_tension(x, st.links, params.k)

        finite = (
            jnp.all(jnp.isfinite(x))
            & jnp.all(jnp.isfinite(tension))
            & jnp.all(jnp.isfinite(st.links.ell))
        )
        err = (
            jnp.where(overflow, ERR_LINK_CAPACITY, 0)
            | jnp.where(geom_bad | pair_bad, ERR_GEOMETRY, 0)
            | jnp.where(info.converged, 0, ERR_EQUILIBRIUM)
            | jnp.where(finite, 0, ERR_NONFINITE)
        ).astype(jnp.int32)
        c = carry.counters
        counters = Counters(
            removals=removals,
            insertions=insertions,
            refreshes=c.refreshes + (~event).astype(jnp.int32),
            solves=c.solves + 1,
            solver_evaluations=c.solver_evaluations + info.evaluations.astype(jnp.int32),
            geometry_uncertain=c.geometry_uncertain + uncertain.astype(jnp.int32),
            removal_rate_integral=c.removal_rate_integral + comp_rem,
            insertion_rate_integral=c.insertion_rate_integral + comp_ins,
            log_path=log_path,
        )
        st = st._replace(overflow=st.overflow | overflow)
        ok = err == 0
        new_carry = Carry(st, nbrs, tension, info.residual, counters, carry.status)
        # on failure keep the last good state, so that the report and any saved output
        # describe a valid configuration
        new_carry = jax.tree_util.tree_map(
            lambda a, b: jnp.where(ok, a, b), new_carry, carry
        )._replace(status=Status(err, st.t, info.residual))
        save = hits_frame & ok
        frames = _save(frames, k, new_carry, config, save)
        return new_carry, frames, k + save.astype(k.dtype)

    k0 = jnp.zeros((), jnp.int32)
    # a frame due exactly at the current time is saved without stepping
    t_first = jnp.asarray(frame0).astype(carry.state.t.dtype) * save_every
    due = jnp.abs(t_first - carry.state.t) <= 1e-12 * jnp.maximum(1.0, jnp.abs(t_first))
    frames = _save(frames, 0, carry, config, due)
    k0 = k0 + due.astype(jnp.int32)
    carry, frames, _ = jax.lax.while_loop(cond, body, (carry, frames, k0))
    return carry, frames


def check_status(carry: Carry) -> None:
    """Host side: raise :class:`SimulationError` if the loop stopped on a flag."""
    err = int(carry.status.error)
    if err == 0:
        return
    reasons = [text for bit, text in _ERROR_TEXT.items() if err & bit]
    raise SimulationError(
        f"simulation stopped at t = {float(carry.status.t_stop):.4g} (time units of 1/B): "
        + "; ".join(reasons)
    )


def n_frames_for(t_end: float, save_every: float) -> int:
    """Number of frames at 0, save_every, …, ≤ t_end (inclusive)."""
    return int(math.floor(t_end / save_every + 1e-9)) + 1
