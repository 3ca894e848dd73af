"""The LU preconditioner (``NewtonCG(preconditioner="lu")``, jaxnodule/_core/_factor.py).

What can go wrong, and the check that catches it:

* the factorised matrix is not the operator CG sees (a missing block type, the held
  rows not replaced by the identity): compared entry by entry with ``jax.hessian`` of
  the restricted energy, written here from ``energy_fn``;
* the factor is not used (the solve silently keeps the Jacobi scaling): the solve must
  reach the same equilibrium in under 0.6 times the evaluations (the mutant: 1.0);
* a non-SPD matrix is used as a CG preconditioner: it must get token 0 and the Jacobi
  scaling;
* a run whose host memo is lost (a resumed run in a new process) takes a different
  path: a run with the memo cleared after every chunk must equal an uninterrupted run
  bit for bit (``ensure_factor`` rebuilding nothing fails it);
* the preconditioner changes the model: the same seed must give the same events and
  the same positions to solver tolerance as the Jacobi run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from _layers import squeezed_layer

import jaxnodule as jn
from jaxnodule import internal as jni
from jaxnodule.internal import SimConfig, energy_fn, equilibrate, pack

jax.config.update("jax_enable_x64", True)

LU = jn.NewtonCG(preconditioner="lu")


@pytest.fixture(scope="module")
def layer():
    """A squeezed layer: overlapping soft cores, stretched links, rotated cells."""
    particles, links, pairs = squeezed_layer()
    n = particles.r.shape[0]
    assert 0 < int(np.sum(particles.fixed)) < n  # some held rows: the restriction matters
    return particles, links, jn.Params(), pairs


def _coo_dense(rows, cols, vals, n):
    return sp.coo_matrix((np.asarray(vals), (np.asarray(rows), np.asarray(cols))), (n, n)).toarray()


def test_factorised_matrix_is_the_hessian_of_the_restricted_energy(layer):
    particles, links, params, pairs = layer
    mech = jn.Mechanisms()
    x = pack(particles.r, particles.phi)
    n = x.shape[0]
    free = ~particles.fixed
    mask = free[:, None].astype(x.dtype)
    e = energy_fn(mech)

    def restricted(y):  # the minimiser's function: held rows read from x
        return e(mask * y + (1 - mask) * x, particles, links, params, pairs)

    want = np.array(jax.hessian(restricted)(x).reshape(3 * n, 3 * n))
    held = np.repeat(~np.asarray(free), 3)
    want[held, held] = 1.0  # the identity on held rows, as CG's operator has
    h = jni.hessian_blocks(mech)(x, particles, links, params, pairs)
    got = _coo_dense(*jni.restricted_coo(h, free), 3 * n)
    scale = np.max(np.abs(want))
    np.testing.assert_allclose(got, want, atol=1e-12 * scale, rtol=0)
    assert np.max(np.abs(want - want.T)) <= 1e-12 * scale


def test_lu_solve_reaches_the_jacobi_equilibrium_in_fewer_evaluations(layer):
    particles, links, params, pairs = layer
    mech = jn.Mechanisms()

    @jax.jit
    def jacobi(p, lk):
        return equilibrate(p, lk, params, mech, pairs, jn.NewtonCG())

    @jax.jit
    def lu(p, lk, tok):
        return equilibrate(p, lk, params, mech, pairs, LU, lu=tok)

    # as in the loop: the factor of an earlier equilibrium, then rest lengths change
    p0, _ = jacobi(particles, links)
    h = jni.hessian_blocks(mech)(pack(p0.r, p0.phi), p0, links, params, pairs)
    tok = jni.factorise(jnp.zeros((), jnp.int32), *jni.restricted_coo(h, ~p0.fixed))
    assert int(tok) != 0
    xi = jax.random.normal(jax.random.PRNGKey(2), links.ell.shape)
    moved = links._replace(ell=links.ell * (1 + 0.01 * xi))
    pj, ij = jacobi(p0, moved)
    pl, il = lu(p0, moved, tok)
    assert bool(ij.converged) and bool(il.converged)
    g = jax.grad(energy_fn(mech))(pack(pl.r, pl.phi), pl, moved, params, pairs)
    assert float(jnp.max(jnp.abs(g[~np.asarray(pl.fixed)]))) <= 1e-8
    assert float(jnp.max(jnp.abs(pl.r - p0.r))) > 1e-3  # the solve had work to do
    np.testing.assert_allclose(pl.r, pj.r, atol=1e-7)  # the same minimum
    assert int(il.evaluations) < 0.6 * int(ij.evaluations), (il.evaluations, ij.evaluations)


def test_a_matrix_that_is_not_spd_gets_token_zero_and_the_jacobi_scaling():
    n = 4
    d = jnp.arange(3 * n, dtype=jnp.int32)
    vals = jnp.ones((3 * n,)).at[5].set(-2.0)
    assert int(jni.factorise(jnp.zeros((), jnp.int32), d, d, vals)) == 0
    v = jnp.arange(3.0 * n).reshape(n, 3)
    inv = jnp.full((n, 3), 0.5)
    np.testing.assert_array_equal(jni.apply_factor(jnp.zeros((), jnp.int32), v, inv), 0.5 * v)


def test_a_bad_preconditioner_name_is_an_error_naming_the_choices(layer):
    particles, links, params, pairs = layer
    with pytest.raises(ValueError, match="preconditioner='ilu'.*'jacobi'.*'lu'"):
        equilibrate(
            particles, links, params, jn.Mechanisms(), pairs, jn.NewtonCG(preconditioner="ilu")
        )


CFG = SimConfig(box=10.0, solver=LU)


@pytest.fixture(scope="module")
def lu_run():
    # the same chunking as the memo test below, so that both share one compiled loop
    return jn.simulate(jn.Params(), seed=3, n=100, t_end_h=1.0, config=CFG, chunk_frames=2)


def test_lu_run_is_bit_for_bit_when_the_host_memo_is_lost_between_chunks(lu_run):
    misses = jni.factor_misses()
    cut = jn.simulate(
        jn.Params(),
        seed=3,
        n=100,
        t_end_h=1.0,
        config=CFG,
        chunk_frames=2,
        on_chunk=lambda frames, carry: jni.clear_memo(),
    )
    for name in jni.Frames._fields:
        np.testing.assert_array_equal(
            getattr(cut.frames, name), getattr(lu_run.frames, name), err_msg=name
        )
    assert jni.factor_misses() == misses  # every solve found its factor
    c = lu_run.final.counters
    assert int(c.removals + c.insertions) > 20  # the run did something


def test_lu_run_has_the_events_and_positions_of_the_jacobi_run(lu_run):
    jac = jn.simulate(
        jn.Params(), seed=3, n=100, t_end_h=1.0, config=CFG._replace(solver=jn.NewtonCG())
    )
    a, b = lu_run.final.counters, jac.final.counters
    assert (int(a.removals), int(a.insertions)) == (int(b.removals), int(b.insertions))
    np.testing.assert_array_equal(lu_run.frames.active, jac.frames.active)
    np.testing.assert_allclose(lu_run.frames.r, jac.frames.r, atol=1e-6)
    assert float(jnp.max(lu_run.frames.residual)) <= 1e-8
    # the factor was used: far fewer evaluations per solve
    per = [int(c.solver_evaluations) / int(c.solves) for c in (a, b)]
    assert per[0] < 0.6 * per[1], per
