"""The kinetic Delaunay triangulation: repaired by flips, checked independently.

References, none of them the code under test:

* the empty-circle property, brute force in NumPy over all particles, plus coverage:
  the triangles' areas add up to the convex hull's (scipy ``ConvexHull``), so the
  triangulation is a Delaunay triangulation and misses no region;
* the neighbour table's consistency (each ``nbr`` entry points back, across the same
  edge), in plain Python;
* the certified witness-list search (``SimConfig(geometry="certified")``), a separate
  implementation, for the simulation's insertion candidates on clustered layers.

Mutants run against these tests (``/tmp`` copy of the package, the tests below except
the two slow ones), each failing at least one: the ``u'`` neighbour row in the wrong
order (a bug met while writing the flip; the Qhull fallback hid it from a plain edge-set
comparison, 103 rebuilds in 200 steps, so the rebuild count and the table check are
asserted too), no flips at all (only rebuilds), the in-circle sign reversed, the
hull-convexity check dropped, and the orientation check dropped.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import small_layer
from scipy.spatial import ConvexHull

import jaxnodule as jn
from jaxnodule.internal import (
    SimConfig,
    check_triangulation,
    delaunay_triangulation,
    make_grid,
    repair_triangulation,
    step_geometry,
)

jax.config.update("jax_enable_x64", True)

repair = jax.jit(repair_triangulation, static_argnums=2)


def edge_set(t) -> set:
    tri, ok = np.asarray(t.tri), np.asarray(t.ok)
    return {tuple(sorted((s[a], s[b]))) for s in tri[ok] for a, b in ((0, 1), (1, 2), (0, 2))}


def assert_delaunay(r: np.ndarray, t) -> None:
    """Empty circumcircles (brute force), full coverage of the hull, CCW triangles."""
    tri = np.asarray(t.tri)[np.asarray(t.ok)]
    a, b, c = r[tri[:, 0]], r[tri[:, 1]], r[tri[:, 2]]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert np.all(area2 > 0), "a triangle is not counter-clockwise"
    np.testing.assert_allclose(0.5 * area2.sum(), ConvexHull(r).volume, rtol=1e-10)
    # circumcentres and radii, then every particle against every circle
    d = 2 * area2
    sa, sb, sc = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
    uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    rad2 = (a[:, 0] - ux) ** 2 + (a[:, 1] - uy) ** 2
    dist2 = (r[None, :, 0] - ux[:, None]) ** 2 + (r[None, :, 1] - uy[:, None]) ** 2
    inside = dist2 < rad2[:, None] * (1 - 1e-9)
    assert not inside.any(), f"{int(inside.sum())} particles inside circumcircles"


def assert_table_consistent(t) -> None:
    tri, nbr, ok = np.asarray(t.tri), np.asarray(t.nbr), np.asarray(t.ok)
    for s in np.flatnonzero(ok):
        for k in range(3):
            u = nbr[s, k]
            edge = {tri[s, (k + 1) % 3], tri[s, (k + 2) % 3]}
            if u < 0:
                continue
            assert ok[u] and edge <= set(tri[u]), (s, k, u)
            (m,) = np.flatnonzero(nbr[u] == s)
            assert tri[u, m] not in edge, (s, k, u)


def banded_points(seed: int, n: int = 300, box: float = 17.0):
    rng = np.random.default_rng(seed)
    r = jn.internal.random_packing(n, box, 0.8, seed)
    fixed = (r.min(1) < 1.0) | (r.max(1) > box - 1.0)
    return np.asarray(r), fixed, rng


def test_a_built_triangulation_is_delaunay_and_consistent():
    r, _, _ = banded_points(0)
    t = jax.jit(delaunay_triangulation)(jnp.asarray(r))
    assert int(t.status) == 0
    assert_delaunay(r, t)
    assert_table_consistent(t)
    ch = check_triangulation(jnp.asarray(r), t)
    assert bool(ch.valid) and not bool(ch.flip.any())


def test_flips_keep_the_triangulation_delaunay_over_many_small_moves():
    """200 moves of 0.005 d0 rms (about one exact step's displacement, see
    benchmarks/profile_exact_step.py) with the boundary band fixed, as in the scenes."""
    r, fixed, rng = banded_points(1)
    t = delaunay_triangulation(jnp.asarray(r))
    steps = 200
    for it in range(steps):
        r = r + 0.005 * rng.normal(size=r.shape) * (~fixed[:, None])
        t, ch = repair(jnp.asarray(r), t, 256)
        assert bool(ch.valid) and not bool(ch.flip.any())
        if it % 40 == 39:
            assert_delaunay(r, t)
            assert_table_consistent(t)
    flips, rebuilds = int(t.flips), int(t.rebuilds) - 1
    # repaired by flips, not by rebuilds: with the wrong neighbour row the table breaks
    # and every later step falls back to Qhull (103 rebuilds in 200 steps, measured)
    assert flips > 200, flips
    assert rebuilds <= 10, rebuilds


def test_an_inverted_triangle_or_a_reflex_hull_is_rebuilt():
    r, fixed, _ = banded_points(2)
    t = delaunay_triangulation(jnp.asarray(r))
    # one interior particle jumps 3 d0: triangles around it invert
    i = int(np.flatnonzero(~fixed)[0])
    r1 = r.copy()
    r1[i] += 3.0
    assert not bool(check_triangulation(jnp.asarray(r1), t).valid)
    t1, ch = repair(jnp.asarray(r1), t, 256)
    assert int(t1.rebuilds) == 2 and bool(ch.valid)
    assert_delaunay(r1, t1)
    # a hull particle moves inwards just past the chord of its two hull neighbours: the
    # hull turns reflex there, yet no triangle inverts (the flattest hull corner, so the
    # move is tiny); only the hull-convexity check can see that a triangle is missing
    hull = ConvexHull(r).vertices
    prev, nxt = np.roll(hull, 1), np.roll(hull, -1)
    chord = r[nxt] - r[prev]
    normal = np.stack([chord[:, 1], -chord[:, 0]], 1) / np.linalg.norm(chord, axis=1)[:, None]
    depth = np.sum((r[hull] - r[prev]) * normal, axis=1)  # > 0: outside the chord (CCW hull)
    k = int(np.argmin(np.where(depth > 1e-6, depth, np.inf)))
    r2 = r.copy()
    r2[hull[k]] -= 1.05 * depth[k] * normal[k]
    assert not bool(check_triangulation(jnp.asarray(r2), t).valid)
    t2, ch = repair(jnp.asarray(r2), t, 256)
    assert bool(ch.valid)
    assert int(t2.rebuilds) == 2
    assert_delaunay(r2, t2)


def test_degenerate_input_is_flagged_not_dropped():
    sq = np.array([(i, j) for i in range(6) for j in range(6)], float)
    t = delaunay_triangulation(jnp.asarray(sq))
    ch = check_triangulation(jnp.asarray(sq), t)
    # every square's diagonal is co-circular: reported as near, never flipped
    assert bool(ch.valid) and not bool(ch.flip.any()) and int(ch.near.sum()) == 2 * 25
    dup = np.concatenate([sq, sq[:1]])
    assert int(delaunay_triangulation(jnp.asarray(dup)).status) == 2  # BUILD_MISSING
    line = np.stack([np.arange(5.0), np.zeros(5)], 1)
    t = delaunay_triangulation(jnp.asarray(line))
    assert int(t.status) == 1 and not bool(check_triangulation(jnp.asarray(line), t).valid)


def _candidate_set(cand) -> set:
    ij, ok = np.asarray(cand.ij), np.asarray(cand.ok)
    return {tuple(p) for p in ij[ok]}


@pytest.fixture(scope="module")
def clustered_state():
    """A small layer after 6 h at high target force (dense clusters beside holes)."""
    particles, links = small_layer(seed=3)
    state = jn.State(particles, links, jnp.zeros(()), jax.random.PRNGKey(0), jnp.array(False))
    params = jn.Params(F_star=4.0)
    cfg = SimConfig(box=10.0, leap_tau=0.5)
    tr = jn.simulate(params, state=state, t_end_h=6.0, config=cfg)
    return tr.final.state, params


def test_kinetic_candidates_equal_the_certified_search(clustered_state):
    state, params = clustered_state
    kin, cert = SimConfig(box=10.0), SimConfig(box=10.0, geometry="certified")
    nb = jn.internal._build(state.particles.r, cert, make_grid(cert))
    # the triangulation of the initial layer, repaired to the clustered state by flips
    r0 = small_layer(seed=3)[0].r
    tri = delaunay_triangulation(r0)
    grid = make_grid(cert)
    out_k = jax.jit(lambda s, t: step_geometry(s, nb, t, params, kin, grid))(state, tri)
    out_c = jax.jit(lambda s: step_geometry(s, nb, None, params, cert, grid))(state)
    ck, cc = _candidate_set(out_k[2]), _candidate_set(out_c[2])
    assert len(cc) > 20
    assert ck == cc
    assert not bool(out_k[3]) and not bool(out_k[4])


def test_bad_geometry_name_names_the_choices():
    with pytest.raises(ValueError, match="geometry='voronoi'.*'kinetic'.*'certified'"):
        cfg = SimConfig(box=8.0, geometry="voronoi")
        jn.simulate(jn.Params(), t_end_h=0.1, n=64, config=cfg)
