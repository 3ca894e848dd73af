"""Mechanics as one energy function; forces and torques come from ``jax.grad``.

Each term is a plain function of the degrees of freedom and is composed by
:func:`energy_fn`, which only traces the terms a scene switches on (a switched-off term is
absent from the jaxpr, not multiplied by zero).

Degrees of freedom are packed as ``x`` of shape (N, 3): columns 0–1 are the position r_i
(d0), column 2 the angle φ_i (rad). The force on particle i is −∂E/∂r_i and the torque
−∂E/∂φ_i (units F0 and F0·d0).

``jax.grad`` differentiates the link and soft-core sums through closed-form rules
(:mod:`._gradients`): the same derivatives, compiled to far fewer and cheaper kernels.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._gradients import (
    closed_form_enabled,
    link_gradient,
    pair_gradient,
    separation,
    with_gradient,
)
from ._params import Params
from ._state import Links, Particles


class Mechanisms(NamedTuple):
    """Static on/off switches; hashable, so they can be ``static_argnums`` of ``jit``.

    Attributes:
        bending: bending torques and shear forces (eq. Mbend).
        substrate: substrate springs k0, g0 (the ``F_{i,0}``, ``M_{i,0}`` relations).
        anchor_drift: anchors drift toward the cell (eq. alpha and its angular twin).
        rest_length_adaptation: rest lengths relax toward tension F* (eq. link_adjust).
        noise: rest-length noise D (eq. noise).
        removal: Bell-rule link removal (eq. link_removal).
        insertion: link insertion between Voronoi neighbours (eq. link_insert).
        fixed_boundary: particles in the boundary band are held fixed.
        repulsion: soft-core volume exclusion between near particles (not in the printed
            rules; see :class:`jaxnodule.Params` ``d_core``).
    """

    bending: bool = True
    substrate: bool = True
    anchor_drift: bool = True
    rest_length_adaptation: bool = True
    noise: bool = True
    removal: bool = True
    insertion: bool = True
    fixed_boundary: bool = True
    repulsion: bool = True


def pack(r: jax.Array, phi: jax.Array) -> jax.Array:
    """(N, 2) positions and (N,) angles to (N, 3) degrees of freedom."""
    return jnp.concatenate([r, phi[:, None]], axis=1)


def unpack(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(N, 3) degrees of freedom to (positions (N, 2), angles (N,))."""
    return x[:, :2], x[:, 2]


def _safe_separation(r: jax.Array, i: jax.Array, j: jax.Array, mask: jax.Array):
    """Separation vectors, lengths and unit vectors with NaN-free gradients.

    Masked (inactive) entries and coincident particles get a dummy unit separation, so
    that neither the value nor the gradient of |r_j − r_i| is ever 0/0 (``safe_mask``
    pattern: substitute before the singular op, not after).
    """
    return _separation_local(r[i], r[j], mask)


# :func:`_safe_separation` on gathered end positions ri, rj (L, 2); defined next to the
# closed-form gradients, which must guard the same degenerate links in the same way
_separation_local = separation


def hooke_local(xi: jax.Array, xj: jax.Array, links: Links, k) -> jax.Array:
    """(M,) Hooke energy k (|r_j − r_i| − ℓ_l)²/2 of each slot from its ends' dofs (M, 3).

    The per-link form of :func:`hooke_energy`: each entry depends on its own row of
    ``xi`` and ``xj`` only, which is what the assembled Hessian
    (:mod:`jaxnodule._core._hessian`) relies on.
    """
    _, d, ok = _separation_local(xi[:, :2], xj[:, :2], links.active)
    return 0.5 * k * jnp.where(ok, (d - links.ell) ** 2, 0.0)


def hooke_energy(x: jax.Array, links: Links, k) -> jax.Array:
    """Σ_l k (|r_j − r_i| − ℓ_l)² / 2 over active links (eq. Hook); F0·d0."""
    return link_energy(x, links, k, None, bending=False)


