"""Virial (Irving–Kirkwood) stress of a static layer over a rectangular window.

The layer's energy is a sum of two-body terms: each link l carries a Hooke term and, with
bending on, the two bending terms of its ends (eq. Hook, eq. Mbend); each soft-core pair
carries a repulsion term. Every such term e depends on the positions only through the
separation r_ij = r_j − r_i (it is translation invariant), so ∂e/∂r_j = −∂e/∂r_i = ∂e/∂r_ij
and the force it exerts on j is f = −∂e/∂r_ij. Its contribution to the window-averaged
Cauchy stress (tension positive, force per unit length in 2D, F0/d0) is

    σ_ab = (1/A) Σ_terms w · (∂e/∂r_ij)_a (r_ij)_b = −(1/A) Σ_terms w · f_a (r_ij)_b,

each link and each pair counted once (no 1/2: a sum over ordered particle pairs would count
every term twice), where A is the window area and w ∈ [0, 1] the fraction of the segment
[r_i, r_j] that lies inside the window. That weighting is the window average of the
Irving–Kirkwood stress field (each term's f ⊗ r_ij spread uniformly along its segment), so
a uniform state gives the bulk stress up to the strip that one lattice period leaves at
the window's edge, and exactly the bulk stress when the window spans whole periods.

The bending terms depend on r_ij through the link direction u_ij, so their gradient is a
shear force perpendicular to the link: it belongs in the virial like any other force.
Nothing here is written by hand: ∂e/∂r_ij of every term comes from ``jax.grad`` of
:func:`jaxnodule.energy_fn` on an *expanded* system in which every link (and every pair)
owns a private copy of its two endpoints, so the gradient at the copy of j is exactly that
one term's ∂e/∂r_ij. The bending torques (∂e/∂φ) do not enter the force stress; their
moments make the force stress asymmetric by the local torque imbalance, which vanishes in
equilibrium on average (the antisymmetric part is returned as a diagnostic).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._core import Links, Mechanisms, Pairs, Params, Particles, energy_fn


class WindowStress(NamedTuple):
    """Window-averaged stress, split by energy term.

    Attributes:
        hooke: (2, 2) stress of the Hooke springs (eq. Hook), F0/d0.
        bending: (2, 2) stress of the bending shear forces (eq. Mbend), F0/d0.
        repulsion: (2, 2) stress of the soft core, F0/d0.
        area: window area A, d0².
        weight: Σ_l w_l, the number of links inside the window (fractional at the edges).
    """

    hooke: jax.Array
    bending: jax.Array
    repulsion: jax.Array
    area: jax.Array
    weight: jax.Array

    @property
    def total(self) -> jax.Array:
        """(2, 2) total stress σ_ab (row a: force component, column b: separation), F0/d0."""
        return self.hooke + self.bending + self.repulsion


def segment_fraction(p: jax.Array, q: jax.Array, window: jax.Array) -> jax.Array:
    """Fraction of each segment [p, q] inside an axis-aligned rectangle (Liang–Barsky).

    Args:
        p: (M, 2) segment starts, d0.
        q: (M, 2) segment ends, d0.
        window: (4,) rectangle (x0, x1, y0, y1), d0.

    Returns:
        (M,) fractions in [0, 1] of each segment's length that lie inside the rectangle.
    """
    d = q - p
    lo = jnp.stack([window[0], window[2]])
    hi = jnp.stack([window[1], window[3]])
    # A segment parallel to an axis is inside on that axis for all s, or for none.
    par = jnp.abs(d) < 1e-300
    d_safe = jnp.where(par, 1.0, d)
    t1 = (lo - p) / d_safe
    t2 = (hi - p) / d_safe
    inside = (p >= lo) & (p <= hi)
    s_in = jnp.where(par, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
    s_out = jnp.where(par, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
    a = jnp.maximum(jnp.max(s_in, axis=1), 0.0)
    b = jnp.minimum(jnp.min(s_out, axis=1), 1.0)
    return jnp.maximum(b - a, 0.0)


def _expanded(x: jax.Array, i: jax.Array, j: jax.Array):
    """(2P, 3) private endpoint copies: row 2p is x[i_p], row 2p + 1 is x[j_p]."""
    p = i.shape[0]
    xe = jnp.stack([x[i], x[j]], axis=1).reshape(2 * p, 3)
    ie = 2 * jnp.arange(p, dtype=jnp.int32)
    return xe, ie, ie + 1


def _dummy_particles(xe: jax.Array) -> Particles:
    # Anchors are read only by the substrate term, which the virial never includes.
    r, phi = xe[:, :2], xe[:, 2]
    return Particles(r=r, phi=phi, r0=r, phi0=phi, fixed=jnp.zeros(xe.shape[0], bool))


def term_gradients(x: jax.Array, links: Links, params: Params, mechanisms: Mechanisms):
    """Per-link ∂e_l/∂r_ij of the Hooke term and of the bending term, by ``jax.grad``.

    Args:
        x: (N, 3) degrees of freedom (positions d0, angles rad).
        links: M link slots.
        params: parameters (k, g).
        mechanisms: static switches; only ``bending`` is read.

    Returns:
        (hooke, bending): (M, 2) each, F0 (zero in free slots and, for bending, when it
        is off).
    """
    xe, ie, je = _expanded(x, links.i, links.j)
    le = links._replace(i=ie, j=je)
    pe = _dummy_particles(xe)
    bare = Mechanisms(bending=False, substrate=False, repulsion=False)
    g_hooke = jax.grad(energy_fn(bare))(xe, pe, le, params)[1::2, :2]
    if not mechanisms.bending:
        return g_hooke, jnp.zeros_like(g_hooke)
    g_all = jax.grad(energy_fn(bare._replace(bending=True)))(xe, pe, le, params)[1::2, :2]
    # The energy is a sum of terms, so its gradient is too: bending = all − Hooke.
    return g_hooke, g_all - g_hooke


def pair_gradients(x: jax.Array, pairs: Pairs, params: Params) -> jax.Array:
    """Per-pair ∂e_p/∂r_ij of the soft core, by ``jax.grad``; (P, 2), F0 (0 for padding)."""
    n = x.shape[0]
    valid = (pairs.i < n) & (pairs.j < n) & (pairs.i != pairs.j)
    xe, ie, je = _expanded(x, jnp.where(valid, pairs.i, 0), jnp.where(valid, pairs.j, 0))
    pad = xe.shape[0]  # out of range: the soft core skips it
    pe = Pairs(jnp.where(valid, ie, pad), jnp.where(valid, je, pad))
    m = Mechanisms(bending=False, substrate=False, repulsion=True)
    grad = jax.grad(energy_fn(m))(xe, _dummy_particles(xe), _no_links(xe.dtype), params, pe)
    return grad[1::2, :2]


def _no_links(dtype) -> Links:
    # One inactive slot: the Hooke term that energy_fn always includes is then exactly 0.
    zi = jnp.zeros((1,), jnp.int32)
    zf = jnp.zeros((1,), dtype)
    return Links(zi, zi, zf, zf, zf, jnp.zeros((1,), bool))


def window_stress(
    x: jax.Array,
    links: Links,
    params: Params,
    window: jax.Array,
    mechanisms: Mechanisms,
    pairs: Pairs | None = None,
) -> WindowStress:
    """Window-averaged virial stress of a configuration (see the module docstring).

    Args:
        x: (N, 3) degrees of freedom (positions d0, angles rad), normally an equilibrium.
        links: M link slots.
        params: parameters.
        window: (4,) rectangle (x0, x1, y0, y1) in the coordinates of ``x``, d0.
        mechanisms: static switches (``bending``, ``repulsion``).
        pairs: soft-core pairs, each once (required when ``mechanisms.repulsion``).

    Returns:
        :class:`WindowStress`; σ_ab in F0/d0 (force per unit length), tension positive.
    """
    r = x[:, :2]
    area = (window[1] - window[0]) * (window[3] - window[2])

    def virial(grad, i, j, ok):
        sep = r[j] - r[i]
        w = jnp.where(ok, segment_fraction(r[i], r[j], window), 0.0)
        return jnp.einsum("p,pa,pb->ab", w, grad, sep) / area, jnp.sum(w)

    g_h, g_b = term_gradients(x, links, params, mechanisms)
    s_h, weight = virial(g_h, links.i, links.j, links.active)
    s_b, _ = virial(g_b, links.i, links.j, links.active)
    s_r = jnp.zeros_like(s_h)
    if mechanisms.repulsion and pairs is not None:
        n = x.shape[0]
        ok = (pairs.i < n) & (pairs.j < n) & (pairs.i != pairs.j)
        pi, pj = jnp.where(ok, pairs.i, 0), jnp.where(ok, pairs.j, 0)
        s_r, _ = virial(pair_gradients(x, pairs, params), pi, pj, ok)
    return WindowStress(s_h, s_b, s_r, area, weight)
