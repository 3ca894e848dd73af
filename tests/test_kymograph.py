"""Kymographs: particle line densities (hard and Gaussian), continuum ρ(x, t), image I/O."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from jaxnodule.internal import (
    META_KEY,
    Kymograph,
    KymographError,
    continuum_kymograph,
    contraction_rate,
    line_density,
    particle_kymograph,
    read_kymograph_image,
    save_kymograph,
)


def _lattice(n=20, spacing=1.0):
    g = np.arange(n) * spacing
    xx, yy = np.meshgrid(g, g, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel()], axis=1)


def test_uniform_lattice_gives_its_density():
    # Unit lattice = 1 cell/d0²; half-spaced lattice = 4 cells/d0². Band [9, 11) holds 2/a
    # rows; bins of 2 d0 starting half a spacing before the first column hold 2/a columns.
    for spacing, rho in ((1.0, 1.0), (0.5, 4.0)):
        r = _lattice(int(20 / spacing), spacing)
        d = line_density(
            r,
            origin=(-spacing / 2, 10.0),
            direction=(1.0, 0.0),
            length=18.0,
            band_width=2.0,
            bin_width=2.0,
        )
        assert d.shape == (9,)
        np.testing.assert_array_equal(np.asarray(d), rho)


def test_cluster_peaks_in_its_bin_along_a_diagonal():
    rng = np.random.default_rng(0)
    u = np.array([1.0, 1.0]) / np.sqrt(2)
    centre = np.array([2.0, 2.0]) + 6.3 * u  # s = 6.3 -> bin 6 of width 1
    cluster = centre + 0.1 * rng.standard_normal((30, 2))
    background = rng.uniform(0, 12, size=(40, 2))
    d = np.asarray(
        line_density(
            np.concatenate([cluster, background]),
            origin=(2.0, 2.0),
            direction=(3.0, 3.0),
            length=10.0,
            band_width=2.0,
            bin_width=1.0,
        )
    )
    assert int(np.argmax(d)) == 6
    assert d[6] * 1.0 * 2.0 >= 30  # count = density x bin area; all cluster cells inside


def test_band_and_segment_limits_are_half_open():
    eps = 1e-9
    o, w, L = np.array([0.0, 5.0]), 2.0, 10.0
    pts = np.array(
        [
            [3.2, 5.0 + 1.0 - eps],  # just inside the upper band edge
            [3.2, 5.0 + 1.0 + eps],  # just outside
            [3.2, 5.0 + 1.0],  # exactly on the upper edge: excluded (half-open)
            [3.2, 5.0 - 1.0],  # exactly on the lower edge: included
            [-eps, 5.0],  # before the start
            [L + eps, 5.0],  # beyond the end
            [L - eps, 5.0],  # last bin
        ]
    )
    d = np.asarray(
        line_density(pts, origin=o, direction=(2.0, 0.0), length=L, band_width=w, bin_width=1.0)
    )
    counts = d * 1.0 * w
    np.testing.assert_allclose(counts[3], 2.0)
    np.testing.assert_allclose(counts[9], 1.0)
    assert counts.sum() == pytest.approx(3.0)


def test_total_along_line_equals_particles_in_band():
    rng = np.random.default_rng(1)
    r = rng.uniform(0, 20, size=(3, 500, 2))
    o, dvec, L, w = np.array([1.0, 3.0]), np.array([0.6, 0.8]), 15.0, 3.0
    k = particle_kymograph(
        r, [0.0, 1.0, 2.0], origin=o, direction=dvec, length=L, band_width=w, bin_width=0.7
    )
    X = k.data.shape[1]
    assert X == round(15.0 / 0.7)
    bw = L / X
    s = (r - o) @ dvec
    nv = np.array([-dvec[1], dvec[0]])
    p = (r - o) @ nv
    inside = (s >= 0) & (s < L) & (p >= -w / 2) & (p < w / 2)
    np.testing.assert_allclose(np.asarray(k.data).sum(axis=1) * bw * w, inside.sum(axis=1))
    np.testing.assert_allclose(np.asarray(k.x_um), (np.arange(X) + 0.5) * bw * 10.0)
    np.testing.assert_allclose(np.asarray(k.t_h), [0.0, 1 / 6, 2 / 6])
    assert k.kind == "particles" and "d0" in k.units


def test_gaussian_kymograph_conserves_count_and_tends_to_hard_bins():
    rng = np.random.default_rng(2)
    # deep inside the band and far from the segment ends: every cell counts exactly once
    r = np.stack([rng.uniform(3, 17, 200), 5.0 + rng.uniform(-0.5, 0.5, 200)], axis=1)
    kw = dict(origin=(0.0, 5.0), direction=(1.0, 0.0), length=20.0, band_width=4.0)
    d = line_density(r, bin_width=1.0, smoothing=0.2, **kw)
    assert float(jnp.sum(d)) * 1.0 * 4.0 == pytest.approx(200.0, rel=1e-12)
    # small sigma: equals hard counts for cells farther than 10 sigma from all bin edges
    s = r[:, 0]
    far = np.abs(s - np.rint(s)) > 1e-3
    hard = line_density(r[far], bin_width=1.0, **kw)
    soft = line_density(r[far], bin_width=1.0, smoothing=1e-4, **kw)
    np.testing.assert_allclose(np.asarray(soft), np.asarray(hard), atol=1e-12)


def test_gaussian_kymograph_gradient_matches_finite_differences_and_jits():
    rng = np.random.default_rng(3)
    r0 = jnp.asarray(rng.uniform(0, 10, size=(2, 40, 2)))
    kw = dict(
        origin=(0.5, 4.0),
        direction=(1.0, 0.3),
        length=8.0,
        band_width=2.5,
        bin_width=0.5,
        smoothing=0.4,
    )
    wts = jnp.asarray(rng.standard_normal((2, 16)))

    @jax.jit
    def f(r):
        return jnp.sum(wts * line_density(r, **kw))

    g = jax.grad(f)(r0)
    for seed in range(3):
        v = jnp.asarray(np.random.default_rng(10 + seed).standard_normal(r0.shape))
        h = 1e-5
        fd = (f(r0 + h * v) - f(r0 - h * v)) / (2 * h)
        assert float(jnp.vdot(g, v)) == pytest.approx(float(fd), rel=1e-6, abs=1e-10)

    t = jnp.array([0.0, 1.0])
    jitted = jax.jit(lambda r: particle_kymograph(r, t, **kw).data)
    np.testing.assert_allclose(
        np.asarray(jitted(r0)), np.asarray(particle_kymograph(r0, t, **kw).data), rtol=1e-12
    )


def test_shrinking_particle_strip_rate_end_to_end():
    # A strip of cells on a 0.2 d0 lattice, |x − 7.5| <= 5 − 0.2 t (t in 1/B): it loses one
    # column at each end per frame, so its extent shrinks by 0.4 d0 per 10 min
    # = 2.4 d0/h = 24 µm/h, at constant density (so a fixed threshold tracks the edges).
    t = np.arange(0.0, 9.0)
    xs = 7.5 + 0.2 * np.arange(-25, 26)
    ys = 7.5 + 0.2 * np.arange(-5, 6)
    frames = []
    for ti in t:
        keep = xs[np.abs(xs - 7.5) <= 5.0 - 0.2 * ti + 1e-9]
        pts = np.stack(np.meshgrid(keep, ys, indexing="ij"), -1).reshape(-1, 2)
        pad = np.full((len(xs) * len(ys) - len(pts), 2), 100.0)  # removed cells, far away
        frames.append(np.concatenate([pts, pad]))
    k = particle_kymograph(
        np.stack(frames),
        t,
        origin=(0.0, 7.5),
        direction=(1.0, 0.0),
        length=15.0,
        band_width=1.0,
        bin_width=0.1,
        smoothing=0.15,
    )
    assert float(jnp.max(k.data)) == pytest.approx(25.0, rel=1e-3)  # 1/0.2² cells per d0²
    res = contraction_rate(k)
    assert res.n_aggregates == 1 and res.n_frames == 9
    assert res.rate_um_per_h == pytest.approx(24.0, rel=1e-6)


def test_frames_input_and_validation():
    class FakeFrames:
        t = jnp.array([0.0, 6.0, 12.0])
        r = jnp.asarray(np.random.default_rng(0).uniform(0, 5, (3, 10, 2)))

    kw = dict(origin=(0.0, 2.5), direction=(1.0, 0.0), length=5.0, band_width=5.0)
    k = particle_kymograph(FakeFrames(), **kw)
    np.testing.assert_allclose(np.asarray(k.t_h), [0.0, 1.0, 2.0])
    assert float(jnp.sum(k.data[0])) * 1.0 * 5.0 == pytest.approx(10.0)
    with pytest.raises(ValueError, match="t is required"):
        particle_kymograph(FakeFrames.r, **kw)
    with pytest.raises(ValueError, match="non-decreasing"):
        particle_kymograph(FakeFrames.r, [0.0, 2.0, 1.0], **kw)
    with pytest.raises(ValueError, match="direction"):
        particle_kymograph(FakeFrames(), **{**kw, "direction": (0.0, 0.0)})
    with pytest.raises(ValueError, match="band_width"):
        particle_kymograph(FakeFrames(), **{**kw, "band_width": -1.0})
    with pytest.raises(ValueError, match="smoothing"):
        particle_kymograph(FakeFrames(), smoothing=0.0, **kw)
    with pytest.raises(ValueError, match="length"):
        particle_kymograph(FakeFrames(), **{**kw, "length": float("nan")})


def test_continuum_kymograph_units_and_mass():
    import continuum as cm

    n, L = 16, 2 * np.pi
    x = (np.arange(n) + 0.5) * L / n
    sol = cm.solve(cm.MaxwellParams(), 1 + 0.3 * np.cos(x), None, 0.5, solver="tsit5", n_save=5)
    k = continuum_kymograph(sol, length_unit_um=10.0, time_unit_h=1 / 6)
    assert k.data.shape == (5, n) and k.t_h.shape == (5,) and k.x_um.shape == (n,)
    np.testing.assert_allclose(np.asarray(k.x_um), 10.0 * x, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(k.t_h), np.linspace(0, 0.5, 5) / 6, rtol=1e-12)
    assert k.dx_um == pytest.approx(10.0 * L / n)
    mass = np.asarray(k.data).sum(axis=1) * k.dx_um / 10.0
    np.testing.assert_allclose(mass, mass[0], rtol=1e-6)
    assert mass[0] == pytest.approx(L, rel=1e-12)  # ∫(1 + 0.3 cos) over a period
    # the density actually evolved
    assert np.max(np.abs(np.asarray(k.data[-1] - k.data[0]))) > 1e-3
    with pytest.raises(ValueError, match="length_unit_um"):
        continuum_kymograph(sol, length_unit_um=0.0)


def _kymo():
    t = np.arange(6) * 0.25 + 1.0
    x = np.arange(40) * 2.0 + 5.0
    data = np.exp(-(((x[None] - 45.0) / (20.0 - 2.0 * t[:, None])) ** 2))
    data[0, 0] = 2.0  # marks the first frame (top row)
    return Kymograph(data, t, x, kind="test", line="a line", units="a.u.")


@pytest.mark.parametrize(
    ("name", "bits"), [("k.png", 16), ("k.png", 8), ("k.tif", 16), ("k.tiff", 8)]
)
def test_raw_image_round_trip(tmp_path, name, bits):
    k = _kymo()
    path = save_kymograph(k, tmp_path / name, bit_depth=bits)
    with Image.open(path) as img:
        assert img.size == (40, 6)  # one pixel per bin and frame
        arr = np.asarray(img)
    assert arr.dtype == (np.uint16 if bits == 16 else np.uint8)
    assert arr[0, 0] == 2**bits - 1  # earliest frame on top
    back = read_kymograph_image(path)  # pixel size and frame interval from the metadata
    np.testing.assert_allclose(back.t_h, k.t_h, rtol=1e-12)
    np.testing.assert_allclose(back.x_um, k.x_um, rtol=1e-12)
    ref = (k.data - k.data.min()) / (k.data.max() - k.data.min())
    np.testing.assert_allclose(back.data, ref, atol=0.51 / (2**bits - 1))
    assert back.line == "a line"
    # explicit values win over the embedded ones
    over = read_kymograph_image(path, pixel_size_um=1.0, frame_interval_min=30.0)
    assert over.dx_um == pytest.approx(1.0) and over.dt_h == pytest.approx(0.5)


def test_inverted_image_reads_back_bright(tmp_path):
    k = _kymo()
    path = save_kymograph(k, tmp_path / "dark.tif", invert=True)
    assert np.asarray(Image.open(path))[0, 0] == 0  # dark aggregate on a bright background
    ref = (k.data - k.data.min()) / (k.data.max() - k.data.min())
    np.testing.assert_allclose(read_kymograph_image(path).data, ref, atol=1e-4)
    np.testing.assert_allclose(read_kymograph_image(path, dark=False).data, 1 - ref, atol=1e-4)
    with Image.open(path) as img:
        meta = json.loads(img.tag_v2[270])[META_KEY]
    assert meta["pixel_size_um"] == pytest.approx(2.0)
    assert meta["frame_interval_min"] == pytest.approx(15.0)
    assert meta["dark"] is True


def test_figure_with_axes_and_save_errors(tmp_path):
    k = _kymo()
    fig = save_kymograph(k, tmp_path / "fig.png", axes=True, cmap="viridis")
    with Image.open(fig) as img:
        assert img.size[0] > 200 and img.mode in ("RGBA", "RGB")
    # a figure carries no calibration (and is colour: converted with a warning)
    with pytest.raises(KymographError, match="pixel_size_um"), pytest.warns(UserWarning):
        read_kymograph_image(fig)
    with pytest.raises(ValueError, match="cmap"):
        save_kymograph(k, tmp_path / "x.png", cmap="viridis")
    with pytest.raises(ValueError, match=r"\.png, \.tif"):
        save_kymograph(k, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="bit_depth"):
        save_kymograph(k, tmp_path / "x.png", bit_depth=12)
    bad = k._replace(data=np.where(k.data > 0.5, np.nan, k.data))
    with pytest.raises(ValueError, match="NaN"):
        save_kymograph(bad, tmp_path / "x.png")
    uneven = k._replace(t_h=k.t_h**2)
    with pytest.raises(ValueError, match="uniformly spaced"):
        save_kymograph(uneven, tmp_path / "x.png")
