"""The closed-form gradient rules are exact rewrites of the energy's autodiff.

``jaxnodule/_core/_gradients.py`` gives the link (Hooke plus bending) and soft-core
energies custom JVP rules with their gradients written out, because XLA:CPU compiles the
transposed gathers of plain autodiff into a kernel that dominated exact mode's CG loop.
The layer (``_layers.squeezed_layer``) has overlapping cores, stretched and compressed
links and rotated cells, so every term carries weight.

References, none of them the rules' own code:

* a central finite difference of the energy's *value* (independent of any derivative);
* plain autodiff of the same energy (``plain_autodiff()``), for the gradient, the
  Hessian-vector product the solver uses, derivatives in the parameters and under vmap.

Mutants each test catches (tried by editing ``_gradients.py``): the shear term
``g (w − (u·w) u)/d`` dropped or with ``+ (u·w) u``; the torque of one end with the wrong
sign; a soft-core force without the ``1/d`` normalisation; the i and j ends of the
scatter swapped; removed links left unmasked (they keep their ends); the rest length
held constant (``stop_gradient``) inside the closed-form gradient, which leaves the
gradient's value right and its derivative in ℓ wrong.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import squeezed_layer

import jaxnodule as jn
from jaxnodule.internal import (
    energy_fn,
    link_gradient,
    link_trig,
    pack,
    pair_gradient,
    plain_autodiff,
)

jax.config.update("jax_enable_x64", True)

MECHS = {
    "all": jn.Mechanisms(),
    "no-bending": jn.Mechanisms(bending=False),
}


@pytest.fixture(scope="module")
def layer():
    particles, links, pairs = squeezed_layer()
    # removed links keep their ends, rest length and directions and only lose ``active``
    # (as the removal rule leaves them): the rules must mask them, not rely on padding
    real = np.flatnonzero(np.asarray(links.active) & (np.asarray(links.i) != np.asarray(links.j)))
    links = links._replace(active=links.active.at[real[::7]].set(False))
    params = jn.Params()
    x = pack(particles.r, particles.phi)
    # turn the cells away from their links' preferred directions: the torques are non-zero
    x = x.at[:, 2].add(0.3 * jax.random.normal(jax.random.PRNGKey(3), (x.shape[0],)))
    return x, (particles, links, params, pairs, link_trig(links))


@pytest.mark.parametrize("name", list(MECHS))
def test_gradient_matches_finite_differences_of_the_energy(layer, name):
    x, args = layer
    e = energy_fn(MECHS[name])
    g = np.asarray(jax.grad(e)(x, *args))
    assert np.max(np.abs(g[:, 2])) > 1e-2 or name == "no-bending"  # torques present
    rng = np.random.default_rng(0)
    rows = rng.choice(x.shape[0], 12, replace=False)
    h = 1e-6
    for r in rows:
        for c in range(3):
            xp, xm = x.at[r, c].add(h), x.at[r, c].add(-h)
            fd = (float(e(xp, *args)) - float(e(xm, *args))) / (2 * h)
            # the central difference is accurate to ~h² E''' + eps E / h ≈ 1e-7 here
            assert abs(g[r, c] - fd) <= 1e-6 * max(1.0, abs(fd)), (r, c, g[r, c], fd)


@pytest.mark.parametrize("name", list(MECHS))
def test_gradient_and_hessian_products_equal_plain_autodiff(layer, name):
    x, args = layer
    mech = MECHS[name]
    fast = energy_fn(mech)
    with plain_autodiff():
        plain = energy_fn(mech)
        g_plain = jax.grad(plain)(x, *args)
        v = jax.random.normal(jax.random.PRNGKey(1), x.shape)
        hv_plain = jax.jvp(lambda y: jax.grad(plain)(y, *args), (x,), (v,))[1]
    g_fast = jax.grad(fast)(x, *args)
    # the solver's product: forward over reverse, through jax.linearize
    _, hvp = jax.linearize(lambda y: jax.grad(fast)(y, *args), x)
    scale_g, scale_h = float(jnp.max(jnp.abs(g_plain))), float(jnp.max(jnp.abs(hv_plain)))
    assert scale_g > 1.0 and scale_h > 10.0
    np.testing.assert_allclose(g_fast, g_plain, atol=1e-12 * scale_g, rtol=0)
    np.testing.assert_allclose(hvp(v), hv_plain, atol=1e-12 * scale_h, rtol=0)


def test_each_term_matches_its_own_plain_gradient(layer):
    """The link and pair rules separately, so that one term's error cannot hide in the sum."""
    x, (particles, links, params, pairs, trig) = layer
    from jaxnodule import repulsion_energy
    from jaxnodule.internal import link_energy, pair_ends

    g_link = link_gradient(x, links, params.k, params.g, trig)
    want = jax.grad(link_energy)(x, links, params.k, params.g, trig)
    np.testing.assert_allclose(g_link, want, atol=1e-12 * float(jnp.max(jnp.abs(want))))
    i, j, valid = pair_ends(pairs, x.shape[0])
    g_pair = pair_gradient(x, i, j, valid, params.k_rep, params.d_core)
    want = jax.grad(repulsion_energy)(x, pairs, params.k_rep, params.d_core)
    assert float(jnp.max(jnp.abs(want))) > 0.5  # the cores overlap
    np.testing.assert_allclose(g_pair, want, atol=1e-12 * float(jnp.max(jnp.abs(want))))


