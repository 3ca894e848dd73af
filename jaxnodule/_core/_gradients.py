"""Closed-form gradients of the link and soft-core energies, attached as custom JVP rules.

The energy stays the one definition of the mechanics (:mod:`._energy`): every force is
still ``jax.grad`` of it. What changes is *how* ``jax.grad`` differentiates its two
pairwise sums. Written out, the gradient of a sum over links is one gather of both ends,
per-link arithmetic and one scatter-add. Left to autodiff, the transpose of the link
energy's gather of five columns (x, y, φ, cos φ, sin φ) is a chain of pads and adds over
(2M, 5) entries. XLA:CPU fuses that chain into one loop that recomputes the per-link
expressions for every entry it writes.

Measured in exact mode's conjugate-gradient loop (the default scene, N = 400, 1,329 link
slots; ``benchmarks/solve_kernels.py``), that single kernel cost 85 µs of a
249 µs iteration. A Hessian-vector product through these rules is the forward-mode
derivative of the closed-form gradient: gathers, arithmetic and one scatter-add, with no
transposed gathers at all.

The rules are exact rewrites: ``tests/test_gradients.py`` compares value, gradient and
Hessian-vector products with the plain autodiff of the same energy, and with a
finite-difference gradient. The plain versions stay in use where the
:data:`CLOSED_FORM` switch is off; that switch exists for those tests and for the
benchmark's side-by-side run.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero, zero_from_primal

from ._state import Links

#: Use the closed-form gradient rules in :func:`jaxnodule.internal.energy_fn` (read when
#: an energy is traced). Off gives the plain autodiff of the same energy.
CLOSED_FORM = True


def closed_form_enabled() -> bool:
    """The current value of :data:`CLOSED_FORM` (read by ``energy_fn`` at trace time)."""
    return CLOSED_FORM


def squared_length(v):
    """|v|² over the last axis of size 2, as v_x² + v_y².

    Written out, not ``jnp.sum(v**2, axis=-1)``: XLA:CPU hands that reduction over an axis of
    2 to a YNNPACK fusion, which measured 142 µs for the 9,600 witness pairs of
    :func:`jaxnodule._core._step_solve.repulsion_pairs` and ~45 µs for 2,400 triangulation
    edges (the default scene, under ``jax.profiler``; docs/speed_accuracy.md), where the
    two products and an add fuse into their neighbours' loops. The values are the same to
    rounding (XLA may contract the add into a fused multiply-add).
    """
    return v[..., 0] ** 2 + v[..., 1] ** 2


def separation(ri, rj, mask):
    """(dvec, d, ok) of gathered end positions ri, rj (L, 2), NaN-free in value and gradient.

    Masked entries and coincident ends (|dvec|² ≤ 1e-30) get a dummy unit separation, so
    that neither |r_j − r_i| nor its derivative is ever 0/0 (substitute before the
    singular operation, not after). The energy (``_energy._separation_local``) and the
    closed-form gradients share it.
    """
    dvec = rj - ri
    ok = mask & (squared_length(dvec) > 1e-30)
    dvec = jnp.where(ok[:, None], dvec, jnp.array([1.0, 0.0], dvec.dtype))
    d = jnp.sqrt(squared_length(dvec))
    return dvec, d, ok


def link_gradient(x, links: Links, k, g, trig, hooke: bool = True, bending: bool = True):
    """(N, 3) ∂E/∂x of the Hooke plus bending energy of :func:`._energy.link_energy`.

    With d = |r_j − r_i|, u = (r_j − r_i)/d, t = (cos(φ + θ), sin(φ + θ)) at each end,
    t' = dt/dφ and w = t_j − t_i, the energy of a link is
    k (d − ℓ)²/2 + g (2 − t_i·u + t_j·u), so

    * ∂/∂r_j = −∂/∂r_i = k (d − ℓ) u + g (w − (u·w) u)/d   (tension plus shear, F0),
    * ∂/∂φ_i = −g t'_i·u,  ∂/∂φ_j = g t'_j·u                (bending torques, F0·d0).

    Args:
        x: (N, 3) degrees of freedom.
        links: link slots; inactive slots contribute nothing.
        k, g: link and bending stiffness (``g`` unused when ``bending`` is False).
        trig: (cos θ_i, sin θ_i, cos θ_j, sin θ_j), :func:`._energy.link_trig`, or None
            (computed here).
        hooke, bending: which of the two terms to include (static).
    """
    n = x.shape[0]
    xi, xj = x[links.i], x[links.j]
    dvec, d, ok = separation(xi[:, :2], xj[:, :2], links.active)
    u = dvec / d[:, None]
    f = jnp.zeros_like(u)
    if hooke:
        f = f + (k * (d - links.ell))[:, None] * u
    zero = jnp.zeros_like(d)
    gi, gj = zero, zero
    if bending:
        if trig is None:
            trig = (jnp.cos(links.theta_i), jnp.sin(links.theta_i))
            trig += (jnp.cos(links.theta_j), jnp.sin(links.theta_j))
        ci, si, cj, sj = trig
        # cos φ and sin φ once per particle, then gathered (trig per link end costs more)
        cs = jnp.stack([jnp.cos(x[:, 2]), jnp.sin(x[:, 2])], axis=1)
        a, b = cs[links.i], cs[links.j]
        ti = jnp.stack([a[:, 0] * ci - a[:, 1] * si, a[:, 1] * ci + a[:, 0] * si], axis=1)
        tj = jnp.stack([b[:, 0] * cj - b[:, 1] * sj, b[:, 1] * cj + b[:, 0] * sj], axis=1)
        w = tj - ti
        uw = jnp.sum(u * w, axis=1)
        f = f + g * (w - uw[:, None] * u) / d[:, None]
        # t' = (−t_y, t_x)
        gi = -g * (-ti[:, 1] * u[:, 0] + ti[:, 0] * u[:, 1])
        gj = g * (-tj[:, 1] * u[:, 0] + tj[:, 0] * u[:, 1])
    f = jnp.where(ok[:, None], f, 0.0)
    gi, gj = jnp.where(ok, gi, 0.0), jnp.where(ok, gj, 0.0)
    idx = jnp.concatenate([links.i, links.j])
    # One scatter per column, each of one expression (and its negative): laid out as one
    # (2M, 3) array, XLA:CPU fuses the per-link arithmetic into the layout and recomputes
    # the shared part for each of the 6 column blocks (measured: 66 µs of a 186 µs CG
    # iteration; the barrier that would prevent it is removed before fusion on CPU).
    zero_n = jnp.zeros((n,), x.dtype)
    cols = [zero_n.at[idx].add(jnp.concatenate([-f[:, c], f[:, c]])) for c in (0, 1)]
    cols.append(zero_n.at[idx].add(jnp.concatenate([gi, gj])))
    return jnp.stack(cols, axis=1)


def pair_gradient(x, i, j, valid, k_rep, d_core):
    """(N, 3) ∂E/∂x of the soft core Σ k_rep (d_core − d)₊²/2 over pairs (i, j).

    ∂/∂r_j = −∂/∂r_i = −k_rep (d_core − d)₊ u, with u the unit vector from i to j.
    """
    n = x.shape[0]
    dvec, d, ok = separation(x[i, :2], x[j, :2], valid)
    overlap = jnp.where(ok, jnp.maximum(d_core - d, 0.0), 0.0)
    f = (-k_rep * overlap / d)[:, None] * dvec
    # one (2P, 2) scatter: one scatter per column, as for the links, measured slower here
    # (2 x 13 µs against 12 µs), since a pair's two columns share little arithmetic
    g = jnp.zeros((n, 2), x.dtype).at[jnp.concatenate([i, j])].add(jnp.concatenate([-f, f]))
    return jnp.concatenate([g, jnp.zeros((n, 1), x.dtype)], axis=1)


def _is_zero(t) -> bool:
    return all(
        isinstance(leaf, SymbolicZero)
        for leaf in jax.tree_util.tree_leaves(t, is_leaf=lambda v: isinstance(v, SymbolicZero))
    )


def _instantiate(tangents, primals):
    """Replace symbolic zeros by concrete ones (float0 for integer leaves)."""
    return jax.tree_util.tree_map(
        lambda t, p: zero_from_primal(p) if isinstance(t, SymbolicZero) else t,
        tangents,
        primals,
        is_leaf=lambda v: isinstance(v, SymbolicZero),
    )


def with_gradient(energy, gradient):
    """``energy(x, *rest)`` whose derivative in ``x`` is ``gradient(x, *rest)``.

    The tangent with respect to ``x`` is ``Σ gradient · dx``; tangents of the other
    arguments (rest lengths, stiffnesses, when a fit differentiates them) go through the
    plain autodiff of ``energy``, and only when they are not symbolically zero, so that
    the solver's Hessian-vector products never trace them.
    """

    @jax.custom_jvp
    def f(x, *rest):
        return energy(x, *rest)

    def rule(primals, tangents):
        x, rest = primals[0], primals[1:]
        dx, drest = tangents[0], tangents[1:]
        value = energy(x, *rest)
        out = jnp.zeros_like(value)
        if not isinstance(dx, SymbolicZero):
            out = out + jnp.sum(gradient(x, *rest) * dx)
        if not _is_zero(drest):
            _, t = jax.jvp(partial(energy, x), tuple(rest), _instantiate(tuple(drest), rest))
            out = out + t
        return value, out

    f.defjvp(rule, symbolic_zeros=True)
    return f


class plain_autodiff:
    """Context manager: energies traced inside it use plain autodiff, not these rules.

    For tests and benchmarks. The switch is read when an energy is traced, so a function
    compiled before (``jax.jit``'s cache, the simulation's compiled loops) keeps the
    rules it was traced with: compare the two in separate processes or fresh traces.
    """

    def __enter__(self):
        global CLOSED_FORM
        self._saved, CLOSED_FORM = CLOSED_FORM, False
        return self

    def __exit__(self, *exc):
        global CLOSED_FORM
        CLOSED_FORM = self._saved
        return False
