"""Simulation state: one immutable pytree of padded arrays.

Particles are dense arrays of length N. Links live in M fixed slots with an ``active``
mask: removal frees a slot, insertion reuses a free one, and running out of slots raises
the ``overflow`` flag instead of dropping the event. Shapes (N, M) are the only static
information; everything else is a leaf.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Particles(NamedTuple):
    """Cell centres and their substrate anchors.

    Attributes:
        r: (N, 2) positions, d0.
        phi: (N,) orientation angles, rad.
        r0: (N, 2) substrate anchor positions r⁰_i, d0.
        phi0: (N,) substrate anchor angles φ⁰_i, rad.
        fixed: (N,) bool, particles held in position and angle (boundary band).
    """

    r: jax.Array
    phi: jax.Array
    r0: jax.Array
    phi0: jax.Array
    fixed: jax.Array


class Links(NamedTuple):
    """Link slots of fixed capacity M.

    The preferred direction t_{i,l} of link l at its end i is stored as the angle
    ``theta_i`` relative to the particle angle φ_i, so t co-rotates with the particle:
    t_{i,l} = (cos(φ_i + θ_i), sin(φ_i + θ_i)).

    Attributes:
        i: (M,) int32 first endpoint (0 in free slots).
        j: (M,) int32 second endpoint (0 in free slots).
        ell: (M,) rest length ℓ_l, d0 (eq. Hook).
        theta_i: (M,) preferred direction at i relative to φ_i, rad.
        theta_j: (M,) preferred direction at j relative to φ_j, rad.
        active: (M,) bool slot in use.
    """

    i: jax.Array
    j: jax.Array
    ell: jax.Array
    theta_i: jax.Array
    theta_j: jax.Array
    active: jax.Array


class State(NamedTuple):
    """Full model state.

    Attributes:
        particles: :class:`Particles`.
        links: :class:`Links`.
        t: scalar time, in units of 1/B.
        key: PRNG key for the stochastic rules.
        overflow: scalar bool, set when an insertion found no free link slot; the run
            stops and the host raises an error naming the capacity.
    """

    particles: Particles
    links: Links
    t: jax.Array
    key: jax.Array
    overflow: jax.Array

    @property
    def n_particles(self) -> int:
        return self.particles.r.shape[0]

    @property
    def capacity(self) -> int:
        return self.links.i.shape[0]


def default_capacity(n_particles: int) -> int:
    """Link-slot capacity for N particles.

    A planar Delaunay graph on N points has at most 3N − 6 edges, and links are a subset of
    (current or past) Delaunay edges closer than d_max, so 3N − 6 slots suffice unless links
    outlive their Delaunay edge by a lot; a margin of 10 % plus 16 covers that.
    """
    return int(max(3 * n_particles - 6, 1) * 1.1) + 16


def empty_links(capacity: int, dtype=None) -> Links:
    """M empty link slots."""
    dtype = dtype or jnp.zeros(()).dtype
    zi = jnp.zeros((capacity,), jnp.int32)
    zf = jnp.zeros((capacity,), dtype)
    return Links(zi, zi, zf, zf, zf, jnp.zeros((capacity,), bool))


def make_links(r: jax.Array, phi: jax.Array, i, j, capacity: int) -> tuple[Links, bool]:
    """Stress-free links between pairs (i, j): ℓ = |r_j − r_i| and t along r_j − r_i.

    Args:
        r: (N, 2) positions.
        phi: (N,) angles.
        i, j: (P,) endpoint indices of the links to create.
        capacity: number of slots M (≥ P, else the overflow flag is returned True).

    Returns:
        (links, overflow).
    """
    i = jnp.asarray(i, jnp.int32)
    j = jnp.asarray(j, jnp.int32)
    p = i.shape[0]
    overflow = p > capacity
    i, j = i[:capacity], j[:capacity]
    dvec = r[j] - r[i]
    ell = jnp.linalg.norm(dvec, axis=-1)
    ang = jnp.arctan2(dvec[:, 1], dvec[:, 0])
    pad = capacity - i.shape[0]
    links = Links(
        i=jnp.pad(i, (0, pad)),
        j=jnp.pad(j, (0, pad)),
        ell=jnp.pad(ell, (0, pad)),
        theta_i=jnp.pad(ang - phi[i], (0, pad)),
        theta_j=jnp.pad(ang + jnp.pi - phi[j], (0, pad)),
        active=jnp.pad(jnp.ones(i.shape[0], bool), (0, pad)),
    )
    return links, bool(overflow)
