"""Mechanics from one energy function: Hooke, bending/shear, substrate, soft core."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnodule.internal import (
    Links,
    Mechanisms,
    Pairs,
    Params,
    Particles,
    energy_fn,
    forces_and_torques,
    link_tension,
    make_links,
    pack,
)

NO_SUBSTRATE = Mechanisms(substrate=False, repulsion=False)


def two_particles(r_i, r_j, phi_i=0.0, phi_j=0.0, ell=None, theta=None):
    """A single link between particles 0 and 1; preferred directions given or stress-free."""
    r = jnp.array([r_i, r_j], dtype=float)
    phi = jnp.array([phi_i, phi_j], dtype=float)
    links, _ = make_links(r, phi, [0], [1], 1)
    if ell is not None:
        links = links._replace(ell=jnp.array([ell]))
    if theta is not None:
        links = links._replace(theta_i=jnp.array([theta[0]]), theta_j=jnp.array([theta[1]]))
    particles = Particles(r, phi, r, phi, jnp.zeros(2, bool))
    return particles, links


def random_link(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-1, 1, (2, 2)) + np.array([[0.0, 0.0], [1.2, 0.3]])
    phi = rng.uniform(-np.pi, np.pi, 2)
    particles, links = two_particles(r[0], r[1], phi[0], phi[1])
    links = links._replace(
        ell=links.ell * rng.uniform(0.7, 1.3),
        theta_i=links.theta_i + rng.uniform(-0.5, 0.5),
        theta_j=links.theta_j + rng.uniform(-0.5, 0.5),
    )
    return particles, links


def test_stretched_link_has_hooke_tension():
    p = Params(k=7.0)
    particles, links = two_particles([0.0, 0.0], [1.0, 0.0], ell=0.8)
    links = links._replace(ell=jnp.array([0.8]))
    # rotate the pair so that the link is not axis-aligned
    c, s = np.cos(0.7), np.sin(0.7)
    rot = jnp.array([[c, -s], [s, c]])
    r = particles.r @ rot.T
    particles, links = two_particles(r[0], r[1], ell=0.8)
    x = pack(particles.r, particles.phi)
    f, _ = forces_and_torques(energy_fn(NO_SUBSTRATE), x, particles, links, p)
    u = (r[1] - r[0]) / jnp.linalg.norm(r[1] - r[0])
    expected = 7.0 * (1.0 - 0.8)  # k (d − ℓ)
    # tension pulls i toward j and j toward i
    np.testing.assert_allclose(f[0], expected * u, rtol=1e-12)
    np.testing.assert_allclose(f[1], -expected * u, rtol=1e-12)
    np.testing.assert_allclose(link_tension(x, links, p.k), [expected], rtol=1e-12)


@pytest.mark.parametrize("delta", [0.05, -0.3, 1.0])
def test_single_bent_link_torque_is_g_t_cross_u(delta):
    """Eq. (Mbend): M_i = g (t_i × u_ij) for a particle rotated by δ from its link."""
    p = Params(g=2.5)
    particles, links = two_particles([0.0, 0.0], [1.0, 0.0])
    particles = particles._replace(phi=jnp.array([delta, 0.0]))
    x = pack(particles.r, particles.phi)
    _, torque = forces_and_torques(energy_fn(NO_SUBSTRATE), x, particles, links, p)
    t_i = np.array([np.cos(delta), np.sin(delta)])
    u = np.array([1.0, 0.0])
    expected = 2.5 * (t_i[0] * u[1] - t_i[1] * u[0])
    np.testing.assert_allclose(torque[0], expected, rtol=1e-12)
    np.testing.assert_allclose(torque[1], 0.0, atol=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_link_obeys_newton_third_law_and_angular_momentum(seed):
    particles, links = random_link(seed)
    x = pack(particles.r, particles.phi)
    f, m = forces_and_torques(energy_fn(NO_SUBSTRATE), x, particles, links, Params())
    assert np.abs(f).max() > 1e-3  # the link is loaded
    np.testing.assert_allclose(f[0] + f[1], 0.0, atol=1e-12)
    r = particles.r
    orbital = r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]
    np.testing.assert_allclose(jnp.sum(m) + jnp.sum(orbital), 0.0, atol=1e-12)


def test_shear_force_from_lateral_misalignment():
    """Fig. model d: a lateral offset gives torques and balancing shear forces."""
    p = Params(g=1.0, k=10.0)
    particles, links = two_particles([0.0, 0.0], [1.0, 0.0])
    particles = particles._replace(r=jnp.array([[0.0, 0.0], [1.0, 0.1]]))
    x = pack(particles.r, particles.phi)
    f, m = forces_and_torques(energy_fn(NO_SUBSTRATE), x, particles, links, p)
    d = np.hypot(1.0, 0.1)
    u = np.array([1.0, 0.1]) / d
    perp = np.array([-u[1], u[0]])
    # both ends feel torque g sin(angle) = g * 0.1/d; torque balance M_i + M_j = d * F_shear
    np.testing.assert_allclose(m, [p.g * 0.1 / d] * 2, rtol=1e-12)
    shear = np.dot(f[1], perp)
    np.testing.assert_allclose(shear * d, -(m[0] + m[1]), rtol=1e-12)


def _random_layer(seed, n=12):
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(4), np.arange(3)), -1).reshape(-1, 2)[:n]
    r = g + rng.uniform(-0.2, 0.2, g.shape)
    tri = Delaunay(r)
    e = {tuple(sorted((s[a], s[b]))) for s in tri.simplices for a, b in ((0, 1), (1, 2), (0, 2))}
    e = np.array(sorted(e))
    rj = jnp.asarray(r)
    phi = jnp.asarray(rng.uniform(-1, 1, n))
    links, _ = make_links(rj, phi, e[:, 0], e[:, 1], len(e) + 3)
    links = links._replace(
        ell=links.ell * jnp.asarray(rng.uniform(0.8, 1.2, links.ell.shape)),
        theta_i=links.theta_i + jnp.asarray(rng.uniform(-0.3, 0.3, links.ell.shape)),
    )
    r0 = rj + jnp.asarray(rng.normal(0, 0.1, r.shape))
    particles = Particles(rj, phi, r0, phi + 0.1, jnp.zeros(n, bool))
    return particles, links


def paper_forces_and_torques(r, phi, r0, phi0, links, p):
    """Forces and torques written out from the paper's equations, link by link (NumPy).

    Per link l = (i, j), d = |r_j − r_i|, u = (r_j − r_i)/d, n = ẑ × u, and preferred
    directions t_i at angle φ_i + θ_i, t_j at φ_j + θ_j:

    * eq. (Hook): F^∥ = k (d − ℓ) pulls i toward j and j toward i;
    * eq. (Mbend): M_i = g (t_i × u), M_j = g (t_j × (−u));
    * shear (Fig. model d): the pair of forces ∓(M_i + M_j)/d · n perpendicular to the
      link that balances the link's torques (angular momentum M_i + M_j + d u × F_j = 0);
    * substrate: F = −k0 (r − r⁰), M = −g0 (φ − φ⁰).

    Not the code's energy: no autodiff, and the shear force comes from the torque balance.
    """
    f = -p.k0 * (r - r0)
    m = -p.g0 * (phi - phi0)
    act = np.asarray(links.active)
    for i, j, ell, th_i, th_j in zip(
        *(np.asarray(a)[act] for a in (links.i, links.j, links.ell, links.theta_i, links.theta_j)),
        strict=True,
    ):
        dr = r[j] - r[i]
        d = np.hypot(*dr)
        u = dr / d
        n = np.array([-u[1], u[0]])
        t_i = np.array([np.cos(phi[i] + th_i), np.sin(phi[i] + th_i)])
        t_j = np.array([np.cos(phi[j] + th_j), np.sin(phi[j] + th_j)])
        m_i = p.g * (t_i[0] * u[1] - t_i[1] * u[0])
        m_j = p.g * (-t_j[0] * u[1] + t_j[1] * u[0])
        hooke = p.k * (d - ell) * u
        shear = (m_i + m_j) / d * n
        f[i] += hooke + shear
        f[j] -= hooke + shear
        m[i] += m_i
        m[j] += m_j
    return f, m


@pytest.mark.parametrize("seed", range(3))
def test_forces_and_torques_match_the_papers_formulas_on_a_random_layer(seed):
    """jax.grad of the one energy against :func:`paper_forces_and_torques` (1e-10).

    A 12-particle layer with stretched and compressed links, misaligned preferred
    directions and displaced anchors, so every term is loaded. Mutants it catches: a sign
    flip or factor in the bending energy, a bending term that ignores the link direction's
    dependence on positions (no shear forces), the substrate spring on the wrong anchor,
    θ stored absolute instead of relative to φ.
    """
    particles, links = _random_layer(seed)
    p = Params(k=7.0, g=2.5, k0=0.3, g0=0.7)
    x = pack(particles.r, particles.phi)
    f, m = forces_and_torques(energy_fn(Mechanisms(repulsion=False)), x, particles, links, p)
    want_f, want_m = paper_forces_and_torques(
        *(np.asarray(a, float) for a in particles[:4]), links, p
    )
    assert np.abs(want_f).max() > 0.1 and np.abs(want_m).max() > 0.1  # every term loaded
    np.testing.assert_allclose(np.asarray(f), want_f, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(m), want_m, rtol=1e-10, atol=1e-12)


def test_inactive_slots_contribute_nothing_and_stay_nan_free():
    particles, links = _random_layer(0)
    p = Params()
    energy = energy_fn(Mechanisms(repulsion=False))
    x = pack(particles.r, particles.phi)
    # free slots (the padding) point at particle 0 twice: a zero-length "link"
    assert not bool(links.active[-1])
    e1 = energy(x, particles, links, p)
    g1 = jax.grad(energy)(x, particles, links, p)
    dead = links._replace(ell=links.ell.at[-3:].set(123.0))
    e2 = energy(x, particles, dead, p)
    assert float(e1) == float(e2)
    assert bool(jnp.all(jnp.isfinite(g1)))
    # free slots report zero tension (observables and the Bell rule read this array)
    tension = np.asarray(link_tension(x, links, p.k))
    assert np.all(tension[~np.asarray(links.active)] == 0.0)
    assert np.all(tension[np.asarray(links.active)] != 0.0)


def test_soft_core_repels_only_inside_core():
    p = Params(k_rep=4.0, d_core=0.5)
    r = jnp.array([[0.0, 0.0], [0.3, 0.0], [5.0, 0.0]])
    phi = jnp.zeros(3)
    nbrs = jnp.array([[1, 3], [0, 3], [3, 3]])  # padded with N = 3
    links = Links(
        *(jnp.zeros((1,), t) for t in (jnp.int32, jnp.int32)),
        *(jnp.zeros(1),) * 3,
        jnp.zeros(1, bool),
    )
    particles = Particles(r, phi, r, phi, jnp.zeros(3, bool))
    mech = Mechanisms(bending=False, substrate=False, repulsion=True)
    f, _ = forces_and_torques(energy_fn(mech), pack(r, phi), particles, links, p, nbrs)
    np.testing.assert_allclose(f[0], [-4.0 * 0.2, 0.0], rtol=1e-12)  # pushed apart
    np.testing.assert_allclose(f[1], [4.0 * 0.2, 0.0], rtol=1e-12)
    np.testing.assert_allclose(f[2], 0.0, atol=0)


def _soft_core_reference(r, pairs, k_rep, d_core):
    """Energy and forces of k_rep (d_core − d)²/2 over the listed unordered pairs (NumPy):
    the pair pushes j away from i with k_rep (d_core − d) along (r_j − r_i)/d when
    d < d_core, and nothing otherwise."""
    e, f = 0.0, np.zeros_like(r)
    for i, j in pairs:
        dr = r[j] - r[i]
        d = np.hypot(*dr)
        if d < d_core:
            e += 0.5 * k_rep * (d_core - d) ** 2
            f[j] += k_rep * (d_core - d) * dr / d
            f[i] -= k_rep * (d_core - d) * dr / d
    return e, f


def test_soft_core_matches_the_formula_in_both_neighbour_forms():
    """Soft-core energy and forces against :func:`_soft_core_reference`, for the compact
    :class:`Pairs` list (what the simulation uses) and the (N, K) witness rows.

    The layer is built so that each wrong variant shows: listed pairs between d_core and
    d_core + 0.4 (a core that acts beyond d_core), padding in both forms (a padded slot
    that counts, or a constant added per masked entry), and a last particle that
    overlaps particle 0 without being listed (padding index N clamped onto particle
    N − 1 by the gather). Mutants it catches (from the cosmic-ray run): the Pairs form's
    0.5 → 1.5, overlap² → overlap·2 and overlap¹; the witness form's max(·, −1), masked
    placeholder −1, valid = (j < n) + (j ≠ i) and (j ≤ n).
    """
    rng = np.random.default_rng(3)
    n, k_rep, d_core = 7, 4.0, 0.8
    r = rng.uniform(0.0, 1.6, (n, 2))
    r[-1] = r[0] + np.array([0.3, 0.1])  # overlaps particle 0, but the pair is not listed
    dist = np.hypot(*(r[:, None] - r[None]).transpose(2, 0, 1))
    listed = [(i, j) for i in range(n) for j in range(i + 1, n) if dist[i, j] < 1.2]
    listed = [p for p in listed if p != (0, n - 1)]
    assert any(d_core < dist[p] < 1.2 for p in listed)  # beyond-core pairs are listed
    assert any(dist[p] < d_core for p in listed)  # and overlapping ones
    want_e, want_f = _soft_core_reference(r, listed, k_rep, d_core)
    assert abs(want_e) > 0.05

    p = Params(k_rep=k_rep, d_core=d_core)
    rj, phi = jnp.asarray(r), jnp.zeros(n)
    particles = Particles(rj, phi, rj, phi, jnp.zeros(n, bool))
    links = Links(*(jnp.zeros((1,), jnp.int32),) * 2, *(jnp.zeros(1),) * 3, jnp.zeros(1, bool))
    energy = energy_fn(Mechanisms(bending=False, substrate=False, repulsion=True))
    pad = 5
    pairs = Pairs(
        jnp.asarray([i for i, _ in listed] + [n] * pad),
        jnp.asarray([j for _, j in listed] + [n] * pad),
    )
    rows = [[b for a, b in listed if a == i] + [a for a, b in listed if b == i] for i in range(n)]
    kk = max(map(len, rows)) + 2
    witness = jnp.asarray([row + [n] * (kk - len(row)) for row in rows])
    x = pack(rj, phi)
    for nbrs in (pairs, witness):
        assert float(energy(x, particles, links, p, nbrs)) == pytest.approx(want_e, rel=1e-12)
        f, _ = forces_and_torques(energy, x, particles, links, p, nbrs)
        np.testing.assert_allclose(np.asarray(f), want_f, rtol=1e-10, atol=1e-12)


def test_a_linked_pair_at_one_point_stays_finite():
    """Two linked particles at the same position (a collapse the soft core should prevent,
    but a user's initial state can contain): energy and gradient stay finite, so no NaN
    reaches the solver. Mutant it catches: the separation's zero test on Σ(Δ + 2) instead
    of Σ Δ² (the guard never fires, √0 and 0/0 enter the gradient)."""
    particles, links = two_particles([0.5, 0.5], [0.5, 0.5], ell=1.0)
    x = pack(particles.r, particles.phi)
    energy = energy_fn(Mechanisms(repulsion=False))
    p = Params()
    assert np.isfinite(float(energy(x, particles, links, p)))
    assert bool(jnp.all(jnp.isfinite(jax.grad(energy)(x, particles, links, p))))


def test_the_default_mechanisms_are_the_papers_whole_model():
    """``Mechanisms()`` switches on every rule and force of the paper (and the soft core):
    a default scene that silently drops one (anchor drift, say) would still run."""
    assert all(Mechanisms()), Mechanisms()


def test_substrate_spring_forces():
    p = Params(k0=3.0, g0=0.5)
    r = jnp.array([[1.0, 2.0]])
    particles = Particles(
        r, jnp.array([0.2]), jnp.array([[0.5, 2.5]]), jnp.array([0.0]), jnp.zeros(1, bool)
    )
    links = Links(*(jnp.zeros((1,), jnp.int32),) * 2, *(jnp.zeros(1),) * 3, jnp.zeros(1, bool))
    mech = Mechanisms(repulsion=False)
    f, m = forces_and_torques(energy_fn(mech), pack(r, particles.phi), particles, links, p)
    np.testing.assert_allclose(f[0], [-1.5, 1.5], rtol=1e-12)  # −k0 (r − r0)
    np.testing.assert_allclose(m[0], -0.1, rtol=1e-12)  # −g0 (φ − φ0)
