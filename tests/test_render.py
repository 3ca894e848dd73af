"""Movies rendered from particle frames: each imaging step against its formula, and the
image route (movie -> kymograph -> rate) against the particle truth on one small movie."""

import json
import math

import numpy as np
import pytest

import jaxnodule as jn
from jaxnodule.internal import KymographError, expected_movie, positions_um, rate_main

D0 = jn.D0_UM
CLEAN = jn.Microscope(
    psf_sigma_um=0.0,
    background=0.0,
    bleach=0.0,
    gradient=0.0,
    drift_um_per_h=(0.0, 0.0),
    read_noise=0.0,
    photons=1000.0,
)


def _static(r, n_frames=4):
    r = np.asarray(r, float)
    return np.broadcast_to(r, (n_frames, *r.shape)).copy(), np.arange(n_frames) * 3.0


def _layer(seed=0, n=30, lo=3.0, hi=7.0):
    return np.random.default_rng(seed).uniform(lo, hi, (n, 2))


def test_each_cell_carries_one_unit_of_signal_and_an_isolated_cell_is_a_disc():
    """The footprints partition the signal: the image integrates to photons · N · (d0/px)²
    (each cell one unit of fluorophore, in cells per d0²), with and without the PSF
    (catches a missing 1/area, a wrong unit conversion, a blur that loses signal). An
    isolated cell is a disc of radius reach: π · 7.5² = 176.7 µm² (to the 0.5 µm
    sub-pixel grid), so its brightness is d0²/176.7 µm² = 0.566 cells/d0²."""
    r, t = _static(_layer())
    for m in (CLEAN, CLEAN._replace(psf_sigma_um=2.0)):
        img = expected_movie(r, t, 10.0, m)
        np.testing.assert_allclose(img.sum(axis=(1, 2)), 1000.0 * 30 * D0**2, rtol=1e-9)
    one, t1 = _static([[5.0, 5.0]], 2)
    img = expected_movie(one, t1, 10.0, CLEAN)[0]
    # µm² (1 µm pixels, partly covered at the rim): 179.0, the 0.5 µm sub-pixel centres
    # within 7.5 µm (a disc on a grid: ~ perimeter × h / 2 ≈ 12 µm² of slack)
    area = img.sum() / img.max()
    assert area == pytest.approx(math.pi * 7.5**2, rel=0.02)
    assert img.max() == pytest.approx(1000.0 * D0**2 / area, rel=1e-9)


def test_bleaching_illumination_and_drift_follow_their_formulas():
    """Static cells: the cells' signal decays as exp(−k t) with 1 − bleach left at the
    last frame, the background does not; the illumination falls linearly across x; the
    stage drift moves the signal's centroid by v · t."""
    r, t = _static(_layer(1), 7)
    t_h = t / jn.PER_HOUR
    img = expected_movie(r, t, 10.0, CLEAN._replace(bleach=0.4))
    frac = img.sum(axis=(1, 2)) / img[0].sum()
    np.testing.assert_allclose(frac, 0.6 ** (t_h / t_h[-1]), rtol=1e-12)
    far, tf = _static([[-50.0, -50.0]], 2)  # no cell in view: background only
    bg = expected_movie(far, tf, 10.0, CLEAN._replace(background=0.2, gradient=0.3))
    x = np.arange(100) + 0.5
    np.testing.assert_allclose(bg[1, 17], 1000.0 * 0.2 * (1 - 0.3 * x / 100.0), rtol=1e-12)
    drift = CLEAN._replace(psf_sigma_um=2.0, drift_um_per_h=(3.0, -2.0))
    img = expected_movie(r, t, 10.0, drift)
    yy, xx = np.mgrid[0:100, 0:100] + 0.5
    cx = (img * xx).sum(axis=(1, 2)) / img.sum(axis=(1, 2))
    cy = (img * yy).sum(axis=(1, 2)) / img.sum(axis=(1, 2))
    np.testing.assert_allclose(cx - cx[0], 3.0 * t_h, atol=0.05)
    np.testing.assert_allclose(cy - cy[0], -2.0 * t_h, atol=0.05)
    moved = positions_um(r, t, drift)[-1] - r[-1] * D0
    np.testing.assert_allclose(moved, np.broadcast_to([3.0, -2.0], moved.shape) * t_h[-1])


