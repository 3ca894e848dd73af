"""The energy's Hessian assembled from per-link and per-pair blocks.

Every term of :func:`jaxnodule.energy_fn` couples at most two particles: a link slot l
couples the dofs (x_i, y_i, φ_i, x_j, y_j, φ_j) of its ends (Hooke and bending), a
soft-core pair the positions of its two particles, and the substrate acts on one particle
at a time with the constant diagonal (k0, k0, g0). So the Hessian is a sum of small
blocks:

    H = Σ_l P_lᵀ B_l P_l + Σ_p Q_pᵀ C_p Q_p + diag(k0, k0, g0),

with B_l (6, 6) and C_p (4, 4). The blocks are the Hessians of the *same* per-link and
per-pair energies that the energy function sums (:func:`jaxnodule._core._energy.hooke_local`
and friends), taken by forward-over-reverse products in "colour" directions: because
each term depends only on its own row of the gathered end dofs, one product with the
one-hot direction c (the same column c in every row) yields column c of every block at
once. Six products give all link blocks, four all pair blocks.

A product H v then costs two gathers, one batched 6 x 6 product and two scatter-adds:
57 µs inside a loop on the 16 h layer (N = 400, 950 links) against ~90 µs for an autodiff
product through the whole energy, while the assembly costs ~0.7 ms. The equilibrium solve
(:class:`NewtonCG` with ``hessian="assembled"``) assembles once per Newton step and runs
its conjugate gradients on these products; measured a wash against autodiff products
(``benchmarks/profile_exact_step.py``), so it is an option, not the default. The blocks
are the input a sparse factorisation reused over many events would need.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._energy import Mechanisms, Pairs, bending_local, hooke_local, pair_ends, repulsion_local
from ._params import Params
from ._state import Links, Particles


class HessianBlocks(NamedTuple):
    """The energy's Hessian as blocks (see the module docstring).

    Attributes:
        li, lj: (M,) link ends.
        link: (M, 6, 6) block of slot l in the dofs (x_i, y_i, φ_i, x_j, y_j, φ_j); zero
            for inactive slots.
        pi, pj: (P,) soft-core pair ends (padding pointed at 0), or None.
        pair: (P, 4, 4) block in (x_i, y_i, x_j, y_j), zero for padding, or None.
        diag: (N, 3) constant diagonal part (the substrate), or None.
    """

    li: jax.Array
    lj: jax.Array
    link: jax.Array
    pi: jax.Array | None
    pj: jax.Array | None
    pair: jax.Array | None
    diag: jax.Array | None


def _colour_hessian(fun, z: jax.Array) -> jax.Array:
    """(L, D, D) blocks of Σ_l f_l(z_l) for z (L, D), each f_l reading row l only."""
    grad = jax.grad(lambda z: jnp.sum(fun(z)))
    _, hvp = jax.linearize(grad, z)
    d = z.shape[1]
    eye = jnp.eye(d, dtype=z.dtype)
    cols = jax.vmap(lambda e: hvp(jnp.broadcast_to(e, z.shape)))(eye)  # (D, L, D)
    return jnp.transpose(cols, (1, 2, 0))  # block[l, a, c] = ∂²/∂z_a ∂z_c


def hessian_blocks(mechanisms: Mechanisms = Mechanisms()):
    """Block assembly of the Hessian of ``energy_fn(mechanisms)``.

    Returns:
        ``blocks(x, particles, links, params, neighbors=None) -> HessianBlocks``, with
        the same arguments as the energy (``neighbors`` a :class:`Pairs` list when the
        soft core is on).
    """

    def blocks(
        x: jax.Array,
        particles: Particles,
        links: Links,
        params: Params,
        neighbors: Pairs | None = None,
        trig=None,
    ) -> HessianBlocks:
        del particles, trig  # the substrate's curvature does not depend on the anchors

        def link_energy(z):
            xi, xj = z[:, :3], z[:, 3:]
            e = hooke_local(xi, xj, links, params.k)
            if mechanisms.bending:
                e = e + bending_local(xi, xj, links, params.g)
            return e

        z = jnp.concatenate([x[links.i], x[links.j]], axis=1)
        link = _colour_hessian(link_energy, z)
        pi = pj = pair = diag = None
        if mechanisms.repulsion:
            if not isinstance(neighbors, Pairs):
                raise ValueError(
                    "the assembled Hessian needs the soft-core pairs as a Pairs list "
                    "(the simulation's form); pass hessian='autodiff' to NewtonCG otherwise"
                )
            pi, pj, valid = pair_ends(neighbors, x.shape[0])

            def pair_energy(w):
                return repulsion_local(w[:, :2], w[:, 2:], valid, params.k_rep, params.d_core)

            w = jnp.concatenate([x[pi, :2], x[pj, :2]], axis=1)
            pair = _colour_hessian(pair_energy, w)
        if mechanisms.substrate:
            one = jnp.ones((x.shape[0],), x.dtype)
            diag = jnp.stack([params.k0 * one, params.k0 * one, params.g0 * one], axis=1)
        return HessianBlocks(links.i, links.j, link, pi, pj, pair, diag)

    return blocks


def hessian_matvec(h: HessianBlocks, v: jax.Array) -> jax.Array:
    """H v for v (N, 3), from the blocks; O(M + P + N)."""
    z = jnp.concatenate([v[h.li], v[h.lj]], axis=1)
    y6 = jnp.einsum("lab,lb->la", h.link, z)
    out = jnp.zeros_like(v).at[h.li].add(y6[:, :3]).at[h.lj].add(y6[:, 3:])
    if h.pair is not None:
        w = jnp.concatenate([v[h.pi, :2], v[h.pj, :2]], axis=1)
        y4 = jnp.einsum("pab,pb->pa", h.pair, w)
        out = out.at[h.pi, :2].add(y4[:, :2]).at[h.pj, :2].add(y4[:, 2:])
    if h.diag is not None:
        out = out + h.diag * v
    return out


def assembled_hessian(mechanisms: Mechanisms = Mechanisms()):
    """``hess(x, *energy_args) -> (v -> H v)``: the form :class:`NewtonCG` takes.

    The blocks are assembled once per call; the returned product reuses them.
    """
    blocks = hessian_blocks(mechanisms)

    def hess(x, *args):
        h = blocks(x, *args)
        return lambda v: hessian_matvec(h, v)

    return hess
