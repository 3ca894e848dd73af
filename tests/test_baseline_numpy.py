"""The plain NumPy/SciPy baseline (jaxnodule.internal.baseline_numpy) implements the same model.

What these tests are for: ``jaxnodule bench`` quotes exact mode's speed against this
baseline, and a speed ratio means something only if both run the same model. So the
rules are compared with their JAX twins on purpose. Agreement here is *not* evidence that
either is the paper's model: the baseline was written from the same reading of the paper,
so a misreading would be in both. That evidence comes from the tests that hold the code
against the paper's equations typed out independently (``test_rule_kernels.py``,
``test_mechanics.py::test_forces_and_torques_match_the_papers_formulas_on_a_random_layer``,
``test_rules.py``'s counts against rates from the saved frames; docs/testing.md). The one
independent part is the mechanics: the baseline's gradient is written out by hand, not
differentiated, and it is checked against central differences of its own energy.

Checks: the hand-written gradient against central finite differences and against
``jax.grad`` of :func:`jaxnodule.energy_fn`; the equilibrium residual; the rules against
their JAX twins; the initial links against the Delaunay candidates; and event bookkeeping
of a short run.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def bl():
    from jaxnodule.internal import baseline_numpy

    return baseline_numpy


def _random_state(bl, seed=3):
    """12 particles with stretched, compressed and bent links, and core overlaps."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(4), np.arange(3), indexing="ij"), -1).reshape(-1, 2)
    r = 0.9 * g + 0.15 * rng.standard_normal(g.shape)
    r[1] = r[0] + [0.3, 0.1]  # core overlaps (d < d_core = 0.5)
    r[5] = r[4] + [0.05, -0.35]
    n = r.shape[0]
    li, lj = [], []
    for a in range(n):
        for b in range(a + 1, n):
            if np.linalg.norm(r[b] - r[a]) < 1.4:
                li.append(a)
                lj.append(b)
    li, lj = np.array(li), np.array(lj)
    m = li.size
    d = np.linalg.norm(r[lj] - r[li], axis=1)
    ang = np.arctan2(*(r[lj] - r[li]).T[::-1])
    phi = 0.3 * rng.standard_normal(n)
    st = bl.NPState(
        r=r,
        phi=phi,
        r0=r + 0.1 * rng.standard_normal(r.shape),
        phi0=phi + 0.2 * rng.standard_normal(n),
        fixed=np.zeros(n, bool),
        li=li,
        lj=lj,
        ell=d * rng.uniform(0.7, 1.3, m),  # stretched and compressed
        thi=ang - phi[li] + 0.4 * rng.standard_normal(m),  # bent
        thj=ang + np.pi - phi[lj] + 0.4 * rng.standard_normal(m),
    )
    return st


def _pairs_away_from_kink(bl, st, p, h):
    pairs = bl.repulsion_pairs(st.r, p["d_core"] + bl.SKIN)
    dd = np.linalg.norm(st.r[pairs[:, 1]] - st.r[pairs[:, 0]], axis=1)
    assert np.min(np.abs(dd - p["d_core"])) > 10 * h  # FD never straddles the kink
    assert np.sum(dd < p["d_core"]) >= 2
    return pairs


def test_gradient_matches_finite_differences(bl):
    p = bl.as_param_dict()
    st = _random_state(bl)
    x = np.column_stack([st.r, st.phi])
    h = 1e-5
    pairs = _pairs_away_from_kink(bl, st, p, h)
    e, g = bl.energy_and_grad(x, st, p, pairs)
    assert e > 0
    fd = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += h
        xm[idx] -= h
        fd[idx] = (bl.energy(xp, st, p, pairs) - bl.energy(xm, st, p, pairs)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(g)))
    # every term contributes (the test state is not accidentally trivial)
    assert np.max(np.abs(g)) > 1.0


