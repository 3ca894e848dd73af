"""Cluster, hole and spacing observables on constructed point sets with known answers."""

import json
import math

import numpy as np
import pytest

from jaxnodule.internal import (
    _components,
    _disc_box_area,
    _pairs,
    characteristic_spacing,
    clusters,
    edge_contrast,
    hole_areas,
    hole_fraction,
    hole_mask,
    local_density,
    rim_stats,
    structure_factor,
    summarize,
    summarize_series,
)


def square_lattice(a, box):
    """Square lattice of spacing a at ((i + ½) a, (j + ½) a) filling [0, box]²."""
    x = (np.arange(int(round(box / a))) + 0.5) * a
    gx, gy = np.meshgrid(x, x, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], 1)


def vogel_disc(m, radius, centre):
    """m points filling a disc uniformly (sunflower spiral), centroid ≈ centre."""
    k = np.arange(m)
    rr = radius * np.sqrt((k + 0.5) / m)
    th = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.asarray(centre, float) + np.stack([rr * np.cos(th), rr * np.sin(th)], 1)


def blob_lattice(period, box, m=25, radius=0.8):
    """Blobs of m points on a square lattice of the given period, centred in the box."""
    n = int(box // period)
    c = (box - (n - 1) * period) / 2 + period * np.arange(n)
    centres = np.array([(x, y) for x in c for y in c])
    return np.concatenate([vogel_disc(m, radius, q) for q in centres]), centres


def far_from(points, centres, dist):
    d = np.hypot(points[:, None, 0] - centres[None, :, 0], points[:, None, 1] - centres[None, :, 1])
    return points[d.min(1) > dist]


def ring_layer(box, centre, r_in, r_out, a_ring, a_bulk, gap):
    """Empty disc |x − c| < r_in, dense rings r_in … r_out (spacing a_ring), then a square
    lattice (a_bulk) beyond r_out + gap."""
    c = np.asarray(centre, float)
    rings = []
    for rad in np.arange(r_in, r_out + 1e-9, a_ring):
        n = int(round(2 * np.pi * rad / a_ring))
        th = np.arange(n) * 2 * np.pi / n + rad
        rings.append(c + rad * np.stack([np.cos(th), np.sin(th)], 1))
    bulk = square_lattice(a_bulk, box)
    bulk = bulk[np.hypot(*(bulk - c).T) >= r_out + gap]
    return np.concatenate(rings + [bulk])


# ------------------------------------------------------------------ neighbour search


def test_pairs_match_brute_force():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1.0, 9.0, (400, 2))
    b = rng.uniform(0.0, 10.0, (300, 2))
    cut = 1.3
    d_aa = np.hypot(a[:, None, 0] - a[None, :, 0], a[:, None, 1] - a[None, :, 1])
    i, j = _pairs(a, None, cut)
    got = {tuple(sorted(t)) for t in zip(i.tolist(), j.tolist(), strict=True)}
    want = {(p, q) for p, q in zip(*np.nonzero(np.triu(d_aa < cut, 1)), strict=True)}
    assert len(i) == len(got) and got == want  # each pair once
    d_ab = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    i, j = _pairs(a, b, cut)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    want = set(zip(*np.nonzero(d_ab < cut), strict=True))
    assert len(i) == len(got) and got == want


def test_components_match_scipy():
    sparse = pytest.importorskip("scipy.sparse")
    csgraph = pytest.importorskip("scipy.sparse.csgraph")
    rng = np.random.default_rng(1)
    n = 3000
    i, j = rng.integers(0, n, 2000), rng.integers(0, n, 2000)
    ours = _components(n, i, j)
    g = sparse.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    _, ref = csgraph.connected_components(g, directed=False)
    # same partition: the map ours -> ref is a bijection
    pairs = set(zip(ours.tolist(), ref.tolist(), strict=True))
    assert len(pairs) == len(set(ours.tolist())) == len(set(ref.tolist()))
    assert np.all(ours <= np.arange(n))  # roots are the smallest member


