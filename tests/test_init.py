"""The paper's initial condition: random packing, stress-free links, fixed boundary band."""

import numpy as np
import pytest
from _layers import scipy_pairs

from jaxnodule import Mechanisms, PackingError, Params, forces_and_torques, init_state, pack
from jaxnodule.internal import default_capacity, energy_fn, random_packing


def test_packing_respects_d_min_box_and_seed():
    a = random_packing(400, 20.0, 0.8, seed=7)
    b = random_packing(400, 20.0, 0.8, seed=7)
    c = random_packing(400, 20.0, 0.8, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.min() >= 0 and a.max() <= 20.0
    d = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(400) * 99
    assert d.min() >= 0.8
    # statistically uniform: each quadrant holds ~N/4 (binomial, |Z| < 4)
    q = np.bincount((a[:, 0] > 10) * 2 + (a[:, 1] > 10), minlength=4)
    assert np.all(np.abs(q - 100) < 4 * np.sqrt(400 * 0.25 * 0.75))


def test_impossible_density_gives_a_clear_error_quickly():
    with pytest.raises(PackingError, match="jamming.*N <= 435"):
        random_packing(800, 20.0, 0.8, seed=0)
    # near jamming RSA slows down; an attempt budget stops it instead of looping forever.
    # The same layer (coverage 0.503, under jamming) packs with the default budget, so the
    # error below comes from the budget alone.
    assert random_packing(400, 20.0, 0.8, seed=0).shape == (400, 2)
    with pytest.raises(PackingError, match="did not finish"):
        random_packing(400, 20.0, 0.8, seed=0, max_attempts_per_particle=3)
    with pytest.raises(PackingError, match="N=0"):
        random_packing(0, 10.0, 1.0, seed=0)


def test_initial_state_is_stress_free_and_linked_like_the_paper():
    p = Params()
    st = init_state(seed=4, n=400, box=20.0, params=p)
    r = np.asarray(st.particles.r)
    act = np.asarray(st.links.active)
    pairs = {(int(i), int(j)) for i, j in zip(st.links.i[act], st.links.j[act], strict=True)}
    expected = {tuple(map(int, e)) for e in scipy_pairs(r, p.d_max)}
    assert pairs == expected  # Voronoi neighbours closer than d_max
    assert st.links.i.shape[0] == default_capacity(400) >= 3 * 400 - 6
    f, m = forces_and_torques(
        energy_fn(Mechanisms(repulsion=False)),
        pack(st.particles.r, st.particles.phi),
        st.particles,
        st.links,
        p,
    )
    assert np.abs(np.asarray(f)).max() < 1e-12
    assert np.abs(np.asarray(m)).max() < 1e-12
    # fixed band: exactly the particles closer than fixed_band to the perimeter
    edge = np.minimum(np.minimum(r[:, 0], 20 - r[:, 0]), np.minimum(r[:, 1], 20 - r[:, 1]))
    np.testing.assert_array_equal(np.asarray(st.particles.fixed), edge < p.fixed_band)
    np.testing.assert_array_equal(st.particles.r0, st.particles.r)


def test_bad_parameters_and_capacity_are_rejected_with_names():
    with pytest.raises(ValueError, match="parameter k=-1.0"):
        init_state(0, n=50, box=10.0, params=Params(k=-1.0))
    with pytest.raises(ValueError, match="parameter alpha=nan"):
        init_state(0, n=50, box=10.0, params=Params(alpha=float("nan")))
    with pytest.raises(ValueError, match="capacity=10 link slots is too small"):
        init_state(0, n=50, box=10.0, capacity=10)


def test_dense_packing_the_certified_kernel_cannot_settle_gets_complete_links():
    """At 1.5 cells per d0² (seed 4) the certified kernel's witnesses leave rows uncertain;
    init_state then settles the layer with the exact completion, and its links are exactly
    scipy's Delaunay edges shorter than d_max. Catches: the fallback removed (init_state
    raises GeometryError), or an incomplete list accepted."""
    import jax.numpy as jnp
    from scipy.spatial import Delaunay

    import jaxnodule as jn

    p = jn.Params(d_min=0.653)
    n, box = 400, 16.33
    r = jn.random_packing(n, box, p.d_min, 4)
    assert bool(jn.certified_delaunay_pairs(jnp.asarray(r), p.d_max).insufficient_witnesses)
    st = jn.init_state(4, n, box, p)
    act = np.asarray(st.links.active)
    got = {
        (min(a, b), max(a, b))
        for a, b in zip(np.asarray(st.links.i)[act], np.asarray(st.links.j)[act], strict=True)
    }
    tri = Delaunay(r).simplices
    want = set()
    for s in tri:
        for a, b in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2])):
            a, b = sorted((int(a), int(b)))
            if np.linalg.norm(r[a] - r[b]) < p.d_max:
                want.add((a, b))
    assert got == want
