"""The assembled Hessian equals the energy's Hessian, and the fast energy equals the plain one.

References: ``jax.hessian`` of the whole energy (dense, on a small layer with overlapping
soft cores, compressed and stretched links and rotated cells, so that every block type
is non-trivial), and the per-link sums of :func:`hooke_local` / :func:`bending_local`
for the fused :func:`link_energy`. Mutants: a link block without the bending term, the
pair blocks dropped, the substrate diagonal dropped, the link's two ends swapped in the
product; each changes H v by far more than the tolerance (checked below by
construction of the layer: every block type carries weight).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import squeezed_layer

import jaxnodule as jn
from jaxnodule import internal as hess_mod
from jaxnodule.internal import (
    energy_fn,
    equilibrate,
    link_trig,
    pack,
)

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def layer():
    particles, links, pairs = squeezed_layer()
    params = jn.Params()
    r = np.asarray(particles.r)
    d = np.linalg.norm(r[:, None] - r[None], axis=-1)
    assert int(np.sum(np.triu(d < params.d_core, 1))) > 10  # overlapping cores exist
    return particles, links, params, pairs


@pytest.mark.parametrize(
    "mech",
    [jn.Mechanisms(), jn.Mechanisms(bending=False), jn.Mechanisms(substrate=False)],
    ids=["all", "no-bending", "no-substrate"],
)
def test_assembled_product_equals_the_dense_hessian(layer, mech):
    particles, links, params, pairs = layer
    x = pack(particles.r, particles.phi)
    e = energy_fn(mech)
    n = x.shape[0]
    dense = jax.hessian(e)(x, particles, links, params, pairs).reshape(3 * n, 3 * n)
    hess = hess_mod.assembled_hessian(mech)
    v = jax.random.normal(jax.random.PRNGKey(1), x.shape)
    want = (dense @ v.reshape(-1)).reshape(n, 3)
    got = jax.jit(lambda x, v: hess(x, particles, links, params, pairs)(v))(x, v)
    scale = float(jnp.max(jnp.abs(want)))
    np.testing.assert_allclose(got, want, atol=1e-12 * scale, rtol=0)
    # every block type carries weight: dropping any would fail the check above
    h = hess_mod.hessian_blocks(mech)(x, particles, links, params, pairs)
    for part in ("link", "pair", "diag"):
        blk = getattr(h, part)
        if blk is None:
            continue
        partial = hess_mod.hessian_matvec(h._replace(**{part: jnp.zeros_like(blk)}), v)
        assert float(jnp.max(jnp.abs(partial - want))) > 1e-3 * scale, part


def test_fused_link_energy_equals_the_per_link_sums(layer):
    particles, links, params, _ = layer
    x = pack(particles.r, particles.phi)
    i, j = links.i, links.j
    hooke = jnp.sum(hess_mod.hooke_local(x[i], x[j], links, params.k))
    bend = jnp.sum(hess_mod.bending_local(x[i], x[j], links, params.g))
    fused = hess_mod.link_energy(x, links, params.k, params.g, link_trig(links))
    np.testing.assert_allclose(float(fused), float(hooke + bend), rtol=1e-13)
    g_fused = jax.grad(hess_mod.link_energy)(x, links, params.k, params.g)
    g_sum = jax.grad(
        lambda z: (
            jnp.sum(hess_mod.hooke_local(z[i], z[j], links, params.k))
            + jnp.sum(hess_mod.bending_local(z[i], z[j], links, params.g))
        )
    )(x)
    np.testing.assert_allclose(g_fused, g_sum, atol=1e-12 * float(jnp.max(jnp.abs(g_sum))))


@pytest.mark.parametrize("hessian", ["assembled", "autodiff"])
def test_both_hessians_reach_the_same_equilibrium(layer, hessian):
    particles, links, params, pairs = layer
    mech = jn.Mechanisms()
    solver = jn.NewtonCG(hessian=hessian)
    p, info = jax.jit(lambda p: equilibrate(p, links, params, mech, pairs, solver))(particles)
    assert bool(info.converged)
    e = energy_fn(mech)
    g = jax.grad(e)(pack(p.r, p.phi), p, links, params, pairs)
    free = ~np.asarray(p.fixed)
    assert float(jnp.max(jnp.abs(g[free]))) <= 1e-8
