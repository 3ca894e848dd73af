"""Contraction rate from kymographs: synthetic images with known rates, errors, soft rate."""

import json
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from jaxnodule.internal import (
    Kymograph,
    KymographError,
    contraction_rate,
    otsu_threshold,
    read_kymograph_image,
    soft_contraction_rate,
    soft_extent,
)
from jaxnodule.internal import rate_main as rate_main

PX_UM = 2.0  # pixel size
DT_MIN = 12.0  # frame interval: 51 frames over 10 h
T_H = np.arange(51) * DT_MIN / 60.0
X_PIX = 250


def _bands(widths_and_centres, *, blur_px=3.0, noise=0.03, bg=0.1, fg=0.8, seed=0, t=T_H):
    """(T, X) kymograph of bright bands (exact area coverage per pixel of width PX_UM),
    Gaussian-blurred along x and with additive Gaussian noise. Pixel j sits at j·PX_UM,
    as read_kymograph_image places it. A centre may be a function of t (a moving band);
    where bands overlap, the coverage is capped at one (their union)."""
    e = (np.arange(X_PIX + 1) - 0.5) * PX_UM
    cover = np.zeros((t.size, X_PIX))
    for centre, width in widths_and_centres:
        w = np.broadcast_to(width(t), t.shape)
        c = centre(t) if callable(centre) else centre
        lo, hi = c - w / 2, c + w / 2
        cover += np.clip(np.minimum(e[1:], hi[:, None]) - np.maximum(e[:-1], lo[:, None]), 0, None)
    img = bg + (fg - bg) * np.minimum(cover / PX_UM, 1.0)
    if blur_px > 0:
        rad = int(4 * blur_px)
        k = np.exp(-0.5 * (np.arange(-rad, rad + 1) / blur_px) ** 2)
        k /= k.sum()
        pad = np.pad(img, ((0, 0), (rad, rad)), mode="edge")
        img = sum(w * pad[:, i : i + X_PIX] for i, w in enumerate(k))
    return img + noise * np.random.default_rng(seed).standard_normal(img.shape)


def _linear(w0, w1, t1=10.0):
    return lambda t: w0 + (w1 - w0) * t / t1


def _write(path, img, bits):
    full = 2**bits - 1
    pix = np.clip(np.rint(img * full), 0, full).astype(np.uint8 if bits == 8 else np.uint16)
    Image.fromarray(pix).save(path)
    return path


ONE_BAND = [(250.0, _linear(300.0, 100.0))]  # 300 µm -> 100 µm over 10 h: 20 µm/h


@pytest.mark.parametrize(("name", "bits"), [("k.png", 8), ("k.tif", 16)])
def test_known_rate_recovered_from_png_and_tiff(tmp_path, name, bits):
    path = _write(tmp_path / name, _bands(ONE_BAND), bits)
    kymo = read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    assert kymo.data.shape == (51, X_PIX) and kymo.t_h[-1] == pytest.approx(10.0)
    res = contraction_rate(kymo)
    assert res.n_aggregates == 1 and res.n_frames == 51
    assert res.t_window_h == pytest.approx((0.0, 10.0))
    assert res.rate_um_per_h == pytest.approx(20.0, rel=0.02)
    # the standard error is a real error bar: the truth lies within 4 of them
    assert 0 < res.stderr_um_per_h < 0.2
    assert abs(res.rate_um_per_h - 20.0) < 4 * res.stderr_um_per_h
    # the edges are where they were drawn (to a pixel), both moving at 10 µm/h
    # half height of the blurred step is the step; the edge's plateau is taken within 8 px
    # of the detected start, where the 3 px blur is not quite at the plateau: 1.2 µm out
    assert res.extent_um[0, 0] == pytest.approx(300.0, abs=2 * PX_UM)
    assert res.left_um[0, -1] == pytest.approx(200.0, abs=PX_UM)
    assert res.right_um[0, -1] == pytest.approx(300.0, abs=PX_UM)


def test_standard_error_is_calibrated_against_repeats():
    rates, ses = [], []
    x = np.arange(X_PIX) * PX_UM
    for seed in range(12):
        res = contraction_rate(Kymograph(_bands(ONE_BAND, noise=0.05, seed=seed), T_H, x))
        rates.append(res.rate_um_per_h)
        ses.append(res.stderr_um_per_h)
    ratio = np.std(rates, ddof=1) / np.mean(ses)
    assert 0.5 < ratio < 2.0, ratio
    assert np.mean(rates) == pytest.approx(20.0, abs=3 * np.mean(ses))


