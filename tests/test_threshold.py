"""The rate estimator's levels and frame corrections, each against a closed form or an
independent implementation (``jaxnodule/_observables/_threshold.py``).

test_rate.py holds these helpers only through whole kymographs, where a rate within 2 %
cannot tell a wrong noise width or a shifted histogram centre from the right one: the
mutation run of the module (docs/testing.md) left 17 of 39 mutants alive before this file.
"""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

import jaxnodule.internal as jni


def _otsu_brute_force(values, nbins=256):
    """Otsu's method spelled out: every split of the histogram, its class means by
    np.average over the bin centres, the split of largest between-class variance; ties
    resolved to the middle of the tied edges (the documented rule)."""
    v = np.asarray(values, float).ravel()
    hist, edges = np.histogram(v, bins=nbins, range=(v.min(), v.max()))
    centres = (edges[:-1] + edges[1:]) / 2
    scores = []
    for k in range(nbins - 1):  # class 0 = bins 0..k, threshold = edges[k + 1]
        n0, n1 = hist[: k + 1].sum(), hist[k + 1 :].sum()
        if n0 == 0 or n1 == 0:
            scores.append(-np.inf)
            continue
        m0 = np.average(centres[: k + 1], weights=hist[: k + 1])
        m1 = np.average(centres[k + 1 :], weights=hist[k + 1 :])
        scores.append(n0 * n1 * (m0 - m1) ** 2)
    scores = np.array(scores)
    tied = np.flatnonzero(scores >= scores.max() * (1 - 1e-12))
    return 0.5 * (edges[tied[0] + 1] + edges[tied[-1] + 1])


def test_otsu_of_two_values_is_the_middle_of_the_gap():
    # every split between the two occupied bins ties: the middle of edges 1 and 255
    v = np.r_[np.zeros(40), np.ones(60)]
    assert jni.otsu_threshold(v) == pytest.approx(0.5, abs=1e-15)


def test_otsu_that_isolates_one_bright_pixel():
    # {0 ×50, 0.1 ×50, 1 ×1}: splitting off the single bright pixel (between-class
    # variance 100·1·0.95² = 90) beats splitting 0 from {0.1, 1} (50·51·0.1176² = 35).
    # The splits from bin 25 (holding 0.1) to bin 254 tie: the middle of edges 26 and 255.
    # Catches a foreground class that must hold more than one pixel.
    v = np.r_[np.zeros(50), np.full(50, 0.1), [1.0]]
    assert jni.otsu_threshold(v) == pytest.approx((26 + 255) / 2 / 256, abs=1e-15)


@pytest.mark.parametrize("values", [[], [np.nan, np.inf], [3.0], [2.0, 2.0, 2.0]])
def test_otsu_without_contrast_raises_a_kymograph_error(values):
    # the message names the cause; an empty array must not reach numpy's max (ValueError)
    with pytest.raises(jni.KymographError, match="no contrast"):
        jni.otsu_threshold(np.asarray(values, float))


@pytest.mark.parametrize("seed", range(4))
def test_otsu_matches_the_brute_force_split_and_is_affine_equivariant(seed):
    rng = np.random.default_rng(seed)
    v = np.r_[rng.normal(10, 2, 3000), rng.normal(30 + 5 * seed, 4, 1000), [np.nan, np.inf]]
    thr = jni.otsu_threshold(v)
    assert thr == pytest.approx(_otsu_brute_force(v[np.isfinite(v)]), rel=1e-12)
    # a camera gain and offset move the threshold with the data
    assert jni.otsu_threshold(3.0 * v + 100.0) == pytest.approx(3.0 * thr + 100.0, rel=1e-12)


@pytest.mark.parametrize("sigma", [0.3, 1.0, 1.5, 2.0])
def test_row_smoothing_is_a_gaussian_filter_truncated_at_three_sigma(sigma):
    # scipy's radius is int(truncate·σ + 0.5); for these σ it equals ours, ceil(3σ)
    rng = np.random.default_rng(1)
    data = rng.normal(size=(5, 40)) + np.linspace(0, 10, 40)
    ref = gaussian_filter1d(data, sigma, axis=1, mode="nearest", truncate=3.0)
    np.testing.assert_allclose(jni._smooth_rows(data, sigma), ref, rtol=0, atol=1e-12)


def test_row_smoothing_off_returns_the_data():
    data = np.arange(12.0).reshape(3, 4)
    assert jni._smooth_rows(data, 0.0) is data


def test_bleach_correction_leaves_the_median_gain_times_the_profile():
    # row i = offset_i + g_i · p(x), with p = 0 on 30 % of the pixels, so each row's 5th
    # percentile is its offset: the corrected rows are all median(g) · p exactly
    x = np.linspace(0, 1, 200)
    p = np.where(x > 0.3, np.sin(np.pi * (x - 0.3) / 0.7) ** 2, 0.0)
    g = np.array([1.0, 0.8, 0.55, 0.4, 0.3])
    off = np.array([100.0, 90.0, 95.0, 80.0, 85.0])
    rows = off[:, None] + g[:, None] * p[None, :]
    out = jni._bleach_corrected(rows)
    np.testing.assert_allclose(out, np.broadcast_to(np.median(g) * p, rows.shape), atol=1e-12)


