"""The paper's rule set, one named kernel per equation (all jittable, no Python per event).

Each function is one rule of the model section of ``../shared/seed/paper.tex`` (labels as
in ``docs/model.md``); the event loop (:mod:`._loop`) only composes them:

* :func:`log_removal_rates` — Bell rule, eqs. (link_removal), (fl): R = A exp(F^t/F0).
* :func:`log_insertion_rates` — eq. (link_insert): R = B (1 − d/d_max) between unlinked
  Voronoi neighbours closer than d_max.
* :func:`waiting_time` and :func:`choose_event` — Gillespie timing and exact categorical
  choice (Gumbel-max), both on log rates.
* :func:`adapt_rest_lengths` — eq. (link_adjust): dℓ/dt = C d0 (F^t − F*)/F*.
* :func:`rest_length_noise` — eq. (noise): ℓ += √(D Δt) ξ.
* :func:`drift_anchors` — eq. (alpha) and its angular twin (β).
* :func:`new_link` — the rest length and anchoring angles of an inserted link.

Rates are kept in log space throughout: ``exp`` is never taken of a rate (only the
diagnostic :func:`bounded_exp`), so huge tensions cannot overflow.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ._gradients import squared_length
from ._params import Params


def log_removal_rates(tension, active, params: Params):
    """Log Bell removal rates, eqs. (link_removal), (fl): log A + max(F^t, 0)/F0.

    Args:
        tension: (M,) Hooke force F∥ per slot, F0.
        active: (M,) active slots; free slots get −inf (rate 0).
        params: uses A, F0.

    Returns:
        (M,) log rates, units of log(B).
    """
    ft = jnp.maximum(tension, 0.0)
    return jnp.where(active, jnp.log(params.A) + ft / params.F0, -jnp.inf)


def log_insertion_rates(d, ok, params: Params):
    """Log insertion rates, eq. (link_insert): log B + log(1 − d/d_max) for d < d_max.

    Args:
        d: (P,) candidate pair distances, d0.
        ok: (P,) candidate is an unlinked Voronoi pair (see ``Candidates``).
        params: uses B, d_max.

    Returns:
        (P,) log rates; −inf where not a candidate or d ≥ d_max.
    """
    ok = ok & (d < params.d_max)
    frac = jnp.where(ok, d / params.d_max, 0.0)
    return jnp.where(ok, jnp.log(params.B) + jnp.log1p(-frac), -jnp.inf)


def log_total_rate(log_rates):
    """log Σ_i R_i from log rates (−inf for impossible events), with a finite tangent.

    ``jax.nn.logsumexp`` of an all −inf vector is −inf, but its forward-mode tangent is
    NaN (exp(−inf − (−inf))). That case is common: a compact patch whose Voronoi pairs are
    all linked has no insertion candidate. The exact-mode score ∂log P/∂θ contains
    −R_total Δt, so the NaN reached every seed's gradient. Here an all −inf vector gives
    −inf with a zero tangent.

    Args:
        log_rates: (K,) log rates, −inf where the event is impossible.

    Returns:
        () log of the total rate; −inf (tangent 0) when no event is possible.
    """
    possible = jnp.any(log_rates > -jnp.inf)
    safe = jnp.where(possible, log_rates, 0.0)
    return jnp.where(possible, jax.nn.logsumexp(safe), -jnp.inf)


def waiting_time(log_rates, key):
    """Gillespie waiting time τ = E/R, E ~ Exp(1), log R = logsumexp(log rates).

    ``inf`` when no event is possible. The waiting time is a sample: its dependence on the
    parameters enters the score (``Counters.log_path``), not the pathwise derivative, so
    it is wrapped in ``stop_gradient``.
    """
    log_total = log_total_rate(log_rates)
    e1 = jax.random.exponential(key, dtype=log_rates.dtype)
    tau = jnp.where(jnp.isfinite(log_total), e1 * jnp.exp(-log_total), jnp.inf)
    return jax.lax.stop_gradient(tau)


def choose_event(log_rates, key):
    """Index of the next event, drawn with probability R_i/R by Gumbel-max (exact)."""
    g = jax.random.gumbel(key, log_rates.shape, log_rates.dtype)
    return jnp.argmax(log_rates + g)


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


def rest_length_noise(ell, params: Params, dt, key):
    """Eq. (noise): ℓ + √(D Δt) ξ with ξ ~ N(0, 1) per link (the Wiener increment)."""
    xi = jax.random.normal(key, ell.shape, ell.dtype)
    return ell + jnp.sqrt(params.D * dt) * xi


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


def new_link(particles, a, b):
    """Fields of links inserted between a and b: the current distance as rest length.

    The anchoring angles are the link direction relative to each particle's orientation,
    so a new link starts at zero tension and zero torque (the paper's insertion rule).
    Works for scalar or (P,) index arrays.

    Returns:
        (i, j, ell, theta_i, theta_j) in :class:`~jaxnodule.Links` field order (without
        ``active``).
    """
    dvec = particles.r[b] - particles.r[a]
    ang = jnp.arctan2(dvec[..., 1], dvec[..., 0])
    return (
        a,
        b,
        jnp.sqrt(squared_length(dvec)),
        ang - particles.phi[a],
        ang + jnp.pi - particles.phi[b],
    )


def bounded_exp(log_x):
    """exp for diagnostics only, clamped so that exp(...) * 0 can never be inf * 0."""
    cap = 0.5 * math.log(jnp.finfo(log_x.dtype).max)
    return jnp.exp(jnp.minimum(log_x, cap))