def test_dark_polarity(tmp_path):
    path = _write(tmp_path / "dark.png", 1.0 - _bands(ONE_BAND), 8)
    res = contraction_rate(
        read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=DT_MIN, dark=True)
    )
    assert res.rate_um_per_h == pytest.approx(20.0, rel=0.02)
    # read as bright, the "aggregate" is the background touching both borders
    kymo = read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    with pytest.raises(KymographError, match="dark=True"):
        contraction_rate(kymo)


def test_two_aggregates_reported_each_and_mean(tmp_path):
    bands = [(380.0, _linear(160.0, 80.0)), (120.0, _linear(180.0, 0.0 + 20.0))]
    path = _write(tmp_path / "two.tif", _bands(bands), 16)
    res = contraction_rate(
        read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    )
    assert res.n_aggregates == 2
    # ordered by position: the left one shrinks at 16 µm/h, the right one at 8 µm/h
    np.testing.assert_allclose(res.rates_um_per_h, [16.0, 8.0], rtol=0.02)
    # inverse-variance weighted mean, and its error widened by the Birge ratio: the two
    # rates differ by far more than their errors (catches the unweighted mean, and an
    # error that ignores the spread between aggregates)
    r, se = res.rates_um_per_h, res.stderrs_um_per_h
    w = 1 / se**2
    mean = float(np.sum(w * r) / np.sum(w))
    birge = math.sqrt(float(np.sum(w * (r - mean) ** 2)) / (len(r) - 1))
    assert birge > 10
    assert res.rate_um_per_h == pytest.approx(mean, rel=1e-12)
    assert res.stderr_um_per_h == pytest.approx(birge / math.sqrt(float(np.sum(w))), rel=1e-12)
    assert 8.0 < res.rate_um_per_h < 16.0
    assert res.extent_um.shape == (2, 51) and res.used.all()


def test_window_selects_the_shrinking_phase():
    # shrinks 300 -> 150 µm in 6 h (25 µm/h), then a plateau
    width = lambda t: np.where(t < 6.0, 300.0 - 25.0 * t, 150.0)  # noqa: E731
    kymo = Kymograph(_bands([(250.0, width)]), T_H, np.arange(X_PIX) * PX_UM)
    full = contraction_rate(kymo)
    assert full.rate_um_per_h < 20.0  # the plateau drags the slope down
    res = contraction_rate(kymo, window=(0.0, 6.0))
    assert res.rate_um_per_h == pytest.approx(25.0, rel=0.02)
    assert res.t_window_h == pytest.approx((0.0, 6.0))
    assert res.n_frames == 31 and res.used.sum() == 31
    # an explicit threshold (fraction of the range for images) is honoured
    thr = contraction_rate(kymo, window=(0.0, 6.0), threshold=0.3)
    assert thr.threshold == 0.3 and thr.rate_um_per_h == pytest.approx(25.0, rel=0.02)


def test_frames_touching_the_border_are_not_fitted():
    # 600 -> 100 µm (50 µm/h): wider than the 500 µm image until t ≈ 2.2 h
    kymo = Kymograph(_bands([(250.0, _linear(600.0, 100.0))]), T_H, np.arange(X_PIX) * PX_UM)
    res = contraction_rate(kymo)
    assert res.rate_um_per_h == pytest.approx(50.0, rel=0.02)
    assert 2.0 <= res.t_window_h[0] <= 2.6
    assert not res.used[0, T_H < 2.0].any() and res.used[0, T_H > 2.6].all()
    # where the band fills the image its edges are reported clipped to the border pixels
    wide = T_H < 1.5
    np.testing.assert_array_equal(res.left_um[0, wide], 0.0)
    np.testing.assert_array_equal(res.right_um[0, wide], (X_PIX - 1) * PX_UM)


def test_otsu_threshold_on_two_populations():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(0.2, 0.02, 5000), rng.normal(0.7, 0.02, 3000)])
    assert 0.3 < otsu_threshold(v) < 0.6
    # two exact levels: the middle of the empty gap between them
    assert otsu_threshold(np.array([0.0] * 10 + [1.0] * 5)) == pytest.approx(0.5, abs=1 / 256)
    with pytest.raises(KymographError, match="contrast"):
        otsu_threshold(np.ones(5))


# ---------------------------------------------------------------- differentiable rate


def _clean_smooth_band(v, t=T_H):
    """Bright band of width 300 − 2 v t (µm) centred at 250 µm: an erf-blurred box
    (σ = 6 µm) in jax.numpy, so it can be differentiated with respect to v."""
    x = jnp.arange(X_PIX) * PX_UM
    half = (300.0 - 2.0 * v * t)[:, None] / 2.0
    s = 6.0 * np.sqrt(2.0)
    prof = 0.5 * (
        jax.scipy.special.erf((x - 250.0 + half) / s)
        - jax.scipy.special.erf((x - 250.0 - half) / s)
    )
    return 0.1 + 0.7 * prof