def test_energy_and_gradient_match_jax(bl):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxnodule as jn

    p = bl.as_param_dict()
    st = _random_state(bl, seed=5)
    n, m = st.n, st.n_links
    x = np.column_stack([st.r, st.phi])
    pairs = bl.repulsion_pairs(st.r, 10.0)  # all pairs
    e, g = bl.energy_and_grad(x, st, p, pairs)
    # the longdouble line-search energy is the same function
    assert abs(float(bl.energy_longdouble(x, st, p, pairs)) - e) < 1e-12 * max(1.0, e)

    particles = jn.Particles(
        jnp.asarray(st.r),
        jnp.asarray(st.phi),
        jnp.asarray(st.r0),
        jnp.asarray(st.phi0),
        jnp.asarray(st.fixed),
    )
    links = jn.Links(
        jnp.asarray(st.li, jnp.int32),
        jnp.asarray(st.lj, jnp.int32),
        jnp.asarray(st.ell),
        jnp.asarray(st.thi),
        jnp.asarray(st.thj),
        jnp.ones(m, bool),
    )
    nbrs = jnp.asarray([[k for k in range(n) if k != i] for i in range(n)], jnp.int32)
    energy = jn.energy_fn(jn.Mechanisms())
    ej, gj = jax.jit(jax.value_and_grad(energy))(
        jnp.asarray(x), particles, links, jn.Params(), nbrs
    )
    assert abs(float(ej) - e) < 1e-12 * max(1.0, e)
    np.testing.assert_allclose(g, np.asarray(gj), rtol=1e-10, atol=1e-12)


def test_default_params_match_jaxnodule(bl):
    import jaxnodule as jn

    assert bl.as_param_dict() == {k: float(v) for k, v in jn.Params()._asdict().items()}
    assert set(bl.PARAM_NAMES) == set(jn.Params._fields)


def test_equilibrium_residual(bl):
    p = bl.as_param_dict()
    st = _random_state(bl)
    st.fixed[[0, 11]] = True
    r_fixed = st.r[[0, 11]].copy()
    info = bl.equilibrate(st, p)
    assert info["residual"] <= 1e-7
    assert info["nit"] > 5
    # independent check of the residual on the free rows; fixed rows did not move
    x = np.column_stack([st.r, st.phi])
    _, g = bl.energy_and_grad(x, st, p, bl.repulsion_pairs(st.r, p["d_core"]))
    assert np.max(np.abs(g[~st.fixed])) <= 1e-7
    np.testing.assert_array_equal(st.r[[0, 11]], r_fixed)
    # the extended-precision line search reaches the JAX tolerance
    st2 = _random_state(bl)
    info2 = bl.equilibrate(st2, p, precise_energy=True)
    assert info2["residual"] <= 1e-8


def test_rules_match_jax(bl):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxnodule as jn
    from jaxnodule.internal import adapt_rest_lengths, drift_anchors

    rng = np.random.default_rng(0)
    p = bl.as_param_dict()
    d = rng.uniform(0.5, 2.0, 50)
    ell = d + rng.uniform(-0.6, 0.6, 50)
    for dt in (0.0, 0.01, 0.7, 5.0):
        np.testing.assert_allclose(
            bl.adapt_rest_lengths(ell, d, p, dt),
            np.asarray(adapt_rest_lengths(jnp.asarray(ell), jnp.asarray(d), jn.Params(), dt)),
            rtol=1e-13,
            atol=1e-14,
        )
    st = _random_state(bl)
    pj = jn.Particles(*(jnp.asarray(a) for a in (st.r, st.phi, st.r0, st.phi0, st.fixed)))
    pj = drift_anchors(pj, jn.Params(), 0.3)
    bl.drift_anchors(st, p, 0.3)
    np.testing.assert_allclose(st.r0, np.asarray(pj.r0), rtol=1e-13)
    np.testing.assert_allclose(st.phi0, np.asarray(pj.phi0), rtol=1e-13, atol=1e-15)
    r = rng.uniform(0, 20, (400, 2))
    assert bl.density_std(r, 20.0) == pytest.approx(float(jn.density_std(jnp.asarray(r), 20.0)))


