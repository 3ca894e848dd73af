"""Block-Jacobi preconditioner on space-filling-curve groups, built and applied inside XLA.

Why: exact mode's step is bound by its equilibrium solve, ~50 Jacobi-scaled CG iterations
per linear solve at N = 400 whatever the event, each a ~45 µs Hessian product plus
~27 µs of CG vector work (docs/speed_accuracy.md). An old sparse LU of the Hessian cuts
the iterations to 6–31 but each application through ``pure_callback`` costs 0.21 ms
(:mod:`._factor`), so it does not pay. This module keeps what made the LU good (an
inverse of the stiffness, built once and reused over many events) at a cost that an XLA
loop can afford:

* The particles are ordered along a Morton (Z-order) curve of their positions and cut
  into groups of m consecutive particles, so that each group is a compact patch of the
  layer whatever the density (nodules simply give smaller patches).
* The restricted Hessian's entries that couple two particles of the same group are
  scattered into G = ⌈N/m⌉ dense (3m, 3m) blocks, and each block is inverted (Cholesky;
  a block that is not positive definite gets the inverse of its diagonal instead).
* M⁻¹v is one gather, one batched (G, 3m, 3m) matrix-vector product and one gather:
  15 µs at m = 32, N = 400, against 0.21 ms for the host LU.

Measured on the 16 h default layer (N = 400, SciPy PCG to 1e-8 after a link removal;
``benchmarks/bench_blocks.py``): Jacobi 51 iterations; groups of 16, 32 and 64 particles
29, 24 and 13, the same ±2 with the blocks of a layer 30 link events older. The layer at
16 h is a set of nodules that the links couple only internally, so a group that covers
a nodule is nearly its exact inverse. In exact mode for 1 h from that layer a step is
1.13x (m = 32) and 1.23x (m = 64) as fast as with the Jacobi scaling (``refresh_evals``
80; 94 -> 60 evaluations per solve): the solve's 3–5 Newton steps each keep their
gradient and line search, so the option does not change the order of the cost
(docs/speed_accuracy.md).

How it is kept (the same policy as the LU, :func:`._step_solve._refreshed`): the blocks
are rebuilt before a solve when the previous solve took more than
``NewtonCG.refresh_evals`` evaluations. The carry holds the inverse blocks themselves, so
a resumed run continues bit for bit, and no host state is involved (the loop stays
cacheable and vmappable; under ``vmap`` the refresh's ``lax.cond`` becomes a select and
every member rebuilds every step, which is correct but costs ~3 ms per step at N = 400).

Only CG's search directions use the blocks: the convergence test is on the unscaled
gradient, so the equilibrium and its tolerance are those of the Jacobi solve.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Blocks(NamedTuple):
    """The carried block preconditioner.

    Attributes:
        slot: (N,) int32, the slot (group · m + place) of each particle.
        perm: (G·m,) int32, the particle in each slot; N in the padding slots.
        inv: (G, 3m, 3m) inverse blocks (symmetric positive definite).
        built: () bool, False until the first build (then the Jacobi scaling is used).
        last: () int32, evaluations of the last solve (the refresh test).
    """

    slot: jax.Array
    perm: jax.Array
    inv: jax.Array
    built: jax.Array
    last: jax.Array


def empty_blocks(n: int, m: int, dtype) -> Blocks:
    """A :class:`Blocks` of the loop's fixed shapes with nothing built yet."""
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(
            f"NewtonCG(block_size={m!r}) must be an integer >= 1 (particles per block of "
            "the 'blocks' preconditioner; 64, the default, was the fastest measured)"
        )
    g = -(-n // m)
    slots = jnp.arange(g * m, dtype=jnp.int32)
    return Blocks(
        slot=jnp.arange(n, dtype=jnp.int32),
        perm=jnp.where(slots < n, slots, n),
        inv=jnp.broadcast_to(jnp.eye(3 * m, dtype=dtype), (g, 3 * m, 3 * m)),
        built=jnp.array(False),
        last=jnp.zeros((), jnp.int32),
    )


def _spread_bits(q):
    """Interleave zeros into the low 16 bits of q (uint32): b15…b0 -> 0b15…0b0."""
    q = q & 0x0000FFFF
    q = (q | (q << 8)) & 0x00FF00FF
    q = (q | (q << 4)) & 0x0F0F0F0F
    q = (q | (q << 2)) & 0x33333333
    return (q | (q << 1)) & 0x55555555


def morton_order(r: jax.Array) -> jax.Array:
    """(N,) int32 particle indices sorted along the Z-order curve of positions (N, 2).

    Positions are quantised to a 2¹⁶ × 2¹⁶ grid over their bounding box; non-finite
    positions (a failing run) sort last instead of poisoning the order.
    """
    ok = jnp.all(jnp.isfinite(r), axis=-1)
    rr = jnp.where(ok[:, None], r, 0.0)
    lo = jnp.min(jnp.where(ok[:, None], rr, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(ok[:, None], rr, -jnp.inf), axis=0)
    span = jnp.maximum(jnp.max(hi - lo), 1e-30)
    u = jnp.clip((rr - lo) / span, 0.0, 1.0) * 65535.0
    q = jnp.where(ok[:, None], u, 65535.0).astype(jnp.uint32)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << 1)
    return jnp.argsort(code, stable=True).astype(jnp.int32)


def build_blocks(rows, cols, vals, r: jax.Array, m: int, last) -> Blocks:
    """The block preconditioner of the COO matrix (rows, cols, vals) at positions r.

    Args:
        rows, cols, vals: (E,) COO of the restricted Hessian over the (3N,) degrees of
            freedom (x, y, φ of each particle; duplicates sum; :func:`restricted_coo`).
        r: (N, 2) positions, d0 (they set the groups).
        m: static particles per group.
        last: () int32, carried through to :attr:`Blocks.last`.

    Returns:
        :class:`Blocks` with ``built`` True.
    """
    n = r.shape[0]
    g = -(-n // m)
    b = 3 * m
    order = morton_order(r)
    slot = jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
    perm = jnp.concatenate([order, jnp.full((g * m - n,), n, jnp.int32)])
    pr, pc = rows // 3, cols // 3
    sr, sc = slot[pr], slot[pc]
    same = (sr // m) == (sc // m)
    grp = jnp.where(same, sr // m, g)  # g is out of range: dropped
    lr = 3 * (sr % m) + rows % 3
    lc = 3 * (sc % m) + cols % 3
    a = jnp.zeros((g, b, b), vals.dtype).at[grp, lr, lc].add(vals, mode="drop")
    pad = (jnp.arange(g * m) >= n).astype(vals.dtype)
    a = a + jnp.repeat(pad, 3).reshape(g, b)[:, :, None] * jnp.eye(b, dtype=vals.dtype)
    a = 0.5 * (a + jnp.swapaxes(a, 1, 2))
    chol = jnp.linalg.cholesky(a)
    eye = jnp.broadcast_to(jnp.eye(b, dtype=vals.dtype), a.shape)
    linv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)
    inv = jnp.einsum("gki,gkj->gij", linv, linv)  # (L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹
    # a block that is not positive definite (compressed links, a soft-core overlap)
    # cannot precondition CG: use its inverse diagonal (positive part) instead
    good = jnp.all(jnp.isfinite(inv), axis=(1, 2))
    d = jnp.diagonal(a, axis1=1, axis2=2)
    jac = jnp.where(d > 0, 1.0 / jnp.where(d > 0, d, 1.0), 1.0)[:, :, None] * jnp.eye(b)
    inv = jnp.where(good[:, None, None], inv, jac.astype(vals.dtype))
    return Blocks(slot, perm, inv, jnp.array(True), last)


def apply_blocks(blocks: Blocks, v: jax.Array, inv_diag: jax.Array) -> jax.Array:
    """M⁻¹ v: the inverse blocks where built, ``inv_diag * v`` (Jacobi) before that.

    Args:
        blocks: :class:`Blocks`.
        v: (N, 3) vector.
        inv_diag: (N, 3) inverse Jacobi diagonal, used until the first build.
    """
    n = v.shape[0]
    g, b, _ = blocks.inv.shape
    vp = jnp.concatenate([v, jnp.zeros((1, 3), v.dtype)])[blocks.perm].reshape(g, b)
    y = jnp.einsum("gij,gj->gi", blocks.inv.astype(v.dtype), vp).reshape(-1, 3)
    return jnp.where(blocks.built, y[blocks.slot], inv_diag * v).reshape(n, 3)
