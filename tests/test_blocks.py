"""The block preconditioner (``NewtonCG(preconditioner="blocks")``, jaxnodule/_core/_blocks.py).

References, none of them the code under test:

* the Z-order curve, written here bit by bit in Python;
* the block inverse, from the dense matrix (SciPy COO, duplicates summed) and NumPy's
  solve on each group's rows and columns, groups cut from the Python Z-order;
* the Jacobi-scaled solve and run, which the preconditioner must not change beyond the
  solver tolerance.

Mutants run against these tests, each failing at least one: the gather back through
the particle order instead of the slots (``y[perm[:n]]`` for ``y[slot]``); the x and y
bits swapped in the Morton code; the positive-definite check removed (an indefinite
block inverted as it is); the blocks never built in a run (the Jacobi scaling
throughout).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from _layers import squeezed_layer

import jaxnodule as jn
import jaxnodule.internal as jni
from jaxnodule.internal import SimConfig, equilibrate, pack

jax.config.update("jax_enable_x64", True)


def _z_code(qx: int, qy: int) -> int:
    code = 0
    for b in range(16):
        code |= ((qx >> b) & 1) << (2 * b) | ((qy >> b) & 1) << (2 * b + 1)
    return code


def test_morton_order_is_the_z_curve():
    rng = np.random.default_rng(1)
    r = rng.uniform(-3.0, 5.0, (300, 2))
    lo, span = r.min(0), (r.max(0) - r.min(0)).max()
    q = np.floor((r - lo) / span * 65535.0).astype(int)
    want = sorted(range(len(r)), key=lambda i: (_z_code(*q[i]), i))
    np.testing.assert_array_equal(jni.morton_order(jnp.asarray(r)), want)
    # the first four of a 2 x 2 grid: (0,0), (1,0), (0,1), (1,1)
    g = jnp.asarray([[1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(jni.morton_order(g), [3, 2, 1, 0])


def _reference(rows, cols, vals, r, m):
    """M⁻¹ as a dense matrix: the inverse of each Z-order group's diagonal block."""
    n = r.shape[0]
    a = sp.coo_matrix((vals, (rows, cols)), (3 * n, 3 * n)).toarray()
    lo, span = r.min(0), (r.max(0) - r.min(0)).max()
    q = np.floor((r - lo) / span * 65535.0).astype(int)
    order = sorted(range(n), key=lambda i: (_z_code(*q[i]), i))
    minv = np.zeros_like(a)
    for start in range(0, n, m):
        dof = np.concatenate([3 * i + np.arange(3) for i in order[start : start + m]])
        minv[np.ix_(dof, dof)] = np.linalg.inv(a[np.ix_(dof, dof)])
    return a, minv


@pytest.fixture(scope="module")
def layer():
    """The squeezed layer (overlapping soft cores, stretched links, rotated cells)."""
    particles, links, pairs = squeezed_layer()
    return particles, links, jn.Params(), pairs


@pytest.fixture(scope="module")
def relaxed(layer):
    """The squeezed layer at its equilibrium: a minimum, so every block is positive definite."""
    particles, links, params, pairs = layer
    p0, info = equilibrate(particles, links, params, jn.Mechanisms(), pairs, jn.NewtonCG())
    assert bool(info.converged)
    return p0, links, params, pairs


def _coo(layer):
    particles, links, params, pairs = layer
    mech = jn.Mechanisms()
    h = jni.hessian_blocks(mech)(pack(particles.r, particles.phi), particles, links, params, pairs)
    return jni.restricted_coo(h, ~particles.fixed)


@pytest.mark.parametrize("m", [5, 16])  # 64 cells: padded (5) and exact (16) groups
def test_the_blocks_apply_the_inverse_of_each_groups_diagonal_block(relaxed, m):
    rows, cols, vals = _coo(relaxed)
    r = relaxed[0].r
    n = r.shape[0]
    a, minv = _reference(*(np.asarray(t) for t in (rows, cols, vals)), np.asarray(r), m)
    # positive definite blocks, for the exact comparison
    assert all(np.all(np.linalg.eigvalsh(b) > 0) for b in _groups(a, minv))
    blocks = jni.build_blocks(rows, cols, vals, r, m, jnp.zeros((), jnp.int32))
    v = jax.random.normal(jax.random.PRNGKey(0), (n, 3))
    got = jni.apply_blocks(blocks, v, jnp.zeros((n, 3)))
    want = (minv @ np.asarray(v).reshape(-1)).reshape(n, 3)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    # before the first build: the Jacobi scaling it is given
    empty = jni.empty_blocks(n, m, jnp.float64)
    np.testing.assert_array_equal(jni.apply_blocks(empty, v, 0.5 * jnp.ones((n, 3))), 0.5 * v)