def test_derivatives_in_the_parameters_and_rest_lengths_are_unchanged(layer):
    """∂E/∂(k, g, ℓ) and the mixed ∂∇ₓE/∂(k, g, ℓ, θ) that implicit differentiation uses.

    The first go through the rule's branch for the other arguments; the second through
    forward-mode derivatives of the closed-form gradient, which must depend on k, g, ℓ
    and the slots' directions θ exactly as autodiff of the energy does.
    """
    x, (particles, links, params, pairs, _) = layer
    mech = MECHS["all"]
    m = links.ell.shape[0]
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    d_ell, d_ti, d_tj = (jax.random.normal(k, (m,)) for k in keys)

    def force(energy, k, g, ell, ti, tj):
        lk = links._replace(ell=ell, theta_i=ti, theta_j=tj)
        return jax.grad(energy)(x, particles, lk, params._replace(k=k, g=g), pairs, link_trig(lk))

    def measure(energy):
        def e(k, g, ell):
            p = params._replace(k=k, g=g)
            return energy(x, particles, links._replace(ell=ell), p, pairs, link_trig(links))

        first = jax.grad(e, argnums=(0, 1, 2))(params.k, params.g, links.ell)
        primals = (params.k, params.g, links.ell, links.theta_i, links.theta_j)
        tangents = (0.3, -0.2, d_ell, d_ti, d_tj)
        _, mixed = jax.jvp(lambda *a: force(energy, *a), primals, tangents)
        return first, mixed

    fast_first, fast_mixed = measure(energy_fn(mech))
    with plain_autodiff():
        plain_first, plain_mixed = measure(energy_fn(mech))
    for a, b in zip(fast_first, plain_first, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    scale = float(jnp.max(jnp.abs(plain_mixed)))
    assert scale > 1.0
    np.testing.assert_allclose(fast_mixed, plain_mixed, atol=1e-12 * scale, rtol=0)


def test_rules_batch_under_vmap(layer):
    x, args = layer
    xs = x[None] + 1e-3 * jax.random.normal(jax.random.PRNGKey(2), (3,) + x.shape)
    fast = jax.vmap(jax.grad(energy_fn(MECHS["all"])), in_axes=(0,) + (None,) * len(args))
    with plain_autodiff():
        plain = jax.vmap(jax.grad(energy_fn(MECHS["all"])), in_axes=(0,) + (None,) * len(args))
        want = plain(xs, *args)
    np.testing.assert_allclose(fast(xs, *args), want, atol=1e-12 * float(jnp.max(jnp.abs(want))))
