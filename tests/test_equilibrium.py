"""Mechanical equilibrium: convergence, warm starts, failure reporting, implicit gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import small_layer

from jaxnodule.internal import (
    FIRE,
    LBFGS,
    Mechanisms,
    NewtonCG,
    Params,
    energy_fn,
    equilibrate,
    forces_and_torques,
    pack,
)

MECH = Mechanisms(repulsion=False)


@pytest.fixture(scope="module")
def layer():
    return small_layer(seed=3)


@pytest.mark.parametrize("solver", [NewtonCG(), FIRE(), LBFGS()], ids=lambda s: type(s).__name__)
def test_converges_from_shortened_rest_lengths(layer, solver):
    particles, links = layer
    p = Params()
    links = links._replace(ell=links.ell * 0.9)
    out, info = jax.jit(lambda P, L: equilibrate(P, L, p, MECH, solver=solver))(particles, links)
    assert bool(info.converged)
    assert float(info.residual) <= 1e-8
    # independent check of force and torque balance on free particles
    f, m = forces_and_torques(energy_fn(MECH), pack(out.r, out.phi), out, links, p)
    free = ~np.asarray(out.fixed)
    assert np.abs(np.asarray(f)[free]).max() <= 1e-8
    assert np.abs(np.asarray(m)[free]).max() <= 1e-8
    # the fixed band did not move, the interior did (it contracted)
    np.testing.assert_array_equal(np.asarray(out.r)[~free], np.asarray(particles.r)[~free])
    assert np.abs(np.asarray(out.r - particles.r)[free]).max() > 1e-3


def test_an_inactive_solve_holds_every_particle_and_an_active_one_solves(layer):
    # `active` (a stopped ensemble member) must hold the free particles too, and
    # active=True must be the ordinary solve (a mask combined with | or << would not be)
    particles, links = layer
    p = Params()
    links = links._replace(ell=links.ell * 0.9)
    solve = jax.jit(lambda P, L, a: equilibrate(P, L, p, MECH, active=a))
    held, _ = solve(particles, links, jnp.array(False))
    np.testing.assert_array_equal(np.asarray(held.r), np.asarray(particles.r))
    np.testing.assert_array_equal(np.asarray(held.phi), np.asarray(particles.phi))
    moved, info = solve(particles, links, jnp.array(True))
    plain, _ = equilibrate(particles, links, p, MECH)
    assert bool(info.converged)
    np.testing.assert_allclose(np.asarray(moved.r), np.asarray(plain.r), atol=1e-10)
    free = ~np.asarray(particles.fixed)
    np.testing.assert_array_equal(np.asarray(moved.r)[~free], np.asarray(particles.r)[~free])


def test_the_assembled_hessian_takes_the_autodiff_newton_path(layer):
    # The assembled Hessian is the same matrix to rounding, so Newton-CG must take the same
    # steps with it, not merely reach the same equilibrium: a restriction to the free
    # particles that evaluated it at the wrong point or multiplied the wrong vector would
    # still converge (the gradient is exact), only slower. Catches those mutants.
    particles, links = layer
    p = Params()
    links = links._replace(ell=links.ell * 0.9)
    # The linearized products (jax.linearize instead of a jvp at x, the default) are the
    # same products to rounding, so they must take the same path too: same Newton
    # iterations and evaluations. (A slightly wrong point, x * 1.001, passes this test;
    # test_newton_products_are_the_dense_hessian_times_v catches it.)
    out = {}
    solvers = {
        "autodiff": NewtonCG(),
        "assembled": NewtonCG(hessian="assembled"),
        "linearize": NewtonCG(products="linearize"),
    }
    for name, solver in solvers.items():
        out[name] = jax.jit(lambda P, L, s=solver: equilibrate(P, L, p, MECH, solver=s))(
            particles, links
        )
    (ra, ia), (rb, ib), (rc, ic) = out["autodiff"], out["assembled"], out["linearize"]
    assert bool(ia.converged) and bool(ib.converged) and bool(ic.converged)
    assert int(ia.iterations) == int(ib.iterations) == int(ic.iterations) >= 2
    assert int(ia.evaluations) == int(ic.evaluations)
    np.testing.assert_allclose(np.asarray(rb.r), np.asarray(ra.r), atol=1e-10)
    np.testing.assert_allclose(np.asarray(rc.r), np.asarray(ra.r), atol=1e-12)
    with pytest.raises(ValueError, match="products"):
        equilibrate(particles, links, p, MECH, solver=NewtonCG(products="dense"))


def test_solvers_agree_on_the_equilibrium(layer):
    particles, links = layer
    p = Params()
    links = links._replace(ell=links.ell * 0.9)
    outs = [equilibrate(particles, links, p, MECH, solver=s)[0] for s in (NewtonCG(), LBFGS())]
    # residual 1e-8 and smallest stiffness ~k0 bound the position error by ~1e-8/k0
    np.testing.assert_allclose(outs[0].r, outs[1].r, atol=1e-8)


def test_warm_start_after_single_link_change_is_cheaper(layer):
    particles, links = layer
    p = Params()
    solve = jax.jit(lambda P, L: equilibrate(P, L, p, MECH))
    # the previous equilibrium carries a 20 % contraction; one link then changes by 2 %
    base, first = solve(particles, links._replace(ell=links.ell * 0.8))
    again, repeat = solve(base, links._replace(ell=links.ell * 0.8))
    assert int(repeat.iterations) == 0  # already at equilibrium: nothing to do
    np.testing.assert_array_equal(again.r, base.r)
    changed = links._replace(ell=(links.ell * 0.8).at[7].multiply(0.98))
    _, cold = solve(particles, changed)
    _, warm = solve(base, changed)
    assert bool(warm.converged) and bool(cold.converged)
    assert int(warm.evaluations) < int(cold.evaluations), (warm, cold)


def test_non_convergence_is_reported(layer):
    particles, links = layer
    links = links._replace(ell=links.ell * 0.8)
    out, info = equilibrate(particles, links, Params(), MECH, solver=NewtonCG(max_iter=1))
    assert not bool(info.converged)
    assert float(info.residual) > 1e-8
    # NewtonCG.minimise tests convergence at the start of an iteration, so a max_iter
    # exit must recompute the residual at the point it returns (a stale residual, the
    # previous point's, is several times larger here)
    assert abs(float(info.residual) - _residual(out, particles, links)) <= 1e-12


def _residual(out, particles, links):
    e = energy_fn(MECH)
    x = pack(out.r, out.phi)
    g = jax.grad(e)(x, particles, links, Params())
    return float(jnp.max(jnp.abs(jnp.where(particles.fixed[:, None], 0.0, g))))


def test_newton_counts_its_work_and_stops_at_once_at_equilibrium(layer):
    particles, links = layer
    links = links._replace(ell=links.ell * 0.9)
    out, info = equilibrate(particles, links, Params(), MECH)
    assert bool(info.converged) and int(info.iterations) >= 2
    assert abs(float(info.residual) - _residual(out, particles, links)) <= 1e-12
    # warm-started at its own equilibrium: E(x0), one linearisation and the zero step's
    # energy; no step
    again, info2 = equilibrate(out, links, Params(), MECH)
    assert int(info2.iterations) == 0 and int(info2.evaluations) == 3, info2
    np.testing.assert_array_equal(np.asarray(again.r), np.asarray(out.r))


def _objective(particles, links, p, w):
    out, _ = equilibrate(particles, links, p, MECH, solver=NewtonCG(tol=1e-12))
    return jnp.sum(w * pack(out.r, out.phi))


def test_implicit_gradient_wrt_parameters_matches_finite_differences(layer):
    particles, links = layer
    links = links._replace(ell=links.ell * 0.9)
    w = jnp.asarray(np.random.default_rng(0).normal(size=(particles.r.shape[0], 3)))
    p = jax.tree_util.tree_map(jnp.asarray, Params())

    @jax.jit
    def j_of(params):
        return _objective(particles, links, params, w)

    grad = jax.jit(jax.grad(j_of))(p)
    for name in ["k", "g", "k0", "g0"]:
        v = getattr(p, name)
        h = 1e-4 * v
        fd = (j_of(p._replace(**{name: v + h})) - j_of(p._replace(**{name: v - h}))) / (2 * h)
        np.testing.assert_allclose(getattr(grad, name), fd, rtol=1e-5, err_msg=name)
        assert abs(float(getattr(grad, name))) > 1e-6, name


def test_implicit_gradient_wrt_rest_lengths_and_anchors(layer):
    particles, links = layer
    links = links._replace(ell=links.ell * 0.9)
    rng = np.random.default_rng(1)
    w = jnp.asarray(rng.normal(size=(particles.r.shape[0], 3)))
    p = Params()

    @jax.jit
    def j_of(ell, r0):
        return _objective(particles._replace(r0=r0), links._replace(ell=ell), p, w)

    g_ell, g_r0 = jax.jit(jax.grad(j_of, argnums=(0, 1)))(links.ell, particles.r0)
    h = 1e-5
    for l in rng.choice(int(jnp.sum(links.active)), 4, replace=False):
        e = jnp.zeros_like(links.ell).at[l].set(h)
        fd = (j_of(links.ell + e, particles.r0) - j_of(links.ell - e, particles.r0)) / (2 * h)
        np.testing.assert_allclose(g_ell[l], fd, rtol=1e-5, atol=1e-9)
    free = np.flatnonzero(~np.asarray(particles.fixed))
    for a in rng.choice(free, 3, replace=False):
        e = jnp.zeros_like(particles.r0).at[a, 0].set(h)
        fd = (j_of(links.ell, particles.r0 + e) - j_of(links.ell, particles.r0 - e)) / (2 * h)
        np.testing.assert_allclose(g_r0[a, 0], fd, rtol=1e-5, atol=1e-9)


@pytest.fixture(scope="module")
def nodule_layer():
    """The small layer with a contracted disc (rest lengths halved inside r < 2.5, all
    soft-core pairs listed): a dense, stiff nodule next to a sparse layer."""
    from jaxnodule.internal import Pairs

    particles, links = small_layer(seed=3)
    r = np.asarray(particles.r)
    mid = np.linalg.norm(r - 5.0, axis=1) < 2.5
    inside = mid[np.asarray(links.i)] & mid[np.asarray(links.j)]
    links = links._replace(ell=jnp.where(jnp.asarray(inside), links.ell * 0.5, links.ell * 0.95))
    ii, jj = np.triu_indices(r.shape[0], 1)
    pairs = Pairs(jnp.asarray(ii, dtype=jnp.int32), jnp.asarray(jj, dtype=jnp.int32))
    return particles, links, pairs


def test_preconditioning_changes_the_path_not_the_equilibrium(nodule_layer):
    """Jacobi-preconditioned and plain CG reach the same equilibrium (within the 1e-8
    residual over the smallest stiffness ~k0), the preconditioned one with fewer
    evaluations, cold and warm-started after one link change (measured 53 vs 62 and
    42 vs 51 here; on the default scene's 16 h layer 85 vs 127)."""
    particles, links, pairs = nodule_layer
    p, mech = Params(), Mechanisms()
    res = {}
    for pc in (False, True):
        solver = NewtonCG(precondition=pc)
        out, cold = equilibrate(particles, links, p, mech, neighbors=pairs, solver=solver)
        changed = links._replace(ell=links.ell.at[7].multiply(0.8))
        _, warm = equilibrate(out, changed, p, mech, neighbors=pairs, solver=solver)
        assert bool(cold.converged) and bool(warm.converged)
        res[pc] = (out, int(cold.evaluations), int(warm.evaluations))
    np.testing.assert_allclose(res[True][0].r, res[False][0].r, atol=1e-8 / p.k0)
    np.testing.assert_allclose(res[True][0].phi, res[False][0].phi, atol=1e-8 / p.g0)
    assert res[True][1] < res[False][1] and res[True][2] < res[False][2], res


def test_diagonal_estimate_tracks_the_hessian_and_lowers_its_condition_number(nodule_layer):
    """The estimate is within a factor [0.5, 3] of the exact Hessian diagonal (measured
    1.0–1.8: it counts each link's full k where one direction sees k n_x² plus a smaller
    geometric part), and scaling by it lowers the condition number of the free-particle
    Hessian by more than 25 % (measured 16.5 -> 10.6)."""
    from jaxnodule.internal import diagonal_estimate

    particles, links, pairs = nodule_layer
    p, mech = Params(), Mechanisms()
    base, _ = equilibrate(particles, links, p, mech, neighbors=pairs)
    x = pack(base.r, base.phi)
    energy = energy_fn(mech)
    h = jax.hessian(lambda y: energy(y.reshape(-1, 3), base, links, p, pairs))(x.reshape(-1))
    free = np.repeat(~np.asarray(base.fixed), 3)
    h = np.asarray(h)[np.ix_(free, free)]
    d = np.asarray(diagonal_estimate(mech)(x, base, links, p, pairs)).reshape(-1)[free]
    ratio = d / np.diag(h)
    assert ratio.min() > 0.5 and ratio.max() < 3.0, (ratio.min(), ratio.max())
    # The (N, K) neighbour-row form of the soft core (each pair in both rows) gives the
    # same estimate as the pair list. A core of 0.9 d0 makes pairs overlap here (at
    # 0.5 d0 none do at this equilibrium), so the soft-core term is really compared.
    n = x.shape[0]
    rows = jnp.asarray(np.array([[j for j in range(n) if j != i] for i in range(n)], np.int32))
    big = p._replace(d_core=0.9)
    d_pairs = diagonal_estimate(mech)(x, base, links, big, pairs)
    no_core = diagonal_estimate(mech._replace(repulsion=False))(x, base, links, big, pairs)
    assert np.sum(np.asarray(d_pairs - no_core)[:, 0] > 0) >= 10
    np.testing.assert_allclose(diagonal_estimate(mech)(x, base, links, big, rows), d_pairs)
    w = np.linalg.eigvalsh(h)
    wp = np.linalg.eigvalsh(h / np.sqrt(np.outer(d, d)))
    assert w[0] > 0 and wp[-1] / wp[0] < 0.75 * (w[-1] / w[0]), (w[-1] / w[0], wp[-1] / wp[0])


@pytest.mark.parametrize("products", ["jvp", "linearize"])
def test_newton_products_are_the_dense_hessian_times_v(layer, products):
    # The products CG multiplies by, against jax.hessian of the same energy (dense; it
    # goes through neither product form, and the closed-form gradient it differentiates
    # is checked against finite differences in test_gradients.py). Catches a jvp at a
    # point other than x (x * 1.001 was tried: it leaves the solve's counts and result
    # unchanged, since the gradient is exact, so only a direct comparison sees it).
    particles, links = layer
    p = Params()
    links = links._replace(ell=links.ell * 0.9)
    energy = energy_fn(MECH)
    x = pack(particles.r, particles.phi)

    def fun(y):
        return energy(y, particles, links, p)

    _, hvp = NewtonCG(products=products).linearise(fun, x)
    v = jax.random.normal(jax.random.PRNGKey(2), x.shape, x.dtype)
    dense = jax.hessian(fun)(x).reshape(x.size, x.size)
    np.testing.assert_allclose(
        np.asarray(hvp(v)).ravel(), np.asarray(dense @ v.ravel()), rtol=0, atol=1e-10
    )