def test_numpy_initial_state_is_stress_free(bl):
    p = bl.as_param_dict()
    st = bl.initial_state_numpy(seed=1, n=36, box=7.0)
    assert np.all(st.li < st.lj) and st.n_links > 36
    assert 0 < st.fixed.sum() < 36
    x = np.column_stack([st.r, st.phi])
    _, g = bl.energy_and_grad(x, st, p, bl.repulsion_pairs(st.r, p["d_core"]))
    assert np.max(np.abs(g)) < 1e-12


@pytest.mark.slow  # ~8 s: compiles jaxnodule.init_state
def test_initial_state_matches_jaxnodule(bl):
    """Scipy Delaunay candidates (d < d_max) are exactly jaxnodule's initial links."""
    a = bl.initial_state(seed=1, n=36, box=7.0)
    b = bl.initial_state_numpy(seed=1, n=36, box=7.0)
    np.testing.assert_array_equal(a.r, b.r)
    np.testing.assert_array_equal(a.fixed, b.fixed)
    assert np.all(a.li < a.lj)

    def table(st):
        keys = zip(st.li.tolist(), st.lj.tolist(), strict=True)
        return dict(zip(keys, zip(st.ell, st.thi, st.thj, strict=True), strict=True))

    la, lb = table(a), table(b)
    assert la.keys() == lb.keys()
    for key, va in la.items():
        np.testing.assert_allclose(va, lb[key], rtol=1e-12, atol=1e-12)


def test_short_run_bookkeeping(bl):
    out = bl.run_baseline(seed=0, n=36, box=7.0, t_end=2.0, init="numpy")
    fr = out["frames"]
    np.testing.assert_allclose(fr["t"], [0.0, 1.0, 2.0])
    assert np.all(np.isfinite(fr["S"])) and np.all(fr["S"] >= 0)
    assert out["links_final"] == out["links_initial"] + out["insertions"] - out["removals"]
    np.testing.assert_array_equal(
        fr["n_links"], out["links_initial"] + fr["insertions"] - fr["removals"]
    )
    assert out["n_events"] == out["removals"] + out["insertions"] > 0
    assert out["n_steps"] == out["n_events"] + out["refreshes"]
    assert out["refreshes"] >= 2  # each frame time cuts one step
    assert np.all(np.diff(fr["removals"]) >= 0) and np.all(np.diff(fr["insertions"]) >= 0)
    assert out["max_residual"] <= 1e-6
    assert np.all(out["final"].ell >= 0.1)
    for key in (
        "wall_s",
        "events_per_s",
        "solve_ms_mean",
        "solve_ms_median",
        "lbfgs_iter_mean",
        "eval_ms_mean",
        "frac_energy_grad",
        "delaunay_ms_per_event",
    ):
        assert np.isfinite(out[key]) and out[key] >= 0


def test_a_run_continues_from_its_final_state(bl):
    # A segment of a run, started from an earlier call's final state, must begin at that
    # state's frame time, count only its own events and keep the link bookkeeping: the
    # interleaved benchmark times the baseline this way. Catches a continuation that
    # restarts the frame counter at 1 (its loop would end at once, or re-save t = 1).
    first = bl.run_baseline(seed=0, n=36, box=7.0, t_end=2.0, init="numpy")
    st = first["final"]
    second = bl.run_baseline(seed=1, n=36, box=7.0, t_end=4.0, state=st)
    fr = second["frames"]
    np.testing.assert_allclose(fr["t"], [2.0, 3.0, 4.0])
    # its counts start at its own first frame and add up to its own events
    assert fr["removals"][0] == fr["insertions"][0] == 0
    assert second["n_events"] == fr["removals"][-1] + fr["insertions"][-1] > 0
    assert second["n_steps"] == second["n_events"] + second["refreshes"]
    assert second["refreshes"] == 2  # the frames at t = 3 and 4 cut one step each
    assert second["max_residual"] <= 1e-6
    st_off = st.copy()
    st_off.t = 2.5
    with pytest.raises(ValueError, match="frame time"):
        bl.run_baseline(seed=1, n=36, box=7.0, t_end=4.0, state=st_off)
    with pytest.raises(ValueError, match="later t_end"):
        bl.run_baseline(seed=1, n=36, box=7.0, t_end=1.0, state=st)
