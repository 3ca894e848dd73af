"""The rate estimator's parts, each in closed form (``jaxnodule/_observables/_rate.py``):
the combination of aggregates, the autocorrelation-robust slope error, the default
minimum track length, topology events with tracks too short to keep, the per-aggregate
table, input errors, and the differentiable soft rate.

test_rate.py holds these through whole synthetic movies with rates to 2-3 %; the mutation
run of the module (docs/testing.md) left 23 of 80 sampled mutants alive before this file,
most of them in branches those movies never reach.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxnodule.internal as jni
from jaxnodule.internal import Kymograph, KymographError, contraction_rate

PX_UM = 2.0


def _steps(spans, n=120):
    """Noise-free rows of zeros with plateaus of 1 on each [L, R] (pixels, inclusive):
    half-height edges at L − 0.5 and R + 0.5 px."""
    rows = np.zeros((len(spans), n))
    for i, runs in enumerate(spans):
        for a, b in runs:
            rows[i, a : b + 1] = 1.0
    return rows


def _kymo(rows, dt_h=0.5):
    return Kymograph(rows, np.arange(len(rows)) * dt_h, np.arange(rows.shape[1]) * PX_UM)


# ------------------------------------------------------------------ combining aggregates


def test_weighted_mean_of_consistent_rates_keeps_the_plain_error():
    # rates 1.0 and 1.1 ± 0.1: χ² = 2 (0.05/0.1)² = 0.5 < 1 dof, so no Birge inflation:
    # the error is 1/sqrt(Σ 1/σ²) = 0.1/sqrt(2)
    mean, se = jni._combine(np.array([1.0, 1.1]), np.array([0.1, 0.1]))
    assert mean == pytest.approx(1.05, rel=1e-14)
    assert se == pytest.approx(0.1 / math.sqrt(2), rel=1e-14)


def test_weighted_mean_of_scattered_rates_is_inflated_by_the_birge_ratio():
    # rates 1, 2, 4 with errors 0.1, 0.2, 0.2: weights 100, 25, 25
    r, s = np.array([1.0, 2.0, 4.0]), np.array([0.1, 0.2, 0.2])
    mean, se = jni._combine(r, s)
    m = (100 * 1 + 25 * 2 + 25 * 4) / 150
    chi2 = 100 * (1 - m) ** 2 + 25 * (2 - m) ** 2 + 25 * (4 - m) ** 2
    assert mean == pytest.approx(m, rel=1e-14)
    assert se == pytest.approx(math.sqrt(chi2 / 2) / math.sqrt(150), rel=1e-14)


def test_rates_without_a_usable_error_are_averaged_plainly():
    # a zero error cannot be a weight: plain mean, error sqrt(Σ σ²)/A
    mean, se = jni._combine(np.array([1.0, 2.0, 6.0]), np.array([0.3, 0.4, 0.0]))
    assert mean == pytest.approx(3.0, rel=1e-14)
    assert se == pytest.approx(0.5 / 3, rel=1e-14)
    one = jni._combine(np.array([2.5]), np.array([0.7]))
    assert one == (2.5, 0.7)


# ------------------------------------------------------------------ the slope and its error


def test_slope_error_of_three_frames_carries_the_small_sample_correction():
    # three points: the residuals are c·(1, −2, 1), whose lag-1 correlation (−2/3) is not
    # estimated (n ≤ 3); ρ = 0 + (1 + 0)/3 = 1/3 inflates the OLS error by
    # sqrt((1 + 1/3)/(1 − 1/3)) = sqrt(2)
    t, y = np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.3, 1.9])
    slope, se = jni._ols(t, y)
    assert slope == pytest.approx(0.95, rel=1e-14)
    resid = y - np.polyval(np.polyfit(t, y, 1), t)
    plain = math.sqrt(np.sum(resid**2) / 1 / 2.0)  # SSR/(n − 2)/Σ(t − t̄)²
    assert se == pytest.approx(plain * math.sqrt(2), rel=1e-12)


def test_slope_error_follows_the_ar1_formula_of_its_docstring():
    t = np.arange(8.0)
    y = 2.0 * t + np.array([0.3, 0.5, 0.2, -0.1, -0.4, -0.2, 0.1, 0.4])  # correlated
    slope, se = jni._ols(t, y)
    b, a = np.polyfit(t, y, 1)
    r = y - (a + b * t)
    n = t.size
    plain = math.sqrt(np.sum(r**2) / (n - 2) / np.sum((t - t.mean()) ** 2))
    rho = np.sum(r[1:] * r[:-1]) / np.sum(r**2)
    rho = min(max(rho + (1 + 3 * rho) / n, 0.0), 0.9)
    assert 0.0 < rho < 0.9  # the formula, not a clip, sets the factor here
    assert slope == pytest.approx(b, rel=1e-12)
    assert se == pytest.approx(plain * math.sqrt((1 + rho) / (1 - rho)), rel=1e-12)
    assert jni._ols(np.array([0.0, 1.0]), np.array([0.0, 1.0]))[1] == math.inf


# ------------------------------------------------------------------ tracks and the table


def test_three_frames_suffice_by_default():
    rows = _steps([[(30, 70)], [(31, 69)], [(32, 68)], [], [], []])
    res = contraction_rate(_kymo(rows), smooth_px=0.0)
    assert res.n_aggregates == 1 and int(res.used[0].sum()) == 3
    assert res.rate_um_per_h == pytest.approx(2 * PX_UM / 0.5, rel=1e-12)


def test_a_fusion_with_a_track_too_short_to_keep_names_it_minus_one():
    # A on [20, 60] for frames 0-4; a 2-frame blip on [66, 72] (frames 3, 4: fewer than
    # min_frames, not kept) fuses with A at frame 5; the union [20, 72] lasts 5 frames
    rows = _steps([[(20, 60)]] * 3 + [[(20, 60), (66, 72)]] * 2 + [[(20, 72)]] * 5)
    res = contraction_rate(_kymo(rows), smooth_px=0.0)
    assert res.n_aggregates == 2
    (ev,) = res.events
    assert ev.kind == "fusion" and ev.frame == 5 and ev.t_h == 2.5
    assert sorted(ev.parents) == [-1, 0] and ev.children == (1,)
    assert res.fate[0] == "fusion" and res.origin[1] == "fusion"


def test_a_fission_into_a_piece_too_short_to_keep_names_it_minus_one():
    # [20, 80] for frames 0-4 splits at frame 5 into [20, 45] (5 frames, kept) and
    # [55, 80] (2 frames, not kept); aggregates are numbered by mean position, so the
    # left piece (centre 32.5 px) is 0 and the parent (centre 50 px) is 1
    rows = _steps([[(20, 80)]] * 5 + [[(20, 45), (55, 80)]] * 2 + [[(20, 45)]] * 3)
    res = contraction_rate(_kymo(rows), smooth_px=0.0)
    assert res.n_aggregates == 2
    (ev,) = res.events
    assert ev.kind == "fission" and ev.frame == 5
    assert ev.parents == (1,) and sorted(ev.children) == [-1, 0]


def test_the_table_gives_each_aggregates_centre_and_frames():
    # symmetric shrinking, centre pixel 40 (80 µm); a second band centred on pixel 90
    spans = [[(20 + k, 60 - k), (85, 95)] for k in range(6)]
    rows = _steps(spans)
    table = contraction_rate(_kymo(rows), smooth_px=0.0).aggregates()
    assert [row["centre_um"] for row in table] == pytest.approx([80.0, 180.0], abs=1e-12)
    assert [row["n_frames"] for row in table] == [6, 6]
    assert table[0]["rate_um_per_h"] == pytest.approx(2 * PX_UM / 0.5, rel=1e-12)  # 2 px/frame
    assert (table[0]["t0_h"], table[0]["t1_h"]) == (0.0, 2.5)


def test_the_background_of_a_run_near_the_border_starts_at_pixel_zero():
    # the run (above 0.35) starts at pixel 4, so its background window is pixels 0-3,
    # [0, 0.3, 0.3, 0.2]: median 0.25 (0.3 without pixel 0). Anchor: the first pixel at
    # 0.25 + 0.2 (1 − 0.25) = 0.4, pixel 4; plateau 1; level 0.625, crossed between
    # pixels 5 (0.6) and 6 (0.8) at 5.125 px (5.25 px with pixel 0 left out)
    row = np.r_[[0.0, 0.3, 0.3, 0.2, 0.4, 0.6, 0.8], np.ones(20), [0.8, 0.6, 0.4, 0.2], [0.0] * 9]
    res = contraction_rate(_kymo(np.tile(row, (4, 1))), threshold=0.35, smooth_px=0.0)
    np.testing.assert_allclose(res.left_um[0], 5.125 * PX_UM, rtol=0, atol=1e-12)


def test_a_band_that_touches_the_border_in_min_frames_frames_is_named_as_such():
    rows = _steps([[(0, 30)], [(0, 28)], [(0, 26)], [], []])
    with pytest.raises(KymographError, match="touches the image border"):
        contraction_rate(_kymo(rows), smooth_px=0.0)


def test_input_errors_name_the_parameter():
    with pytest.raises(KymographError, match="must be 2D"):
        contraction_rate(Kymograph(np.arange(6.0), np.arange(6.0), np.arange(6.0)))
    rows = _steps([[(20, 60)]] * 4)
    with pytest.raises(KymographError, match="smooth_px"):
        contraction_rate(_kymo(rows), smooth_px=None)


# ------------------------------------------------------------------ the soft rate


def test_soft_extent_weighs_each_pixel_by_the_cell_around_it():
    # non-uniform positions 0, 1, 3, 6: cell edges −0.5, 0.5, 2, 4.5, 7.5
    x = jnp.array([0.0, 1.0, 3.0, 6.0])
    one_hot = jnp.eye(4)
    got = jni.soft_extent(one_hot, x, threshold=0.5, sharpness=1e3)
    np.testing.assert_allclose(np.asarray(got), [1.0, 1.5, 2.5, 3.0], rtol=1e-12)


def _soft_kymo():
    t = jnp.arange(6) * 0.5
    x = jnp.arange(60) * PX_UM
    rows = _steps([[(10 + k, 50 - 2 * k)] for k in range(6)], n=60)
    return jnp.asarray(rows), t, x


def test_soft_rate_defaults_follow_the_data_range():
    # threshold (min + max)/2 and sharpness 20/(max − min): the rate does not change under
    # a camera gain and offset
    data, t, x = _soft_kymo()
    data = 0.3 + 0.5 * data + 0.05 * jnp.sin(jnp.arange(60.0))[None, :]
    r = float(jni.soft_contraction_rate(data, t, x))
    lo, hi = float(data.min()), float(data.max())
    explicit = jni.soft_contraction_rate(
        data, t, x, threshold=0.5 * (lo + hi), sharpness=20.0 / (hi - lo)
    )
    assert r == pytest.approx(float(explicit), rel=1e-12)
    assert float(jni.soft_contraction_rate(7.0 * data + 100.0, t, x)) == pytest.approx(r, 1e-9)


def test_soft_rate_is_minus_the_weighted_least_squares_slope():
    data, t, x = _soft_kymo()
    w = jnp.array([1.0, 0.0, 2.0, 1.0, 0.5, 1.0])
    e = np.asarray(jni.soft_extent(data, x, threshold=0.5, sharpness=30.0))
    # np.polyfit minimises Σ (w_poly (y − p))², so w_poly = sqrt(w)
    slope = np.polyfit(np.asarray(t), e, 1, w=np.sqrt(np.asarray(w)))[0]
    got = jni.soft_contraction_rate(data, t, x, threshold=0.5, sharpness=30.0, weights=w)
    assert float(got) == pytest.approx(-slope, rel=1e-10)
