"""The event loop: Gillespie events, deterministic drift, mechanical equilibrium.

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

import jax
import jax.numpy as jnp

from .._geometry import NEEDS_REBUILD
from ._carry import (
    Carry,
    Counters,
    Status,
    empty_frames,
    error_bits,
    save_frame,
)
from ._config import SimConfig
from ._energy import link_tension, pack
from ._factor import ensure_factor
from ._gradients import squared_length
from ._leap import leap_events
from ._params import Params
from ._rules import (
    adapt_rest_lengths,
    bounded_exp,
    choose_event,
    drift_anchors,
    log_insertion_rates,
    log_removal_rates,
    log_total_rate,
    new_link,
    rest_length_noise,
    waiting_time,
)
from ._state import Links, State
from ._step_geometry import (
    _build,
    host_rebuild,
    initial_triangulation,
    make_grid,
    step_geometry,
)
from ._step_solve import _equilibrate, empty_factor


def _link_lengths(r, links: Links):
    dvec = r[links.j] - r[links.i]
    return jnp.sqrt(squared_length(dvec))


def initial_carry(state: State, params: Params, config: SimConfig) -> Carry:
    """Equilibrate the initial state and set up counters (jittable)."""
    grid = make_grid(config)
    nbrs = _build(state.particles.r, config, grid) if grid else None
    particles, info, pair_bad, factor = _equilibrate(
        state, params, config, nbrs, factor=empty_factor(state, config)
    )
    state = state._replace(particles=particles)
    tri = initial_triangulation(particles.r, config)
    x = pack(particles.r, particles.phi)
    zero = jnp.zeros((), jnp.int32)
    err = error_bits(
        overflow=False, geometry=False, pairs=pair_bad, converged=info.converged, finite=True
    )
    return Carry(
        state=state,
        nbrs=nbrs,
        tri=tri,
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
        factor=factor,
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
    k_sub = config.leap_substeps
    if isinstance(k_sub, bool) or not isinstance(k_sub, int) or k_sub < 1:
        raise ValueError(
            f"SimConfig(leap_substeps={k_sub!r}) must be an integer >= 1 (1 = one solve per "
            "leap window; 2 is the measured choice at leap_tau = 0.5)"
        )
    grid = make_grid(config)
    frames = empty_frames(n_frames, carry)
    save_every = config.save_every
    n_valid = n_frames if n_valid is None else n_valid

    def cond(c):
        carry, frames, k = c
        go = (k < n_valid) & (carry.status.error == 0)
        if host_rebuild(config):  # a requested rebuild ends the call (see rebuild_on_host)
            go = go & ((carry.tri.status & NEEDS_REBUILD) == 0)
        return go

    def body(c):
        carry, frames, k = c
        st = carry.state
        r = st.particles.r
        t_frame = (frame0 + k).astype(r.dtype) * save_every
        # a frame due now (t == t_frame) is saved before any further step
        key, k_tau, k_evt, k_noise = jax.random.split(st.key, 4)

        need_geom = mech.insertion or mech.repulsion
        if need_geom:
            nbrs, tri, cand, geom_bad, uncertain = step_geometry(
                st, carry.nbrs, carry.tri, params, config, grid
            )
        else:
            nbrs, tri, cand = None, None, None
            geom_bad, uncertain = jnp.array(False), jnp.array(False)

        def advance(st=st, frames=frames):  # (both rebound below)
            logs = []
            zero_rate = jnp.zeros((), r.dtype)
            r_rem, r_ins = zero_rate, zero_rate
            if mech.removal:
                logs.append(log_removal_rates(carry.tension, st.links.active, params))
                r_rem = bounded_exp(log_total_rate(logs[-1]))
            if mech.insertion:
                dij = jnp.sqrt(squared_length(r[cand.ij[:, 1]] - r[cand.ij[:, 0]]))
                logs.append(log_insertion_rates(dij, cand.ok, params))
                r_ins = bounded_exp(log_total_rate(logs[-1]))
            leap = config.leap_tau > 0
            dt_limit = t_frame - st.t
            if config.dt_cap is not None:
                dt_limit = jnp.minimum(dt_limit, config.dt_cap)
            if leap:
                dt_limit = jnp.minimum(dt_limit, config.leap_tau)
                tau = dt_limit
            elif logs:
                tau = waiting_time(jnp.concatenate(logs), k_tau)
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
                comp = [jnp.sum(-jnp.expm1(-bounded_exp(lg + log_dt))) for lg in logs]
                comp_rem = comp.pop(0) if mech.removal else zero_rate
                comp_ins = comp.pop(0) if mech.insertion else zero_rate
            else:
                comp_rem, comp_ins = r_rem * dt, r_ins * dt

            # --- deterministic parts over dt, geometry frozen ---
            # In leap mode with leap_substeps = K > 1 they are integrated in K sub-steps of
            # dt / K, each followed by an equilibrium solve, and the window's events are
            # applied at its midpoint (after sub-step max(1, K // 2)), the symmetric placement
            # (measured in docs/speed_accuracy.md); the rates stay frozen at the window start.
            n_sub = config.leap_substeps if leap else 1
            n_pre = max(1, n_sub // 2)
            h = dt / n_sub

            def deterministic(links, particles, key):
                r = particles.r
                if mech.rest_length_adaptation or mech.noise:
                    ell = links.ell
                    if mech.rest_length_adaptation:
                        ell = adapt_rest_lengths(ell, _link_lengths(r, links), params, h)
                    if mech.noise:
                        ell = rest_length_noise(ell, params, h, key)
                    ell = jnp.maximum(ell, params.ell_min)
                    links = links._replace(ell=jnp.where(links.active, ell, links.ell))
                if mech.anchor_drift and mech.substrate:
                    particles = drift_anchors(particles, params, h)
                return links, particles

            links, particles = deterministic(st.links, st.particles, k_noise)
            factor = carry.factor
            sub_evals = jnp.zeros((), jnp.int32)
            sub_ok = jnp.array(True)
            sub_bad = jnp.array(False)
            if n_pre > 1:  # sub-steps before the events: solve, then adapt over the next h

                def pre_event(s, c):
                    links, particles, bad, evals, ok, factor = c
                    p2, info, b2, factor = _equilibrate(
                        st._replace(links=links, particles=particles),
                        params,
                        config,
                        nbrs,
                        active=alive,
                        factor=factor,
                    )
                    links, p2 = deterministic(links, p2, jax.random.fold_in(k_noise, s))
                    evals = evals + info.evaluations.astype(jnp.int32)
                    return links, p2, bad | b2, evals, ok & info.converged, factor

                links, particles, sub_bad, sub_evals, sub_ok, factor = jax.lax.fori_loop(
                    1, n_pre, pre_event, (links, particles, sub_bad, sub_evals, sub_ok, factor)
                )

            # --- the event ---
            removals, insertions = carry.counters.removals, carry.counters.insertions
            overflow = jnp.array(False)
            # exact mode: survival −R_total Δt here, plus log R of the chosen event below
            log_path = carry.counters.log_path - (0.0 if leap else (r_rem + r_ins) * dt)
            if logs and leap:
                links, n_rem, n_ins, overflow, log_window = leap_events(
                    links, particles, logs, cand, dt, k_evt, mech
                )
                log_path = log_path + log_window
                removals = removals + n_rem
                insertions = insertions + n_ins
                event = (n_rem + n_ins) > 0
            elif logs:
                all_log = jnp.concatenate(logs)
                choice = choose_event(all_log, k_evt)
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
                    new = (*new_link(particles, a, b), jnp.array(True))

                    def put(arr, v):
                        return arr.at[free_slot].set(jnp.where(do, v, arr[free_slot]))

                    links = Links(*(put(arr, v) for arr, v in zip(links, new, strict=True)))
                    insertions = insertions + do.astype(jnp.int32)

            st = st._replace(particles=particles, links=links, key=key)
            st = st._replace(t=jnp.where(hits_frame, t_frame, st.t + dt))
            particles, info, pair_bad, factor = _equilibrate(
                st, params, config, nbrs, active=alive, factor=factor
            )
            st = st._replace(particles=particles)
            main_evals, main_ok = info.evaluations, info.converged
            if n_sub > n_pre:  # sub-steps after the events: adapt over h, then solve

                def post_event(s, c):
                    st, info, bad, evals, ok, factor = c
                    links, p = deterministic(st.links, st.particles, jax.random.fold_in(k_noise, s))
                    st = st._replace(links=links, particles=p)
                    p, info, b2, factor = _equilibrate(
                        st, params, config, nbrs, active=alive, factor=factor
                    )
                    evals = evals + info.evaluations.astype(jnp.int32)
                    ok = ok & info.converged
                    return st._replace(particles=p), info, bad | b2, evals, ok, factor

                st, info, sub_bad, sub_evals, sub_ok, factor = jax.lax.fori_loop(
                    n_pre, n_sub, post_event, (st, info, sub_bad, sub_evals, sub_ok, factor)
                )
                particles = st.particles
            if n_sub > 1:
                pair_bad = pair_bad | sub_bad
                # info is the last sub-step's (its residual is the final state's); the counts
                # and the convergence flag cover every solve of the window
                info = info._replace(evaluations=main_evals + sub_evals, converged=main_ok & sub_ok)
            x = pack(particles.r, particles.phi)
            tension = link_tension(x, st.links, params.k)

            finite = (
                jnp.all(jnp.isfinite(x))
                & jnp.all(jnp.isfinite(tension))
                & jnp.all(jnp.isfinite(st.links.ell))
            )
            err = error_bits(
                overflow=overflow,
                geometry=geom_bad,
                pairs=pair_bad,
                converged=info.converged,
                finite=finite,
            )
            c = carry.counters
            counters = Counters(
                removals=removals,
                insertions=insertions,
                refreshes=c.refreshes + (~event).astype(jnp.int32),
                solves=c.solves + n_sub,
                solver_evaluations=c.solver_evaluations + info.evaluations.astype(jnp.int32),
                geometry_uncertain=c.geometry_uncertain + uncertain.astype(jnp.int32),
                removal_rate_integral=c.removal_rate_integral + comp_rem,
                insertion_rate_integral=c.insertion_rate_integral + comp_ins,
                log_path=log_path,
            )
            st = st._replace(overflow=st.overflow | overflow)
            ok = err == 0
            new_carry = Carry(st, nbrs, tri, tension, info.residual, counters, carry.status)
            # on failure keep the last good state, so that the report and any saved output
            # describe a valid configuration; the preconditioner is kept either way (it is
            # valid for both, and selecting its ~1 MB of COO every step would cost ~0.1 ms)
            new_carry = jax.tree_util.tree_map(
                lambda a, b: jnp.where(ok, a, b), new_carry, carry._replace(factor=None)
            )._replace(status=Status(err, st.t, info.residual), factor=factor)
            save = hits_frame & ok
            frames = save_frame(frames, k, new_carry, config, save)
            return new_carry, frames, k + save.astype(k.dtype)

        if host_rebuild(config):
            # the repair could not certify the triangulation: stop before this step (the
            # carry, its key included, is unchanged) and let the driver rebuild it at
            # these positions; the step is then taken as the in-loop rebuild would take it
            wants = (tri.status & NEEDS_REBUILD) != 0
            return jax.lax.cond(wants, lambda: (carry._replace(tri=tri), frames, k), advance)
        return advance()

    # the host may have lost the preconditioner's LU (a run resumed in a new process):
    # rebuild it from the matrix the carry holds, so that the trajectory is unchanged
    carry = carry._replace(factor=ensure_factor(carry.factor))
    k0 = jnp.zeros((), jnp.int32)
    # a frame due exactly at the current time is saved without stepping
    t_first = jnp.asarray(frame0).astype(carry.state.t.dtype) * save_every
    due = jnp.abs(t_first - carry.state.t) <= 1e-12 * jnp.maximum(1.0, jnp.abs(t_first))
    frames = save_frame(frames, 0, carry, config, due)
    k0 = k0 + due.astype(jnp.int32)
    carry, frames, _ = jax.lax.while_loop(cond, body, (carry, frames, k0))
    return carry, frames