def _groups(a, minv):
    """The diagonal blocks of ``a`` on the groups that ``minv`` is block diagonal on."""
    seen, out = set(), []
    for i in range(a.shape[0]):
        if i in seen:
            continue
        dof = np.nonzero(minv[i])[0]
        seen.update(dof.tolist())
        out.append(a[np.ix_(dof, dof)])
    return out


def test_an_indefinite_block_gets_its_inverse_diagonal():
    n, m = 8, 4
    r = jnp.asarray([[float(i % 4), float(i // 4)] for i in range(n)])
    d = jnp.arange(3 * n, dtype=jnp.int32)
    # a coupling between dofs 0 and 3 (particles 0 and 1, one group) larger than the
    # diagonal: that group is indefinite; the other group stays diagonal and positive
    rows = jnp.concatenate([d, jnp.asarray([0, 3], jnp.int32)])
    cols = jnp.concatenate([d, jnp.asarray([3, 0], jnp.int32)])
    diag = 1.0 + jnp.arange(3 * n) / 10.0
    vals = jnp.concatenate([diag, jnp.asarray([5.0, 5.0])])
    blocks = jni.build_blocks(rows, cols, vals, r, m, jnp.zeros((), jnp.int32))
    v = jnp.ones((n, 3))
    got = np.asarray(jni.apply_blocks(blocks, v, jnp.zeros((n, 3)))).reshape(-1)
    np.testing.assert_allclose(got, 1.0 / np.asarray(diag), rtol=1e-12)
    assert np.all(np.isfinite(got))


def test_a_bad_block_size_is_an_error_naming_the_parameter():
    with pytest.raises(ValueError, match="block_size=0"):
        jni.empty_blocks(10, 0, jnp.float64)


BLOCKS = jn.NewtonCG(preconditioner="blocks", block_size=16)


def test_blocks_solve_reaches_the_jacobi_equilibrium_in_fewer_evaluations(layer):
    particles, links, params, pairs = layer
    mech = jn.Mechanisms()

    @jax.jit
    def jacobi(p, lk):
        return equilibrate(p, lk, params, mech, pairs, jn.NewtonCG())

    @jax.jit
    def blocked(p, lk, b):
        return equilibrate(p, lk, params, mech, pairs, BLOCKS, lu=b)

    p0, _ = jacobi(particles, links)
    h = jni.hessian_blocks(mech)(pack(p0.r, p0.phi), p0, links, params, pairs)
    coo = jni.restricted_coo(h, ~p0.fixed)
    b = jni.build_blocks(*coo, p0.r, 16, jnp.zeros((), jnp.int32))
    xi = jax.random.normal(jax.random.PRNGKey(2), links.ell.shape)
    moved = links._replace(ell=links.ell * (1 + 0.01 * xi))
    pj, ij = jacobi(p0, moved)
    pb, ib = blocked(p0, moved, b)
    assert bool(ij.converged) and bool(ib.converged)
    assert float(jnp.max(jnp.abs(pb.r - p0.r))) > 1e-3  # the solve had work to do
    np.testing.assert_allclose(pb.r, pj.r, atol=1e-7)  # the same minimum
    assert int(ib.evaluations) < 0.8 * int(ij.evaluations), (ib.evaluations, ij.evaluations)


def test_blocks_run_has_the_events_and_positions_of_the_jacobi_run():
    cfg = SimConfig(box=8.0)
    kw = dict(seed=4, n=64, t_end_h=1.0)
    run = jn.simulate(jn.Params(), config=cfg._replace(solver=BLOCKS), **kw)
    jac = jn.simulate(jn.Params(), config=cfg, **kw)
    a, b = run.final.counters, jac.final.counters
    assert (int(a.removals), int(a.insertions)) == (int(b.removals), int(b.insertions))
    assert int(a.removals + a.insertions) > 10  # the run did something
    np.testing.assert_array_equal(run.frames.active, jac.frames.active)
    np.testing.assert_allclose(run.frames.r, jac.frames.r, atol=1e-6)
    assert float(jnp.max(run.frames.residual)) <= 1e-8
    assert bool(run.final.factor.built)
    per = [int(c.solver_evaluations) / int(c.solves) for c in (a, b)]
    assert per[0] < 0.9 * per[1], per


def test_a_scene_can_choose_the_blocks_and_a_bad_choice_names_them():
    from jaxnodule.internal import SceneError, loads_scene, sim_config

    scene = loads_scene('[numerics]\npreconditioner = "blocks"\n')
    assert sim_config(scene).solver.preconditioner == "blocks"
    with pytest.raises(SceneError, match="jacobi.*lu.*blocks"):
        loads_scene('[numerics]\npreconditioner = "ilu"\n')