def link_energy(
    x: jax.Array, links: Links, k, g, trig=None, hooke: bool = True, bending: bool = True
) -> jax.Array:
    """Hooke (unless ``hooke=False``) plus bending (unless ``bending=False``); F0·d0.

    The same sums as :func:`hooke_local` and :func:`bending_local`, arranged for speed:
    the particles' rows (x, y, φ, and cos φ, sin φ for bending) are computed once per
    particle and gathered for each end. The slots' directions ``trig`` (:func:`link_trig`)
    are computed by the caller once per solve. Inside :func:`energy_fn` its gradient is
    the closed form of :func:`jaxnodule.internal.link_gradient` (:mod:`._gradients` says
    why); differentiated on its own, it is plain autodiff.
    """
    cols = [x]
    if bending:
        cols += [jnp.cos(x[:, 2:3]), jnp.sin(x[:, 2:3])]
    z = jnp.concatenate(cols, axis=1)
    # Two gathers, not one by the concatenated ends: with a single consumer XLA:CPU fuses
    # cos φ and sin φ into the gather and evaluates them per link end, not per particle
    # (measured in the event loop: 71 µs for the energy at a solve's start and 28.5 µs per
    # Newton iteration, under the profiler). With two consumers the (N, 5) rows are
    # computed once. The autodiff transpose this layout was first chosen for now runs only
    # with the closed-form rules switched off (``plain_autodiff``): in the solver the
    # energy's derivative in x is the closed form of :mod:`._gradients`.
    zi, zj = z[links.i], z[links.j]
    dvec, d, ok = _separation_local(zi[:, :2], zj[:, :2], links.active)
    e = 0.5 * k * (d - links.ell) ** 2 if hooke else jnp.zeros_like(d)
    if bending:
        u = dvec / d[:, None]
        ci, si, cj, sj = link_trig(links) if trig is None else trig
        # t = (cos θ, sin θ) rotated by φ: (cos(φ + θ), sin(φ + θ))
        cos_i = (zi[:, 3] * ci - zi[:, 4] * si) * u[:, 0] + (zi[:, 4] * ci + zi[:, 3] * si) * u[
            :, 1
        ]
        cos_j = (zj[:, 3] * cj - zj[:, 4] * sj) * u[:, 0] + (zj[:, 4] * cj + zj[:, 3] * sj) * u[
            :, 1
        ]
        e = e + g * (2.0 - cos_i + cos_j)
    return jnp.sum(jnp.where(ok, e, 0.0))


def bending_local(xi: jax.Array, xj: jax.Array, links: Links, g) -> jax.Array:
    """(M,) bending energy g [(1 − t_{i,l}·u_ij) + (1 − t_{j,l}·u_ji)] of each slot.

    The per-link form of :func:`bending_energy` (see :func:`hooke_local`).
    """
    dvec, d, ok = _separation_local(xi[:, :2], xj[:, :2], links.active)
    u = dvec / d[:, None]
    ai = xi[:, 2] + links.theta_i
    aj = xj[:, 2] + links.theta_j
    cos_i = jnp.cos(ai) * u[:, 0] + jnp.sin(ai) * u[:, 1]
    cos_j = -(jnp.cos(aj) * u[:, 0] + jnp.sin(aj) * u[:, 1])
    return g * jnp.where(ok, 2.0 - cos_i - cos_j, 0.0)


def link_trig(links: Links) -> tuple[jax.Array, ...]:
    """(cos θ_i, sin θ_i, cos θ_j, sin θ_j), each (M,): the slots' preferred directions.

    Constant during an equilibrium solve; :func:`jaxnodule.equilibrate` computes them once
    and passes them to the energy (``link_trig=``), because float64 sin and cos dominate
    the bending term's cost (measured: a bending gradient costs 148 µs with them and 34 µs
    without, N = 400, 950 links, XLA:CPU).
    """
    return (
        jnp.cos(links.theta_i),
        jnp.sin(links.theta_i),
        jnp.cos(links.theta_j),
        jnp.sin(links.theta_j),
    )


def bending_energy(x: jax.Array, links: Links, g, trig=None) -> jax.Array:
    """Σ_l g [(1 − t_{i,l}·u_ij) + (1 − t_{j,l}·u_ji)] over active links; F0·d0.

    −∂/∂φ_i of g(1 − t_{i,l}·u_ij) is g (t_{i,l} × u_ij), the torque of eq. (Mbend). The
    same term depends on r_i and r_j through u_ij, which yields the shear forces that the
    torque balance of each link requires.

    Args:
        trig: optional :func:`link_trig` of ``links`` (computed here if not given).
    """
    return link_energy(x, links, None, g, trig, hooke=False)


def substrate_energy(x: jax.Array, particles: Particles, k0, g0) -> jax.Array:
    """Σ_i k0 |r_i − r⁰_i|²/2 + g0 (φ_i − φ⁰_i)²/2; F0·d0."""
    r, phi = unpack(x)
    return 0.5 * k0 * jnp.sum((r - particles.r0) ** 2) + 0.5 * g0 * jnp.sum(
        (phi - particles.phi0) ** 2
    )


class Pairs(NamedTuple):
    """Sparse soft-core pairs, each unordered pair once: (P,) int arrays, padding = N."""

    i: jax.Array
    j: jax.Array


def pair_ends(pairs: Pairs, n: int):
    """(i, j, valid) of a :class:`Pairs` list, padding entries pointed at particle 0."""
    valid = (pairs.i < n) & (pairs.j < n) & (pairs.i != pairs.j)
    return jnp.where(valid, pairs.i, 0), jnp.where(valid, pairs.j, 0), valid