def test_bleach_correction_subtracts_each_rows_fifth_percentile():
    # a ramp 0..99 times g_i: the 5th percentile (linear interpolation) is 4.95 g_i, so the
    # corrected rows are all median(g) · (x − 4.95)
    x = np.arange(100.0)
    g = np.array([2.0, 1.0, 0.5])
    out = jni._bleach_corrected(g[:, None] * x[None, :])
    np.testing.assert_allclose(out, np.broadcast_to(1.0 * (x - 4.95), (3, 100)), atol=1e-12)


def test_bleach_correction_leaves_a_row_without_signal_at_zero():
    p = np.r_[np.zeros(10), np.ones(10)]
    rows = np.vstack([5.0 + p, 5.0 + 2 * p, np.full(20, 7.0)])
    out = jni._bleach_corrected(rows)
    np.testing.assert_array_equal(out[2], np.zeros(20))
    np.testing.assert_allclose(out[0], out[1], atol=1e-12)  # gains 1 and 2 agree


def _row(background, aggregate):
    return np.r_[background, aggregate, background[::-1]]


def test_background_threshold_is_median_plus_five_noise_widths():
    # background {9, 10, 11} repeated: median 10, MAD 1, noise width 1.4826; the
    # aggregate at 100. The frame's own Otsu threshold (about 55) is not binding, and the
    # floor (5 % of the range 91 = 4.55) is below 5 × 1.4826 = 7.413.
    bg = np.tile([9.0, 10.0, 11.0], 10)
    row = _row(bg, np.full(20, 100.0))
    sm = np.vstack([row, row])
    thr = jni._background_thresholds(sm, global_thr=50.0)
    np.testing.assert_allclose(thr, 10.0 + 5 * 1.4826, rtol=1e-12)


def test_background_threshold_of_a_noise_free_frame_is_the_floor():
    # no noise: background + 5 % of the data's range (over all frames: 0 to 80)
    row = _row(np.full(30, 0.0), np.full(10, 40.0))
    sm = np.vstack([row, 2 * row])
    thr = jni._background_thresholds(sm, global_thr=30.0)
    np.testing.assert_allclose(thr, [0.05 * 80, 0.05 * 80], rtol=1e-12)


def test_background_threshold_never_exceeds_the_split_and_needs_three_pixels():
    # a noisy background whose 5 widths reach above the frame's Otsu split: capped there
    rng = np.random.default_rng(3)
    bg = 10 + 4 * rng.standard_normal(60)
    row = _row(bg, np.full(8, 30.0))
    split = jni._frame_thresholds(row[None, :], global_thr=20.0)[0]
    thr = jni._background_thresholds(row[None, :], global_thr=20.0)[0]
    low = row[row <= split]
    med = np.median(low)
    assert med + 5 * 1.4826 * np.median(np.abs(low - med)) > split  # the cap binds
    assert thr == pytest.approx(split, rel=1e-12)
    # fewer than 3 pixels at or below the (global) threshold: the global one is kept, and
    # the frames after it are still measured
    few = np.r_[[0.0, 0.0], np.full(30, 50.0) + np.arange(30)]
    flat = np.r_[np.zeros(16), np.full(16, 80.0)]
    out = jni._background_thresholds(np.vstack([few, flat]), global_thr=1.0)
    assert out[0] == 1.0
    assert out[1] == pytest.approx(0.05 * 80.0, rel=1e-12)  # noise-free: the floor


def test_frame_threshold_is_the_frames_own_otsu_only_where_it_is_bimodal():
    rng = np.random.default_rng(4)
    bimodal = _row(10 + rng.standard_normal(40), 60 + rng.standard_normal(20))
    noise = 10 + rng.standard_normal(100)
    flat = np.full(100, 3.0)
    thr = jni._frame_thresholds(np.vstack([bimodal, noise, flat]), global_thr=-7.0)
    assert thr[0] == pytest.approx(jni.otsu_threshold(bimodal), rel=1e-12)
    # Otsu splits pure noise too, but its classes are not 5 noise widths apart
    assert thr[1] == -7.0 and thr[2] == -7.0


def test_pixels_exactly_at_a_threshold_are_background():
    # otsu_threshold's convention: foreground is > threshold. Values 0, 127, 128, 256 on
    # a range of 256 make the bin edges integers; the best split falls between the bins of
    # 127 and 128, so the threshold is 128, a pixel value. With the 128s in the low class
    # {0 ×20, 127 ×10, 128 ×10} (median 63.5, noise 1.4826 × 63.5) the classes are not 5
    # noise widths apart; without them ({0 ×20, 127 ×10}: median 0, no noise) they would
    # be. Contrived, but it pins the convention on integer camera data.
    row = np.repeat([0.0, 127.0, 128.0, 256.0], [20, 10, 10, 20])
    assert jni.otsu_threshold(row) == 128.0
    # not bimodal: the frame keeps the global threshold (its own split, 128, if it were)
    assert jni._frame_thresholds(row[None, :], global_thr=200.0)[0] == 200.0
    # the background at or below 128: 63.5 + 5 × 94.1, capped at 128 (without the 128s:
    # the noise-free {0, 127} background would give 0 + 5 % of the range = 12.8)
    assert jni._background_thresholds(row[None, :], global_thr=128.0)[0] == 128.0