def test_soft_rate_agrees_with_hard_rate():
    data = _clean_smooth_band(10.0)  # 20 µm/h
    x = np.arange(X_PIX) * PX_UM
    hard = contraction_rate(Kymograph(np.asarray(data), T_H, x)).rate_um_per_h
    soft = float(soft_contraction_rate(data, T_H, x, threshold=0.45, sharpness=30.0))
    assert hard == pytest.approx(20.0, rel=0.01)
    assert soft == pytest.approx(hard, rel=0.03)
    e = soft_extent(data, x, threshold=0.45, sharpness=30.0)
    assert float(e[0]) == pytest.approx(300.0, rel=0.02)
    # defaults (mid-range threshold) and a window given as frame weights
    assert float(soft_contraction_rate(data, T_H, x)) == pytest.approx(20.0, rel=0.03)
    w = (T_H <= 5.0).astype(float)
    assert float(soft_contraction_rate(data, T_H, x, weights=w)) == pytest.approx(20, rel=0.03)


def test_soft_rate_gradient_matches_finite_differences():
    x = np.arange(X_PIX) * PX_UM

    def rate_of_speed(v):
        return soft_contraction_rate(_clean_smooth_band(v), T_H, x, threshold=0.45, sharpness=30.0)

    v0 = 10.0
    g = float(jax.grad(rate_of_speed)(v0))
    h = 1e-4
    fd = float((rate_of_speed(v0 + h) - rate_of_speed(v0 - h)) / (2 * h))
    assert g == pytest.approx(fd, rel=1e-5)
    assert g == pytest.approx(2.0, rel=0.03)  # d(rate)/dv: both edges move at v

    data = jnp.asarray(_bands(ONE_BAND, noise=0.02, seed=4))

    def f(d):
        return soft_contraction_rate(d, T_H, x, threshold=0.45, sharpness=20.0)

    gd = jax.grad(f)(data)
    for seed in range(3):
        dv = jnp.asarray(np.random.default_rng(seed).standard_normal(data.shape))
        h = 1e-6
        fd = (f(data + h * dv) - f(data - h * dv)) / (2 * h)
        assert float(jnp.vdot(gd, dv)) == pytest.approx(float(fd), rel=1e-5)


# ---------------------------------------------------------------- bad input


def test_file_errors_name_the_problem(tmp_path):
    kw = dict(pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    with pytest.raises(KymographError, match="does not exist"):
        read_kymograph_image(tmp_path / "missing.png", **kw)
    with pytest.raises(KymographError, match="not a file"):
        read_kymograph_image(tmp_path, **kw)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"this is not an image")
    with pytest.raises(KymographError, match="not an image Pillow can read"):
        read_kymograph_image(junk, **kw)
    blank = _write(tmp_path / "blank.png", np.full((10, 20), 0.5), 8)
    with pytest.raises(KymographError, match="no contrast"):
        read_kymograph_image(blank, **kw)
    short = _write(tmp_path / "short.png", np.eye(2, 20), 8)
    with pytest.raises(KymographError, match="at least 3 frames.*transpose"):
        read_kymograph_image(short, **kw)
    narrow = _write(tmp_path / "narrow.png", np.eye(10, 2), 8)
    with pytest.raises(KymographError, match="pixel"):
        read_kymograph_image(narrow, **kw)
    stack = tmp_path / "stack.tif"
    frames = [Image.fromarray(np.eye(8, dtype=np.uint8) * 255) for _ in range(3)]
    frames[0].save(stack, save_all=True, append_images=frames[1:])
    with pytest.raises(KymographError, match="holds 3 images"):
        read_kymograph_image(stack, **kw)
    nan_tif = tmp_path / "nan.tif"
    arr = np.eye(8, dtype=np.float32)
    arr[2, 3] = np.nan
    Image.fromarray(arr).save(nan_tif)
    with pytest.raises(KymographError, match="non-finite"):
        read_kymograph_image(nan_tif, **kw)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "abc", True])
def test_calibration_errors_name_the_parameter(tmp_path, bad):
    path = _write(tmp_path / "k.png", np.eye(5, 9), 8)
    with pytest.raises(KymographError, match="pixel_size_um.*--pixel-size"):
        read_kymograph_image(path, pixel_size_um=bad, frame_interval_min=DT_MIN)
    with pytest.raises(KymographError, match="frame_interval_min.*--frame-interval"):
        read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=bad)