def repulsion_local(ri: jax.Array, rj: jax.Array, valid: jax.Array, k_rep, d_core):
    """(P,) soft-core energy k_rep (d_core − d)²/2 of each pair from its ends (P, 2)."""
    _, d, ok = _separation_local(ri, rj, valid)
    overlap = jnp.where(ok, jnp.maximum(d_core - d, 0.0), 0.0)
    return 0.5 * k_rep * overlap**2


def repulsion_energy(x: jax.Array, neighbors, k_rep, d_core) -> jax.Array:
    """Soft-core volume exclusion Σ_{pairs, d < d_core} k_rep (d_core − d)²/2; F0·d0.

    Args:
        x: (N, 3) degrees of freedom.
        neighbors: either (N, K) int neighbour indices, padded with N (out of range),
            where each pair appears in both rows (hence a factor 1/2), or :class:`Pairs`
            listing each pair once (the compact form the simulation uses: a few pairs per
            particle instead of K = 24 witnesses).
        k_rep: soft-core stiffness, F0/d0.
        d_core: core diameter, d0.
    """
    r, _ = unpack(x)
    if isinstance(neighbors, Pairs):
        i, j, valid = pair_ends(neighbors, r.shape[0])
        return jnp.sum(repulsion_local(r[i], r[j], valid, k_rep, d_core))
    n, kk = neighbors.shape
    i = jnp.repeat(jnp.arange(n), kk)
    j = neighbors.reshape(-1)
    valid = (j < n) & (j != i)
    j = jnp.where(valid, j, 0)
    _, d, ok = _safe_separation(r, i, j, valid)
    overlap = jnp.where(ok, jnp.maximum(d_core - d, 0.0), 0.0)
    return 0.25 * k_rep * jnp.sum(overlap**2)


def energy_fn(mechanisms: Mechanisms = Mechanisms()):
    """Compose the system energy for the given (static) mechanisms.

    Returns:
        ``energy(x, particles, links, params, neighbors=None, trig=None) -> scalar`` in
        F0·d0, where ``x`` is (N, 3), ``particles`` supplies anchors, ``links`` the link
        slots, ``neighbors`` an (N, K) neighbour list or :class:`Pairs` for the soft core
        (required when ``mechanisms.repulsion`` is on) and ``trig`` optionally the slots'
        :func:`link_trig` (a cache; the value does not depend on it).
    """

    def energy(
        x: jax.Array,
        particles: Particles,
        links: Links,
        params: Params,
        neighbors: jax.Array | None = None,
        trig=None,
    ) -> jax.Array:
        closed = closed_form_enabled()  # read at trace time (:mod:`._gradients`)
        if mechanisms.bending:
            e = (_LINKS if closed else _links)(x, links, params.k, params.g, trig)
        else:
            e = (_HOOKE if closed else _hooke)(x, links, params.k)
        if mechanisms.substrate:
            e = e + substrate_energy(x, particles, params.k0, params.g0)
        if mechanisms.repulsion:
            if neighbors is None:
                raise ValueError(
                    "mechanisms.repulsion is on but no neighbour list was given; pass "
                    "neighbors=... or switch repulsion off"
                )
            if closed and isinstance(neighbors, Pairs):
                e = e + _PAIRS(x, neighbors, params.k_rep, params.d_core)
            else:
                e = e + repulsion_energy(x, neighbors, params.k_rep, params.d_core)
        return e

    return energy


def _links(x, links, k, g, trig):
    return link_energy(x, links, k, g, trig)


def _hooke(x, links, k):
    return link_energy(x, links, k, None, bending=False)


def _pair_grad(x, pairs, k_rep, d_core):
    i, j, valid = pair_ends(pairs, x.shape[0])
    return pair_gradient(x, i, j, valid, k_rep, d_core)


# The same energies with their closed-form gradients (:mod:`._gradients`, which says why)
_LINKS = with_gradient(_links, link_gradient)
_HOOKE = with_gradient(
    _hooke, lambda x, links, k: link_gradient(x, links, k, None, None, bending=False)
)
_PAIRS = with_gradient(
    lambda x, pairs, k_rep, d_core: repulsion_energy(x, pairs, k_rep, d_core), _pair_grad
)


def link_tension(x: jax.Array, links: Links, k) -> jax.Array:
    """(M,) Hooke force F∥_l = k(|r_j − r_i| − ℓ_l) (eq. Hook), 0 in free slots; F0.

    Positive is tensile; the tensile part F^t of eq. (fl) is ``max(F∥, 0)``.
    """
    r, _ = unpack(x)
    _, d, ok = _safe_separation(r, links.i, links.j, links.active)
    return jnp.where(ok, k * (d - links.ell), 0.0)


def forces_and_torques(energy, x, *args, **kwargs) -> tuple[jax.Array, jax.Array]:
    """Forces (N, 2) in F0 and torques (N,) in F0·d0 as −∇E."""
    grad = -jax.grad(energy)(x, *args, **kwargs)
    return grad[:, :2], grad[:, 2]