def test_camera_noise_has_the_stated_mean_and_variance():
    """Background only (λ = photons · background e⁻ per pixel), 4 × 100² pixels: the mean
    is offset + λ and the variance λ + read² + 1/12 (Poisson + Gaussian + rounding).
    Tolerance 5 standard errors of the sample variance, var · sqrt(2/n) (n = 40 000).
    A Gaussian read noise alone (no shot noise) gives 16.1 against 616: caught."""
    far, tf = _static([[-50.0, -50.0]], 4)
    m = CLEAN._replace(background=0.6, read_noise=4.0, offset=100.0)
    raw = jn.render_movie(far, tf, 10.0, m, seed=3)
    assert raw.dtype == np.uint16
    mov = raw.astype(float)
    lam, var = 600.0, 600.0 + 16.0 + 1 / 12
    n = mov.size
    assert mov.mean() == pytest.approx(100.0 + lam, abs=5 * math.sqrt(var / n))
    assert mov.var(ddof=1) == pytest.approx(var, abs=5 * var * math.sqrt(2 / n))


def test_written_movies_read_back_with_their_calibration(tmp_path):
    r, t = _static(_layer(2), 3)
    mov = jn.render_movie(r, t, 10.0, jn.Microscope(), seed=0)
    path = tmp_path / "m.ome.tif"
    jn.write_movie(path, mov, 0.65, 7.5)
    back = jn.read_movie(path)
    assert back.pixel_size_um == pytest.approx(0.65) and back.frame_interval_min == 7.5
    np.testing.assert_array_equal(back.data[:, 0], mov)


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"bleach": 1.0}, r"Microscope.bleach=1.0 must be a finite number in \[0, 1\)"),
        ({"photons": float("nan")}, r"Microscope.photons=nan must be a finite number > 0"),
        ({"pixel_size_um": 0.0}, r"Microscope.pixel_size_um=0.0 must be"),
        ({"drift_um_per_h": (1.0,)}, r"drift_um_per_h=\(1.0,\) must be two finite numbers"),
        ({"photons": 1e6}, r"near the uint16 limit 65535; lower Microscope.photons"),
    ],
)
def test_bad_imaging_parameters_name_the_parameter(over, match):
    r, t = _static(_layer(), 2)
    with pytest.raises(KymographError, match=match):
        jn.render_movie(r, t, 10.0, jn.Microscope()._replace(**over))


def test_particle_extent_is_the_span_of_the_cells_in_the_band_plus_two_reaches():
    p = np.array([[[10.0, 20.0], [30.0, 22.0], [50.0, 18.0], [90.0, 60.0]]])
    line = ((0.0, 20.0), (100.0, 20.0))
    # the cell at y = 60 is 40 µm off the line, farther than 2.5 + 7.5
    assert jn.particle_extent(p, line, 5.0)[0] == pytest.approx(50.0 - 10.0 + 15.0)
    assert np.isnan(jn.particle_extent(p + [0.0, 500.0], line, 5.0)[0])
    with pytest.raises(KymographError, match="zero length"):
        jn.particle_extent(p, ((1.0, 1.0), (1.0, 1.0)), 5.0)


