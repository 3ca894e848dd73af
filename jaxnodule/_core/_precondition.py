"""Diagonal (Jacobi) preconditioner of the equilibrium solve.

The Hessian of the layer's energy mixes positions (stiffness ~ k per link, F0/d0) and
angles (~ g per link, F0·d0): on the default layer at 16 h the mean diagonal entry is
107 for a position and 4.9 for an angle, and a nodule cell with ten links is several
times stiffer than a cell with two. Conjugate gradients on the unscaled system spend
most of their iterations on that spread.

Measured on that layer (1,200 degrees of freedom, CG to a relative residual of 1e-7 with
the dense Hessian): 113 iterations unpreconditioned, 61 with the exact 3x3 block-Jacobi
preconditioner, 66 with the exact diagonal, 70 with the estimate below, and 68–71 with
any constant angle/position scale between 0.03 and 0.25. The exact blocks cost about 17
gradient evaluations to build (``vmap`` of ``jax.hessian`` over the links), more than
they save; the estimate costs two scatter-adds. So the estimate is used: per particle,

* position: k0 + k · (links) + k_rep · (soft-core overlaps), the trace-scale of each
  term's 2x2 block;
* angle: g0 + g · (links), the scale of the substrate and bending terms;

each only for the mechanisms that are on (they mirror :func:`jaxnodule.energy_fn`). Any
symmetric positive scaling keeps the minimiser exact: the preconditioner changes the
path of CG, not the equilibrium, nor the convergence test on the unscaled gradient.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._energy import Mechanisms, Pairs
from ._gradients import squared_length
from ._params import Params
from ._state import Links, Particles


def diagonal_estimate(mechanisms: Mechanisms = Mechanisms()):
    """Per-particle stiffness scales of the energy ``energy_fn(mechanisms)``.

    Returns:
        ``diag(x, particles, links, params, neighbors=None) -> (N, 3)``, positive: the
        estimated Hessian diagonal for (x, y, φ) (F0/d0, F0/d0, F0·d0). A degree of
        freedom with no stiffness estimate (no term acts on it) gets 1.
    """

    def diag(
        x: jax.Array,
        particles: Particles,
        links: Links,
        params: Params,
        neighbors=None,
        trig=None,
    ) -> jax.Array:
        del trig  # the energy's cache of slot directions; no stiffness depends on it
        n = x.shape[0]
        dt = x.dtype
        w = links.active.astype(dt)
        z = jnp.zeros((n,), dt).at[links.i].add(w).at[links.j].add(w)
        d_r = params.k * z
        d_phi = jnp.zeros((n,), dt)
        if mechanisms.bending:
            d_phi = d_phi + params.g * z
        if mechanisms.substrate:
            d_r = d_r + params.k0
            d_phi = d_phi + params.g0
        if mechanisms.repulsion and neighbors is not None:
            if isinstance(neighbors, Pairs):
                pi, pj, wt = neighbors.i, neighbors.j, 1.0
            else:  # (N, K) rows: every pair appears in both rows
                kk = neighbors.shape[1]
                pi, pj, wt = jnp.repeat(jnp.arange(n), kk), neighbors.reshape(-1), 0.5
            ok = (pi < n) & (pj < n) & (pi != pj)
            pi, pj = jnp.where(ok, pi, 0), jnp.where(ok, pj, 0)
            d2 = squared_length(x[pj, :2] - x[pi, :2])
            ov = jnp.where(ok & (d2 < params.d_core**2), wt * params.k_rep, 0.0).astype(dt)
            d_r = d_r.at[pi].add(ov).at[pj].add(ov)
        out = jnp.stack([d_r, d_r, d_phi], axis=1)
        return jax.lax.stop_gradient(jnp.where(out > 0, out, 1.0))

    return diag
