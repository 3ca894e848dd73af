"""Mechanics as one energy function; forces and torques come from ``jax.grad``.

Each term is a plain function of the degrees of freedom and is composed by
:func:`energy_fn`, which only traces the terms a scene switches on (a switched-off term is
absent from the jaxpr, not multiplied by zero).

Degrees of freedom are packed as ``x`` of shape (N, 3): columns 0–1 are the position r_i
(d0), column 2 the angle φ_i (rad). The force on particle i is −∂E/∂r_i and the torque
−∂E/∂φ_i (units F0 and F0·d0).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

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
    dvec = r[j] - r[i]
    d2 = jnp.sum(dvec**2, axis=-1)
    ok = mask & (d2 > 1e-30)
    dvec = jnp.where(ok[:, None], dvec, jnp.array([1.0, 0.0], dvec.dtype))
    d = jnp.sqrt(jnp.sum(dvec**2, axis=-1))
    return dvec, d, ok


def hooke_energy(x: jax.Array, links: Links, k) -> jax.Array:
    """Σ_l k (|r_j − r_i| − ℓ_l)² / 2 over active links (eq. Hook); F0·d0."""
    r, _ = unpack(x)
    _, d, ok = _safe_separation(r, links.i, links.j, links.active)
    return 0.5 * k * jnp.sum(jnp.where(ok, (d - links.ell) ** 2, 0.0))


def bending_energy(x: jax.Array, links: Links, g) -> jax.Array:
    """Σ_l g [(1 − t_{i,l}·u_ij) + (1 − t_{j,l}·u_ji)] over active links; F0·d0.

    −∂/∂φ_i of g(1 − t_{i,l}·u_ij) is g (t_{i,l} × u_ij), the torque of eq. (Mbend). The
    same term depends on r_i and r_j through u_ij, which yields the shear forces that the
    torque balance of each link requires.
    """
    r, phi = unpack(x)
    dvec, d, ok = _safe_separation(r, links.i, links.j, links.active)
    u = dvec / d[:, None]
    ai = phi[links.i] + links.theta_i
    aj = phi[links.j] + links.theta_j
    cos_i = jnp.cos(ai) * u[:, 0] + jnp.sin(ai) * u[:, 1]
    cos_j = -(jnp.cos(aj) * u[:, 0] + jnp.sin(aj) * u[:, 1])
    return g * jnp.sum(jnp.where(ok, 2.0 - cos_i - cos_j, 0.0))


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
        n = r.shape[0]
        i, j = neighbors.i, neighbors.j
        valid = (i < n) & (j < n) & (i != j)
        _, d, ok = _safe_separation(r, jnp.where(valid, i, 0), jnp.where(valid, j, 0), valid)
        overlap = jnp.where(ok, jnp.maximum(d_core - d, 0.0), 0.0)
        return 0.5 * k_rep * jnp.sum(overlap**2)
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
        ``energy(x, particles, links, params, neighbors=None) -> scalar`` in F0·d0, where
        ``x`` is (N, 3), ``particles`` supplies anchors, ``links`` the link slots and
        ``neighbors`` an (N, K) neighbour list for the soft core (required when
        ``mechanisms.repulsion`` is on).
    """

    def energy(
        x: jax.Array,
        particles: Particles,
        links: Links,
        params: Params,
        neighbors: jax.Array | None = None,
    ) -> jax.Array:
        e = hooke_energy(x, links, params.k)
        if mechanisms.bending:
            e = e + bending_energy(x, links, params.g)
        if mechanisms.substrate:
            e = e + substrate_energy(x, particles, params.k0, params.g0)
        if mechanisms.repulsion:
            if neighbors is None:
                raise ValueError(
                    "mechanisms.repulsion is on but no neighbour list was given; pass "
                    "neighbors=... or switch repulsion off"
                )
            e = e + repulsion_energy(x, neighbors, params.k_rep, params.d_core)
        return e

    return energy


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