def test_disc_box_area_matches_monte_carlo():
    rng = np.random.default_rng(2)
    box, rad = 20.0, 1.5
    pts = np.array([[10, 10], [0.2, 0.3], [19.9, 0.0], [1.0, 19.5], [0.7, 10], [-0.5, 3]])
    u = rng.uniform(-rad, rad, (400_000, 2))
    u = u[np.hypot(*u.T) < rad]
    q = np.clip(pts, 0, box)
    mc = [np.mean(np.all((p + u >= 0) & (p + u <= box), 1)) * np.pi * rad**2 for p in q]
    np.testing.assert_allclose(_disc_box_area(pts, box, rad), mc, rtol=5e-3)
    assert _disc_box_area(pts[:1], box, rad)[0] == pytest.approx(np.pi * rad**2)


# ---------------------------------------------------------------------- local density


def test_local_density_on_lattice_is_edge_corrected():
    a, box, rad = 0.4, 10.0, 1.5  # R/a = 3.75 sits between lattice shells
    r = square_lattice(a, box)
    rho = local_density(r, box, rad)
    edge = np.min(np.minimum(r, box - r), 1) < rad
    ij = np.arange(-10, 11)
    gauss = np.sum(ij[:, None] ** 2 + ij[None, :] ** 2 < (rad / a) ** 2)
    # interior: exactly the Gauss circle count over the disc area
    np.testing.assert_allclose(rho[~edge], gauss / (np.pi * rad**2), rtol=1e-12)
    # everywhere, corners included, within 5 % of the lattice density 1/a²
    np.testing.assert_allclose(rho, 1 / a**2, rtol=0.05)
    # without the correction a corner particle would read less than half of it
    corner = np.argmin(r.sum(1))
    raw = rho[corner] * _disc_box_area(r[corner : corner + 1], box, rad)[0] / (np.pi * rad**2)
    assert raw < 0.5 / a**2


def test_local_density_hole_correction_undoes_empty_space():
    box, c = 30.0, (15.0, 15.0)
    r = square_lattice(1.0, box)
    r = r[np.hypot(*(r - c).T) >= 6.0]
    mask = hole_mask(r, box)
    plain = local_density(r, box)
    corr = local_density(r, box, holes=mask)
    rim = np.hypot(*(r - c).T) < 6.6
    assert plain[rim].mean() < 0.8 * plain[~rim].mean()  # diluted by the hole
    assert corr[rim].mean() == pytest.approx(corr[~rim].mean(), rel=0.08)


# -------------------------------------------------------------------------- clusters


