"""Whole-model runs: volume exclusion over 16 h, long links, ensembles via vmap."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_rules import QUIET, pair_state

from jaxnodule import (
    PER_HOUR,
    Params,
    SimConfig,
    init_ensemble,
    init_state,
    simulate,
    simulate_ensemble,
)


@pytest.mark.slow
def test_sixteen_hours_at_default_parameters_keep_every_pair_apart():
    """The printed rules alone collapse linked pairs within hours; the soft core and the
    rest-length floor must keep every pair apart and every rest length physical.

    N = 100 at the paper's density in L = 10 with a 0.35 d0 fixed band fixes 21 % of the
    particles (18–23 % over seeds 0–3), as at paper size (N = 400, L = 20, 1 d0 band:
    21–23 %), where the N = 64, L = 8 layer with the 1 d0 band fixes 47–50 %. Every other
    parameter is default.
    """
    p = Params(fixed_band=0.35)
    box, n = 10.0, 100
    state = init_state(2, n=n, box=box, params=p)
    fixed = float(np.mean(np.asarray(state.particles.fixed)))
    assert 0.16 < fixed < 0.26, fixed
    traj = simulate(p, state, t_end_h=16.0, config=SimConfig(box=box, save_every=8.0))
    f = traj.frames
    assert f.t[-1] == 96.0
    r = f.r
    d = np.linalg.norm(r[:, :, None, :] - r[:, None, :, :], axis=-1)
    d[:, np.arange(n), np.arange(n)] = np.inf
    assert d.min() > 0.5 * p.d_core, d.min()
    # rest lengths: tension = k (d − ℓ) ⇒ ℓ = d − F/k ≥ ell_min on active links
    li, lj, act = f.link_i, f.link_j, f.active
    dl = np.linalg.norm(
        np.take_along_axis(r, li[..., None], 1) - np.take_along_axis(r, lj[..., None], 1), axis=-1
    )
    ell = dl - f.tension / p.k
    assert ell[act].min() >= p.ell_min - 1e-12
    assert f.residual.max() <= 1e-8
    assert int(traj.final.counters.removals) > 200  # the layer really remodelled
    assert f.S[-1] > 1.5 * f.S[0]  # and contracted into denser patches


def test_links_beyond_d_max_persist_and_keep_their_tension():
    """Choice: only the Bell rule removes links; d_max limits where new links form."""
    p = Params()
    state, box = pair_state(np.array([3.0, 1.0]), ells=np.array([2.9, 0.95]))
    cfg = SimConfig(box=box, mechanisms=QUIET._replace(insertion=True), save_every=5.0)
    traj = simulate(p, state, t_end_h=10.0 / PER_HOUR, config=cfg)
    f = traj.frames
    assert np.all(f.active[:, :2])
    np.testing.assert_allclose(f.tension[-1, :2], [p.k * 0.1, p.k * 0.05], rtol=1e-12)


def test_ensemble_via_vmap_matches_individual_runs():
    """A sharded ensemble (2 forced host devices, see conftest; B = 3 is padded to 4)
    equals the individual runs, and batches parameters."""
    import jax

    assert jax.device_count() == 2, "conftest forces 2 host devices"
    p = Params()
    box, seeds = 8.0, [11, 12, 13]
    cfg = SimConfig(box=box, save_every=2.0)
    states = init_ensemble(seeds, n=64, box=box, params=p)
    batch = simulate_ensemble(p, states, t_end_h=4.0 / PER_HOUR, config=cfg, devices="all")
    assert batch.frames.r.shape[0] == 3
    assert len(batch.final.state.particles.r.sharding.device_set) == 2
    for b, s in enumerate(seeds):
        single = simulate(
            p, init_state(s, n=64, box=box, params=p), t_end_h=4.0 / PER_HOUR, config=cfg
        )
        np.testing.assert_array_equal(batch.frames.active[b], single.frames.active)
        np.testing.assert_array_equal(batch.frames.removals[b], single.frames.removals)
        np.testing.assert_allclose(batch.frames.r[b], single.frames.r, atol=1e-9)
    # parameters can be batched too: different physics from the same layer, and (B = 4, the
    # padded size above) the same executable
    pb = p._replace(F_star=jnp.array([1.0, 4.0, 1.0, 4.0]))
    four = simulate_ensemble(
        pb,
        init_ensemble([11] * 4, n=64, box=box, params=p),
        t_end_h=4.0 / PER_HOUR,
        config=cfg,
        devices="all",
    )
    assert not np.allclose(four.frames.tension[0, -1], four.frames.tension[1, -1])
    np.testing.assert_array_equal(four.frames.r[0], four.frames.r[2])


def test_linked_lookup_by_sorted_keys_matches_all_pairs_comparison():
    """`_linked` (sort + binary search, O((E + M) log M)) against the O(E M) comparison,
    with links stored in either orientation and inactive slots holding stale pairs."""
    from jaxnodule.internal import Links, _linked

    rng = np.random.default_rng(3)
    n, m, e = 60, 90, 200
    li = rng.integers(0, n, m)
    lj = (li + rng.integers(1, n, m)) % n  # never a self pair; either orientation
    active = rng.random(m) < 0.7
    links = Links(
        i=jnp.asarray(li, jnp.int32),
        j=jnp.asarray(lj, jnp.int32),
        ell=jnp.ones(m),
        theta_i=jnp.zeros(m),
        theta_j=jnp.zeros(m),
        active=jnp.asarray(active),
    )
    # half of the queries are (active or inactive) link pairs, half random pairs
    pick = rng.integers(0, m, e // 2)
    qa = np.concatenate([np.minimum(li, lj)[pick], rng.integers(0, n - 1, e // 2)])
    qb = np.concatenate([np.maximum(li, lj)[pick], rng.integers(0, n, e // 2)])
    qb = np.where(qb <= qa, qa + 1, qb)
    got = np.asarray(_linked(jnp.asarray(qa, jnp.int32), jnp.asarray(qb, jnp.int32), links, n))
    lo, hi = np.minimum(li, lj), np.maximum(li, lj)
    want = np.array([np.any(active & (lo == a) & (hi == b)) for a, b in zip(qa, qb, strict=True)])
    assert want.sum() > 20 and (~want).sum() > 20
    np.testing.assert_array_equal(got, want)