def test_missing_calibration_and_colour_image(tmp_path):
    path = _write(tmp_path / "k.png", np.eye(5, 9), 8)
    with pytest.raises(KymographError, match="pixel_size_um is required"):
        read_kymograph_image(path, frame_interval_min=DT_MIN)
    with pytest.raises(KymographError, match="frame_interval_min is required"):
        read_kymograph_image(path, pixel_size_um=PX_UM)
    # colour is accepted: converted by luminance, with a warning
    img = _bands(ONE_BAND)
    rgb = np.stack([img, 0.5 * img, 0.2 * img], axis=-1)
    Image.fromarray(np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)).save(tmp_path / "c.png")
    with pytest.warns(UserWarning, match="luminance"):
        kymo = read_kymograph_image(
            tmp_path / "c.png", pixel_size_um=PX_UM, frame_interval_min=DT_MIN
        )
    assert kymo.data.ndim == 2
    assert contraction_rate(kymo).rate_um_per_h == pytest.approx(20.0, rel=0.02)
    # gray stored as RGB (all channels equal): no warning
    gray3 = np.repeat(np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)[..., None], 3, -1)
    Image.fromarray(gray3).save(tmp_path / "g.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_kymograph_image(tmp_path / "g.png", pixel_size_um=PX_UM, frame_interval_min=DT_MIN)


def test_rate_parameter_errors():
    x = np.arange(X_PIX) * PX_UM
    kymo = Kymograph(_bands(ONE_BAND), T_H, x)
    with pytest.raises(KymographError, match="window"):
        contraction_rate(kymo, window=(5.0, 1.0))
    with pytest.raises(KymographError, match="window"):
        contraction_rate(kymo, window=(float("nan"), 1.0))
    with pytest.raises(KymographError, match="window.*holds 1 frame"):
        contraction_rate(kymo, window=(1.0, 1.1))
    with pytest.raises(KymographError, match="min_frames"):
        contraction_rate(kymo, min_frames=2)
    with pytest.raises(KymographError, match="threshold"):
        contraction_rate(kymo, threshold=5.0)
    with pytest.raises(KymographError, match="threshold"):
        contraction_rate(kymo, threshold=float("nan"))
    with pytest.raises(KymographError, match="empty"):
        contraction_rate(Kymograph(np.zeros((0, 4)), np.zeros(0), np.arange(4.0)))
    with pytest.raises(KymographError, match="no contrast"):
        contraction_rate(Kymograph(np.ones((5, 4)), np.arange(5.0), np.arange(4.0)))
    with pytest.raises(KymographError, match="at least 3 frames"):
        contraction_rate(Kymograph(np.eye(2, 4), np.arange(2.0), np.arange(4.0)))
    with pytest.raises(KymographError, match="non-finite"):
        contraction_rate(kymo._replace(data=np.where(kymo.data > 0.7, np.nan, kymo.data)))
    with pytest.raises(KymographError, match="t_h"):
        contraction_rate(kymo._replace(t_h=T_H[::-1]))
    with pytest.raises(KymographError, match="must be a Kymograph"):
        contraction_rate(np.eye(5))


MAGIC = [b"", b"\x89PNG\r\n\x1a\n", b"II*\x00", b"MM\x00*", b"GIF89a", b"BM", b"\xff\xd8\xff"]


@pytest.mark.filterwarnings("ignore::UserWarning")  # Pillow warns about corrupt EXIF
@settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(head=st.sampled_from(MAGIC), body=st.binary(max_size=300))
def test_fuzz_random_bytes_raise_only_kymograph_error(tmp_path, head, body):
    path = tmp_path / "fuzz.img"
    path.write_bytes(head + body)
    try:
        read_kymograph_image(path, pixel_size_um=1.0, frame_interval_min=1.0)
    except KymographError:
        pass


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 1.0, np.nan]),
)


@settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    shape=st.tuples(st.integers(0, 7), st.integers(0, 9)),
    data=st.data(),
    as_image=st.booleans(),
)
def test_fuzz_small_arrays_raise_only_kymograph_error(tmp_path, shape, data, as_image):
    n = shape[0] * shape[1]
    kind = data.draw(st.sampled_from(["random", "constant", "nan", "binary"]))
    if kind == "random":
        arr = np.array(data.draw(st.lists(_values, min_size=n, max_size=n)), dtype=float)
    elif kind == "constant":
        arr = np.full(n, data.draw(_values))
    elif kind == "nan":
        arr = np.full(n, np.nan)
    else:
        arr = np.array(data.draw(st.lists(st.sampled_from([0.0, 1.0]), min_size=n, max_size=n)))
    arr = arr.reshape(shape)
    try:
        if as_image and arr.size:
            path = tmp_path / "fuzz.tif"
            Image.fromarray(arr.astype(np.float32)).save(path)
            kymo = read_kymograph_image(path, pixel_size_um=1.0, frame_interval_min=6.0)
        else:
            kymo = Kymograph(arr, np.arange(shape[0]) * 0.1, np.arange(shape[1]) * 1.0)
        res = contraction_rate(kymo)
        assert np.isfinite(res.rate_um_per_h) and res.n_aggregates >= 1
    except KymographError:
        pass