def test_lattice_blobs_on_sparse_background():
    box, period, m = 20.0, 6.0, 25
    blobs, centres = blob_lattice(period, box, m)
    bg = far_from(square_lattice(2.0, box), centres, 3.0)  # sparse: 0.25 cells/d0²
    r = np.concatenate([blobs, bg])
    cs = clusters(r, box)
    assert cs.count == len(centres) == 9
    np.testing.assert_array_equal(cs.sizes, m)
    assert cs.mean_size == m
    assert cs.fraction == pytest.approx(9 * m / len(r))
    # every blob is exactly one cluster, the background is in none
    lab = cs.labels[: len(blobs)].reshape(9, m)
    assert np.all(lab == lab[:, :1]) and len(set(lab[:, 0])) == 9
    assert np.all(cs.labels[len(blobs) :] == -1)
    d = np.hypot(*(cs.centroids[:, None] - centres[None]).transpose(2, 0, 1))
    assert np.all(d.min(1) < 0.05)  # centroids within 0.05 d0 of the blob centres
    assert cs.spacing == pytest.approx(period, abs=0.05)  # nearest-centre distance
    assert cs.density_threshold == pytest.approx(1.5 * len(r) / box**2)
    # a uniform disc of radius 0.8: Rg = 0.8/√2; the footprint of its 25 cell discs
    # (radius 0.5) lies between π 0.8² and π (0.8 + 0.5)² (scalloped rim of few cells)
    np.testing.assert_allclose(cs.radius_of_gyration, 0.8 / math.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(cs.areas, cs.areas[0], rtol=0.05)
    assert np.pi * 0.8**2 < cs.areas[0] < np.pi * 1.3**2


def test_gaussian_blobs_on_random_background():
    rng = np.random.default_rng(3)
    box, m = 20.0, 30
    centres = np.array([(x, y) for x in (4.0, 10.0, 16.0) for y in (4.0, 10.0, 16.0)])
    centres = centres + rng.uniform(-0.5, 0.5, centres.shape)
    blobs = np.concatenate([q + 0.3 * rng.standard_normal((m, 2)) for q in centres])
    bg = far_from(rng.uniform(0, box, (120, 2)), centres, 3.0)
    r = np.concatenate([blobs, bg])
    cs = clusters(r, box)
    assert cs.count == 9
    np.testing.assert_array_equal(cs.sizes, m)
    true = np.array([blobs[k * m : (k + 1) * m].mean(0) for k in range(9)])
    d = np.hypot(*(cs.centroids[:, None] - true[None]).transpose(2, 0, 1))
    assert np.all(d.min(1) < 1e-9)  # each centroid is exactly its blob's mean
    nn = np.sort(np.hypot(*(centres[:, None] - centres[None]).transpose(2, 0, 1)), 1)[:, 1]
    assert cs.spacing == pytest.approx(nn.mean(), rel=0.02)


def test_uniform_lattice_has_no_clusters_or_holes():
    box = 20.0
    r = square_lattice(1.0, box)
    cs = clusters(r, box)
    assert cs.count == 0 and cs.sizes.size == 0 and np.all(cs.labels == -1)
    assert math.isnan(cs.mean_size) and math.isnan(cs.mean_rg) and math.isnan(cs.spacing)
    assert hole_fraction(r, box) == 0.0
    assert math.isnan(edge_contrast(r, box))
    assert math.isnan(characteristic_spacing(r, box))  # no power in the window


def test_radius_of_gyration_and_footprint_of_uniform_disc():
    rng = np.random.default_rng(4)
    box, rad, n = 40.0, 8.0, 3000
    rr = rad * np.sqrt(rng.uniform(size=n))
    th = rng.uniform(0, 2 * np.pi, n)
    r = 20.0 + rr[:, None] * np.stack([np.cos(th), np.sin(th)], 1)
    cs = clusters(r, box)
    assert cs.count == 1 and cs.sizes[0] == n
    assert cs.mean_rg == pytest.approx(rad / math.sqrt(2), rel=0.05)
    assert cs.mean_area == pytest.approx(np.pi * (rad + 0.5) ** 2, rel=0.05)
    np.testing.assert_allclose(cs.centroids[0], 20.0, atol=0.2)


def test_spreading_nodule_increases_rg_and_area():
    """Y27632: a nodule of fixed cell number flattening laterally (fixed threshold)."""
    box, m = 20.0, 60
    bg = far_from(square_lattice(2.0, box), np.array([[10.0, 10.0]]), 5.0)
    frames = [np.concatenate([vogel_disc(m, rad, (10, 10)), bg]) for rad in (1.0, 1.5, 2.0)]
    stats = [clusters(f, box, density_threshold=2.0) for f in frames]
    assert [s.count for s in stats] == [1, 1, 1]
    assert [int(s.sizes[0]) for s in stats] == [m, m, m]
    rg = [s.mean_rg for s in stats]
    area = [s.mean_area for s in stats]
    assert rg[0] < rg[1] < rg[2] and area[0] < area[1] < area[2]
    np.testing.assert_allclose(rg, np.array([1.0, 1.5, 2.0]) / math.sqrt(2), rtol=0.05)
    series = summarize_series(np.stack(frames), box, density_threshold=2.0)
    assert series["cluster_mean_rg"] == pytest.approx(rg)


def test_smaller_closer_clusters_are_reported_as_such():
    box = 24.0
    big, _ = blob_lattice(8.0, box, m=40, radius=1.0)
    small, _ = blob_lattice(4.0, box, m=12, radius=0.5)
    a, b = clusters(big, box), clusters(small, box)
    assert (a.count, b.count) == (9, 36)
    assert b.mean_size < a.mean_size and b.spacing < a.spacing
    assert b.spacing == pytest.approx(4.0, abs=0.05) and a.spacing == pytest.approx(8.0, abs=0.05)


# ----------------------------------------------------------------------------- holes


def test_dense_annulus_around_hole():
    box, c, r_in = 30.0, (15.0, 15.0), 6.0
    r = ring_layer(box, c, r_in, 8.0, 0.5, 1.0, 0.75)
    mask = hole_mask(r, box)
    areas = hole_areas(mask, box)
    # one hole; its edge runs cell_radius = 0.5 d0 inside the innermost ring
    assert areas.size == 1
    assert areas[0] == pytest.approx(np.pi * (r_in - 0.5) ** 2, rel=0.10)
    assert hole_fraction(r, box) == pytest.approx(areas[0] / box**2)
    # the cell-free pixels lie inside the ring
    n = mask.shape[0]
    x = (np.arange(n) + 0.5) * box / n
    dist = np.hypot(x[:, None] - c[0], x[None, :] - c[1])
    assert dist[mask].max() < r_in
    assert edge_contrast(r, box) > 1.5  # rings at 4 cells/d0² vs bulk at 1


def test_hole_with_rim_at_bulk_density_gives_contrast_one():
    box, c = 30.0, np.array([15.0, 15.0])
    lat = square_lattice(1.0, box)
    r = lat[np.hypot(*(lat - c).T) >= 6.0]
    assert hole_areas(hole_mask(r, box), box).size == 1
    assert edge_contrast(r, box) == pytest.approx(1.0, abs=0.05)
    rng = np.random.default_rng(5)
    jit = lat + rng.uniform(-0.15, 0.15, lat.shape)
    jit = jit[np.hypot(*(jit - c).T) >= 6.0]
    assert edge_contrast(jit, box) == pytest.approx(1.0, abs=0.1)


def test_rim_stats_of_a_uniform_lattice_with_a_hole():
    """A uniform layer with a hole cut into it: rims at the covered-area density, the
    interior fraction set by the geometry, and no density variation."""
    box, c, rad = 30.0, np.array([15.0, 15.0]), 6.0
    lat = square_lattice(1.0, box)
    dc = np.hypot(*(lat - c).T)
    r = lat[dc >= rad]
    st = rim_stats(r, box)
    assert st.rim_enrichment == pytest.approx(1.0, abs=0.05)
    # the hole edge runs between R − 1 and R (lattice gaps, cell radius 0.5), so a cell is
    # interior (> 2 d0 from it) if |r − c| > R + 2, and not if |r − c| < R + 1
    d = dc[dc >= rad]
    assert np.mean(d > rad + 2) <= st.interior_fraction <= np.mean(d > rad + 1)
    assert st.density_cv < 0.05  # only the pixelated hole area in the rim discs varies


def test_rim_stats_see_dense_rings_around_a_hole():
    box, c = 30.0, (15.0, 15.0)
    dense = rim_stats(ring_layer(box, c, 6.0, 8.0, 0.5, 1.0, 0.75), box)
    # rings at 4 cells/d0² (440 cells) vs bulk at 1 (660 cells): the all-cell mean is about
    # 2.4 in these units, the rim cells about 3.5
    assert dense.rim_enrichment > 1.3
    assert dense.density_cv > 0.3
    assert 0.0 < dense.interior_fraction < 1.0


def test_density_cv_of_poisson_points_matches_the_counting_statistics():
    """ρ_i = (1 + K_i)/A with K_i ~ Poisson(λ), λ = ρ π R²: CV = sqrt(λ)/(1 + λ)."""
    rng = np.random.default_rng(11)
    box, n, rad = 60.0, 3600, 1.5
    r = rng.uniform(0, box, (n, 2))
    st = rim_stats(r, box, radius=rad, holes=np.zeros((120, 120), bool))
    lam = n / box**2 * np.pi * rad**2
    assert st.density_cv == pytest.approx(np.sqrt(lam) / (1 + lam), abs=0.02)
    assert math.isnan(st.rim_enrichment) and st.interior_fraction == 1.0


def test_two_holes_are_counted_separately():
    box = 30.0
    lat = square_lattice(1.0, box)
    keep = (np.hypot(*(lat - (8.0, 8.0)).T) >= 3.0) & (np.hypot(*(lat - (22.0, 20.0)).T) >= 4.0)
    areas = hole_areas(hole_mask(lat[keep], box), box)
    assert areas.size == 2 and areas[0] > areas[1]
    # a lattice cut at radius R leaves gaps between the nearest sites, so the cell-free
    # radius lies between R − 0.5 and R: compare with π R² loosely
    np.testing.assert_allclose(areas, np.pi * np.array([4.0, 3.0]) ** 2, rtol=0.25)
    assert hole_areas(np.zeros((4, 4), bool), box).size == 0


# ------------------------------------------------------------------ structure factor


@pytest.mark.parametrize("period", [5.0, 4.5, 6.0])
def test_characteristic_spacing_recovers_blob_period(period):
    box = 20.0
    r, _ = blob_lattice(period, box)
    assert characteristic_spacing(r, box) == pytest.approx(period, rel=0.10)


def test_structure_factor_peaks_at_blob_lattice():
    box, period = 20.0, 5.0
    r, _ = blob_lattice(period, box)
    k, s = structure_factor(r, box)
    assert k.shape == s.shape and np.all(np.diff(k) > 0)
    window = k < 2 * np.pi / 2.0
    # the peak shell's mean |k| (over all modes of the shell) is within 5 % of 2π/P
    assert k[window][np.argmax(s[window])] == pytest.approx(2 * np.pi / period, rel=0.05)


# ------------------------------------------------------------------ summary, scaling


def test_summarize_is_strict_json():
    box = 20.0
    blobs, centres = blob_lattice(6.0, box)
    r = np.concatenate([blobs, far_from(square_lattice(2.0, box), centres, 3.0)])
    s = summarize(r, box)
    json.dumps(s, allow_nan=False)
    assert s["cluster_count"] == 9 and s["cluster_mean_size"] == 25
    assert s["cluster_spacing"] == pytest.approx(6.0, abs=0.05)
    assert s["characteristic_spacing"] == pytest.approx(6.0, rel=0.10)
    assert 0.0 < s["hole_fraction"] < 1.0 and s["hole_count"] >= 1
    u = summarize(square_lattice(1.0, box), box)
    json.dumps(u, allow_nan=False)
    assert u["cluster_count"] == 0 and u["cluster_spacing"] is None
    assert u["edge_contrast"] is None
    with pytest.raises(TypeError, match="unexpected"):
        summarize(r, box, bogus=1)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="shape"):
        clusters(np.zeros((5, 3)), 10.0)
    with pytest.raises(ValueError, match="NaN"):
        local_density(np.array([[np.nan, 1.0]]), 10.0)
    with pytest.raises(ValueError, match="positive"):
        hole_mask(np.zeros((2, 2)), 0.0)


def test_large_random_set_runs():
    rng = np.random.default_rng(6)
    n, box = 25_000, 158.0
    r = rng.uniform(0, box, (n, 2))
    cs = clusters(r, box)
    assert 0 <= cs.count <= n / cs.min_size
    assert np.all(cs.sizes >= cs.min_size)
    assert cs.sizes.sum() == np.sum(cs.labels >= 0)
    assert np.array_equal(np.bincount(cs.labels[cs.labels >= 0], minlength=cs.count), cs.sizes)
    s = summarize(r, box)
    assert s["cluster_count"] == cs.count
    assert 0.0 <= s["hole_fraction"] <= 1.0
    # Poisson points: the count includes the particle itself, so ⟨ρ⟩ = n/L² + 1/(π R²)
    rho = local_density(r, box)
    assert rho.mean() == pytest.approx(n / box**2 + 1 / (np.pi * 1.5**2), rel=0.02)