@pytest.mark.slow
def test_rate_of_a_rendered_movie_matches_the_particle_truth(tmp_path, capsys):
    """One small movie end to end, as a user runs it: a 64-cell patch contracting for 3 h
    (seed 1, leap 0.5), rendered with the default microscope (30 % bleaching, 30 %
    illumination gradient, drift (2, 1) µm/h, shot and read noise), written as OME-TIFF;
    ``jaxnodule rate MOVIE --line ... --width 5`` against the extent of the cells along
    the line. Acceptance (issue 17): within 5 % or within the rate's 95 % interval.
    Measured: 13.7 ± 1.1 against 13.0 µm/h. The method before (one Otsu threshold for all
    frames, edges at it) read 8.4 ± 1.1 on this movie: it fails the same criterion."""
    setup = jn.PatchSetup(n=64, patch=8.0, box=14.0, hours=3.0, leap_tau=0.5)
    traj = jn.simulate(
        jn.Params(), jn.internal.patch_state(1, setup), t_end_h=3.0, config=setup.config()
    )
    r, t = np.asarray(traj.frames.r), np.asarray(traj.frames.t)
    m = jn.Microscope()
    path = tmp_path / "patch.ome.tif"
    jn.write_movie(path, jn.render_movie(r, t, setup.box, m, seed=1), m.pixel_size_um, 10.0)
    line_px = np.array([[3.0, 70.0], [137.0, 70.0]])
    assert rate_main([str(path), "--line", "3,70,137,70", "--width", "5", "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    ky = jn.movie_kymograph(jn.read_movie(path), line_px, width=5)
    res = jn.contraction_rate(ky)
    assert cli["rate_um_per_h"] == pytest.approx(res.rate_um_per_h, rel=1e-12)
    assert res.n_aggregates == 1
    # pixel centres sit at integer coordinates: µm = (pixel + ½) · pixel size
    ext = jn.particle_extent(positions_um(r, t, m), (line_px + 0.5) * m.pixel_size_um, 5.0)
    t_h = t / jn.PER_HOUR

    def truth(used):
        return -float(np.polyfit(t_h[used], ext[used], 1)[0])

    tr = truth(res.used[0])
    assert abs(res.rate_um_per_h - tr) < max(0.05 * tr, 1.96 * res.stderr_um_per_h), (res, tr)
    old = jn.contraction_rate(ky, threshold="otsu", edge_window_px=0)
    tr_old = truth(old.used.any(axis=0))
    assert abs(old.rate_um_per_h - tr_old) > max(0.05 * tr_old, 1.96 * old.stderr_um_per_h)


@pytest.mark.slow
def test_a_fusing_ring_is_measured_as_two_sides_then_as_one(tmp_path):
    """The fusion movie: a free ring of cells (radii 1.8 and 5 d0, seed 0, leap 0.5,
    6 h) closes its hole under its hoop tension, so a line along a diameter crosses two
    bands that fuse. Rendered with the default microscope, the image route must find one
    fusion, end both sides there and start one aggregate, each measured against its own
    truth: a side is the band's cells on that side of the ring's centroid, the fused ring
    all of them (written out here, not the benchmark's function). Acceptance: |z| < 3 for
    each of the three (measured: +0.34, +0.52 and +0.93 in the benchmark's run). The
    method before (one Otsu threshold, edges at it) read a side at −1.3 ± 0.4 against
    +1.35 µm/h (z = −7)."""
    from jaxnodule.internal import annulus_state

    box = 14.0
    cfg = jn.SimConfig(
        box=box, mechanisms=jn.Mechanisms(fixed_boundary=False), leap_tau=0.5, pair_capacity=8
    )
    traj = jn.simulate(jn.Params(), annulus_state(0, 1.8, 5.0, box), t_end_h=6.0, config=cfg)
    r, t = np.asarray(traj.frames.r), np.asarray(traj.frames.t)
    m = jn.Microscope()
    path = tmp_path / "ring.ome.tif"
    jn.write_movie(path, jn.render_movie(r, t, box, m, seed=0), m.pixel_size_um, 10.0)
    y = 0.5 * box * jn.D0_UM - 0.5
    line_px = np.array([[3.0, y], [box * jn.D0_UM - 3.0, y]])
    res = jn.contraction_rate(jn.movie_kymograph(jn.read_movie(path), line_px, width=5))
    kinds = [e.kind for e in res.events]
    assert kinds == ["fusion"], res.events
    assert 3.0 < res.events[0].t_h < 5.5
    fate, origin = list(res.fate), list(res.origin)
    assert fate.count("fusion") == 2 and origin.count("fusion") == 1, (origin, fate)
    # the truth, along the line in µm from its start (the kymograph's x axis)
    p = positions_um(r, t, m)
    a = (line_px[0] + 0.5) * m.pixel_size_um
    s = p[..., 0] - a[0]
    in_band = np.abs(p[..., 1] - a[1]) <= 2.5 + m.reach_um
    s_c = p[..., 0].mean(axis=1)[:, None] - a[0]
    t_h = t / jn.PER_HOUR
    for k in range(res.n_aggregates):
        u = res.used[k]
        centre = np.nanmean(0.5 * (res.left_um[k] + res.right_um[k])[u] - s_c[u, 0])
        if fate[k] == "fusion":
            sel = in_band & ((s < s_c) if centre < 0 else (s > s_c))
        else:
            sel = in_band
        ext = np.where(sel, s, -np.inf).max(1) - np.where(sel, s, np.inf).min(1) + 2 * m.reach_um
        truth = -np.polyfit(t_h[u], ext[u], 1)[0]
        z = (res.rates_um_per_h[k] - truth) / res.stderrs_um_per_h[k]
        assert abs(z) < 3, (k, origin[k], fate[k], res.rates_um_per_h[k], truth, z)