# ---------------------------------------------------------------- edges, exactly


def _ramp_rows(lefts, rights, n=120, ramp=(0.2, 0.4, 0.6, 0.8)):
    """Rows of zeros with plateaus of 1 on [L, R] reached by linear ramps of 4 pixels:
    pixels L..L+3 and R-3..R hold 0.2, 0.4, 0.6, 0.8 (mirrored on the right)."""
    rows = np.zeros((len(lefts), n))
    for i, (L, R) in enumerate(zip(lefts, rights, strict=True)):
        for a, b in zip(L, R, strict=True):
            rows[i, a : b + 1] = 1.0
            rows[i, a : a + 4] = ramp
            rows[i, b - 3 : b + 1] = ramp[::-1]
    return rows


def test_edges_sit_where_the_linear_ramps_cross_their_levels():
    """Noise-free rows, no smoothing, where every level's crossing is known in closed form
    (pixel j at j · 2 µm). At a threshold of 0.35 the left ramp 0.2 → 0.4 is crossed
    three quarters of the way, at L + 0.75 px, the right one at R − 0.75 px (0.25 would
    not do: there (thr − v0) and thr · v0 are both 0.05, and a mutant survived). The half-height
    edges (the default): the background is 0 and the edge's plateau 1, so the level is 0.5,
    crossed half way between 0.4 and 0.6: L + 1.5 and R − 1.5 px. Two aggregates 3 px
    apart: the background of each facing edge is taken from the gap only (a window
    reaching into the neighbour would see its ramp and move the edge). Catches wrong
    interpolation fractions and windows that cross into the next run."""
    L = np.array([20, 22, 24, 26, 28])
    R = np.array([60, 58, 56, 54, 52])
    t = np.arange(5) * 0.5
    x = np.arange(120) * PX_UM
    kymo = Kymograph(_ramp_rows([[v] for v in L], [[v] for v in R]), t, x)
    at = contraction_rate(kymo, threshold=0.35, edge_window_px=0, smooth_px=0.0)
    np.testing.assert_allclose(at.left_um[0], (L + 0.75) * PX_UM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(at.right_um[0], (R - 0.75) * PX_UM, rtol=0, atol=1e-12)
    half = contraction_rate(kymo, smooth_px=0.0)
    np.testing.assert_allclose(half.left_um[0], (L + 1.5) * PX_UM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(half.right_um[0], (R - 1.5) * PX_UM, rtol=0, atol=1e-12)
    assert half.rate_um_per_h == pytest.approx(4 * PX_UM / 0.5, rel=1e-12)  # 4 px per 0.5 h
    # a run found above 0.7 starts at the 0.8 pixel: the half-height edge lies outside it,
    # and is found by walking out while the row is above the level
    high = contraction_rate(kymo, threshold=0.7, smooth_px=0.0)
    np.testing.assert_allclose(high.left_um[0], (L + 1.5) * PX_UM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(high.right_um[0], (R - 1.5) * PX_UM, rtol=0, atol=1e-12)
    # two aggregates, the gap between them 3 px of zeros (not bridged: merge gap 2)
    two = _ramp_rows([[20, 64]] * 5, [[60, 100]] * 5)
    two[:, 61:64] = 0.0  # pixels 61-63: the gap (the first run ends at 60)
    res = contraction_rate(Kymograph(two, t, x), smooth_px=0.0)
    assert res.n_aggregates == 2 and res.events == ()
    np.testing.assert_allclose(res.right_um[0], (60 - 1.5) * PX_UM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.left_um[1], (64 + 1.5) * PX_UM, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- fusion and fission


def _max_step(res, a):
    """Largest change of aggregate a's extent between consecutive segmented frames, µm."""
    e = res.extent_um[a][np.isfinite(res.extent_um[a])]
    return float(np.max(np.abs(np.diff(e))))


def test_fusing_aggregates_end_and_the_fused_one_is_measured_on_its_own():
    """Two bands 100 − 2t µm wide (2 µm/h each) approach at 10 µm/h each and touch at
    t ≈ 5.6 h; their union then shrinks at 2·10 + 2 = 22 µm/h. Before splitting tracks,
    the fused run continued one of the two tracks: its extent jumped from ~90 to ~180 µm
    and its fitted slope mixed both regimes (the mutant this catches). Per-frame change of
    a true extent here: at most 22 µm/h × 0.2 h = 4.4 µm."""
    w = _linear(100.0, 80.0)
    bands = [(lambda t: 150.0 + 10.0 * t, w), (lambda t: 350.0 - 10.0 * t, w)]
    res = contraction_rate(Kymograph(_bands(bands), T_H, np.arange(X_PIX) * PX_UM))
    assert res.n_aggregates == 3
    for a in range(3):
        assert _max_step(res, a) < 4.4 + 2 * PX_UM, (a, _max_step(res, a))
    pre = [a for a in range(3) if res.fate[a] == "fusion"]
    (post,) = [a for a in range(3) if res.origin[a] == "fusion"]
    np.testing.assert_allclose(res.rates_um_per_h[pre], [2.0, 2.0], atol=0.5)
    assert res.rates_um_per_h[post] == pytest.approx(22.0, rel=0.03)
    (ev,) = res.events
    assert ev.kind == "fusion" and sorted(ev.parents) == pre and ev.children == (post,)
    assert [res.origin[a] for a in pre] == ["first frame"] * 2
    # Recorded before the bands touch (5.6 h): once their blurred tails (σ = 6 µm) add up
    # to the detection level between them, bg + 5 noise widths ≈ 12 % of the step after
    # the 1 px smoothing: 2 Φ(−g/12 µm) · 0.7 > 0.085 at a gap g < 18.6 µm, t > 4.5 h
    assert 4.0 <= ev.t_h <= 5.0 and ev.t_h == T_H[ev.frame]
    assert res.used[post, : ev.frame].sum() == 0 and res.used[pre][:, ev.frame :].sum() == 0


def test_a_splitting_aggregate_ends_and_each_piece_is_measured():
    """Two overlapping bands 80 − 2t µm wide move apart at 6 µm/h each: their union
    spreads at −10 µm/h until a gap opens at t ≈ 5.7 h (seen in the image later, once it
    is clear of the blur); then each piece shrinks at 2 µm/h.
    Before, the parent track went on spanning both pieces and the gap, so the one rate
    reported was the spreading −10 µm/h, and the pieces were never measured (the mutant)."""
    w = _linear(80.0, 60.0)
    bands = [(lambda t: 250.0 - 6.0 * t, w), (lambda t: 250.0 + 6.0 * t, w)]
    res = contraction_rate(Kymograph(_bands(bands), T_H, np.arange(X_PIX) * PX_UM))
    assert res.n_aggregates == 3
    (parent,) = [a for a in range(3) if res.fate[a] == "fission"]
    kids = [a for a in range(3) if res.origin[a] == "fission"]
    np.testing.assert_allclose(res.rates_um_per_h[kids], [2.0, 2.0], atol=0.6)
    assert res.rates_um_per_h[parent] == pytest.approx(-10.0, rel=0.05)
    assert all(_max_step(res, a) < 2.0 + 2 * PX_UM for a in range(3))
    (ev,) = res.events
    assert ev.kind == "fission" and ev.parents == (parent,) and sorted(ev.children) == kids
    # the gap 14 t − 80 µm must exceed the 18.6 µm that blurred tails bridge at the
    # detection level (see the fusion test) plus the 2 px (4 µm) merge gap: t ≈ 7.3 h
    assert 6.8 <= ev.t_h <= 7.8
    rows = res.aggregates()
    assert [r["origin"] for r in rows] == list(res.origin) and rows[parent]["fate"] == "fission"
    assert rows[kids[0]]["t0_h"] == pytest.approx(ev.t_h)


def test_a_noisy_dip_inside_an_aggregate_is_bridged_not_split():
    """A 300 → 100 µm band with a one-pixel notch below the threshold in every fourth
    frame: with the default merge_gap_px = 2 it is one aggregate, one rate; without
    bridging each of the 13 notches is a fission and then a fusion, and the aggregate is
    lost in 3-frame fragments."""
    img = _bands(ONE_BAND, noise=0.0)
    img[::4, 125] = 0.1  # the notch, at the band's centre
    kymo = Kymograph(img, T_H, np.arange(X_PIX) * PX_UM)
    res = contraction_rate(kymo, smooth_px=0.0)
    assert res.n_aggregates == 1 and res.events == ()
    assert res.rate_um_per_h == pytest.approx(20.0, rel=0.02)
    raw = contraction_rate(kymo, smooth_px=0.0, merge_gap_px=0, min_frames=3)
    kinds = {e.kind for e in raw.events}
    assert kinds == {"fusion", "fission"} and len(raw.events) == 25  # 13 notches, the
    assert raw.n_aggregates == 12  # first in frame 0; 12 unnotched 3-frame stretches
    # a second band far to the left, the notch only in the right one: the bridge joins
    # the right band's two halves, not the left band to the right band's far half
    two = _bands([(70.0, lambda t: 60.0 + 0 * t), (330.0, _linear(240.0, 100.0))], noise=0.0)
    two[::4, 165] = 0.1  # the notch, at the right band's centre (330 µm)
    res2 = contraction_rate(Kymograph(two, T_H, np.arange(X_PIX) * PX_UM), smooth_px=0.0)
    assert res2.n_aggregates == 2 and res2.events == ()
    np.testing.assert_allclose(res2.rates_um_per_h, [0.0, 14.0], atol=0.3)
    with pytest.raises(KymographError, match="merge_gap_px=-1 must be an integer >= 0"):
        contraction_rate(kymo, merge_gap_px=-1)


# ---------------------------------------------------------------- CLI


def test_cli_json_and_text(tmp_path, capsys):
    path = _write(tmp_path / "k.png", _bands(ONE_BAND), 8)
    args = [str(path), "--pixel-size", str(PX_UM), "--frame-interval", str(DT_MIN)]
    assert rate_main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"rate_um_per_h", "stderr_um_per_h", "window_h", "n_frames", "n_aggregates"}
    assert out["rate_um_per_h"] == pytest.approx(20.0, rel=0.02)
    assert out["window_h"] == pytest.approx([0.0, 10.0]) and out["n_frames"] == 51
    assert out["n_aggregates"] == 1 and out["stderr_um_per_h"] > 0
    assert rate_main([*args, "--window", "2", "8", "--threshold", "0.4"]) == 0
    text = capsys.readouterr().out
    assert "µm/h" in text and "window: 2-8 h" in text
    rate = float(text.split("contraction rate:")[1].split()[0])
    assert rate == pytest.approx(20.0, rel=0.02)

    dark = _write(tmp_path / "d.png", 1.0 - _bands(ONE_BAND), 8)
    assert (
        rate_main([str(dark), "--pixel-size", "2", "--frame-interval", "12", "--dark", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out)["rate_um_per_h"] == pytest.approx(20, rel=0.02)


def test_cli_writes_the_aggregate_table_and_the_edges(tmp_path, capsys):
    """--csv and --extents-csv hold what contraction_rate measured (read back and compared
    with the Python result), and the events are printed and in the JSON."""
    import csv

    w = _linear(100.0, 80.0)
    bands = [(lambda t: 150.0 + 10.0 * t, w), (lambda t: 350.0 - 10.0 * t, w)]
    img = _bands(bands)
    path = _write(tmp_path / "fuse.tif", img, 16)
    kymo = read_kymograph_image(path, pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    ref = contraction_rate(kymo)
    args = [str(path), "--pixel-size", str(PX_UM), "--frame-interval", str(DT_MIN)]
    agg, ext = tmp_path / "agg.csv", tmp_path / "ext.csv"
    assert rate_main([*args, "--csv", str(agg), "--extents-csv", str(ext), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["kind"] for e in out["events"]] == ["fusion"]
    (post,) = [r for r in out["aggregates"] if r["origin"] == "fusion"]
    assert out["events"][0]["children"] == [post["aggregate"]]
    rows = list(csv.DictReader(agg.open(encoding="utf-8")))
    assert len(rows) == ref.n_aggregates == 3
    for r, a in zip(rows, range(3), strict=True):
        assert float(r["rate_um_per_h"]) == pytest.approx(ref.rates_um_per_h[a], rel=1e-12)
        assert int(r["n_frames"]) == ref.used[a].sum() and r["fate"] == ref.fate[a]
    edges = list(csv.DictReader(ext.open(encoding="utf-8")))
    assert len(edges) == int(np.isfinite(ref.extent_um).sum())
    e0 = [e for e in edges if e["aggregate"] == str(post["aggregate"])]
    i = np.flatnonzero(np.isfinite(ref.extent_um[post["aggregate"] - 1]))
    np.testing.assert_allclose([float(e["t_h"]) for e in e0], ref.t_h[i], rtol=1e-15)
    np.testing.assert_allclose(
        [float(e["extent_um"]) for e in e0], ref.extent_um[post["aggregate"] - 1, i], rtol=1e-15
    )
    assert rate_main(args) == 0
    text = capsys.readouterr().out
    assert "fusion at 4.4 h: 1, 3 -> 2" in text and "(fusion to last frame)" in text


def test_cli_errors_are_value_errors(tmp_path):
    path = _write(tmp_path / "k.png", _bands(ONE_BAND), 8)
    with pytest.raises(ValueError, match="--pixel-size"):
        rate_main([str(path), "--pixel-size", "0", "--frame-interval", "12"])
    with pytest.raises(ValueError, match="--frame-interval"):
        rate_main([str(path), "--pixel-size", "2"])
    with pytest.raises(ValueError, match="does not exist"):
        rate_main([str(tmp_path / "nope.png"), "--pixel-size", "2", "--frame-interval", "12"])
    with pytest.raises(ValueError, match="window"):
        rate_main([str(path), "--pixel-size", "2", "--frame-interval", "12", "--window", "5", "1"])


def _ar1(rho, sigma, n, rng):
    """A stationary AR(1) series: e_i = rho e_{i-1} + sigma ξ_i."""
    e = np.empty(n)
    e[0] = sigma * rng.standard_normal() / math.sqrt(1 - rho**2)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + sigma * rng.standard_normal()
    return e


def test_standard_error_covers_the_truth_when_the_edges_wander():
    """95 % intervals (rate ± 1.96 se) over 300 independent kymographs whose extent
    wanders as AR(1) with ρ = 0.5 around 300 − 20 t µm (innovations 3 µm), plus the pixel
    noise. Measured: coverage 0.90, sd of (rate − 20)/se 1.19; the plain OLS error that
    assumes independent frames gives 0.71 and 1.88 (the mutant this catches). Tolerance:
    coverage ≥ 0.85 (binomial s.e. 0.017 at 300 replicates)."""
    x = np.arange(X_PIX) * PX_UM
    z = []
    for seed in range(300):
        e = _ar1(0.5, 3.0, T_H.size, np.random.default_rng(1000 + seed))
        band = [(250.0, lambda t, e=e: 300.0 - 20.0 * t + e)]
        res = contraction_rate(Kymograph(_bands(band, seed=seed), T_H, x, kind="image"))
        z.append((res.rate_um_per_h - 20.0) / res.stderr_um_per_h)
    z = np.asarray(z)
    coverage = float(np.mean(np.abs(z) <= 1.96))
    assert 0.85 <= coverage <= 0.99, coverage
    assert np.std(z) < 1.35, np.std(z)


def test_photobleaching_does_not_read_as_contraction():
    """A band of constant width (true rate 0) whose signal and background fade as
    exp(−t / 4 h) over a camera offset: one global threshold sees it shrink (the mutant:
    bleach_correction off), the simple-ratio correction does not; a compacting band
    (300 → 100 µm at constant total signal, so it brightens) fading the same way gives,
    corrected, the rate of the same movie without fading."""
    x = np.arange(X_PIX) * PX_UM
    fade = np.exp(-T_H / 4.0)[:, None]

    def faded(bands, seed):
        clean = _bands(bands, noise=0.0, seed=seed)
        rng = np.random.default_rng(seed)
        return 0.05 + fade * clean + 0.01 * rng.standard_normal(clean.shape)

    steady = Kymograph(faded([(250.0, lambda t: 200.0 + 0 * t)], 0), T_H, x, kind="image")
    res = contraction_rate(steady, bleach_correction=True)
    assert abs(res.rate_um_per_h) < 4 * res.stderr_um_per_h, res.rate_um_per_h  # 0.07 ± 0.05
    naive = contraction_rate(steady, threshold="otsu", edge_window_px=0)  # one threshold
    assert naive.rate_um_per_h > 5.0  # what a fading movie did before
    # The default, a detection threshold per frame and half-height edges, is fooled far
    # less: measured 0.65 ± 0.06 µm/h against 14.9. Not 0: the detection threshold is a
    # fixed number of noise widths, so as the band fades its detected start moves up the
    # blurred ramp (3 px), and with it the 8 px window that gives the edge's plateau.
    plain = contraction_rate(steady)
    assert abs(plain.rate_um_per_h) < 1.0, plain.rate_um_per_h
    width = _linear(300.0, 100.0)
    clean = _bands(ONE_BAND, noise=0.0, bg=0.0, fg=1.0)
    compact = 0.1 + 0.7 * clean * (300.0 / width(T_H))[:, None]  # conserved signal
    rng = np.random.default_rng(1)
    noise = 0.01 * rng.standard_normal(compact.shape)
    # the reference: the same movie without fading, measured plainly
    unfaded = contraction_rate(Kymograph(0.05 + compact + noise, T_H, x, kind="image"))
    faded_ = Kymograph(0.05 + fade * compact + noise, T_H, x, kind="image")
    corrected = contraction_rate(faded_, bleach_correction=True)
    both = math.hypot(corrected.stderr_um_per_h, unfaded.stderr_um_per_h)
    assert abs(corrected.rate_um_per_h - unfaded.rate_um_per_h) < 4 * both
    # Half-height edges read the brightening band right, faded or not (measured 19.99 and
    # 19.91 µm/h); one threshold for all frames with edges at it reads it slow (below 20
    # with any one level: the blurred edges move out as the band brightens) and the
    # faded one far off: the old method, the mutant
    for kymo in (faded_, Kymograph(0.05 + compact + noise, T_H, x, kind="image")):
        res = contraction_rate(kymo)
        assert abs(res.rate_um_per_h - 20.0) < max(4 * res.stderr_um_per_h, 0.2)
    old = contraction_rate(faded_, threshold="otsu", edge_window_px=0)
    assert abs(old.rate_um_per_h - unfaded.rate_um_per_h) > 2.0
