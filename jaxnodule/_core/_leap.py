"""Leap mode: every event of a window of length τ, with rates frozen at its start."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._energy import Mechanisms
from ._rules import bounded_exp, new_link
from ._state import Links


def leap_events(links: Links, particles, logs, cand, dt, key, mech: Mechanisms):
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
        x = bounded_exp(log_rate + log_dt)  # R τ; 0 for masked slots (log rate −inf)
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
        new = (*new_link(particles, a, b), jnp.ones(a.shape, bool))
        links = Links(
            *(
                arr.at[slot].set(v.astype(arr.dtype), mode="drop")
                for arr, v in zip(links, new, strict=True)
            )
        )
        n_ins = jnp.sum(fits, dtype=jnp.int32)
    return links, n_rem, n_ins, overflow, logp
