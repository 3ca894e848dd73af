"""Contraction rate of aggregates from kymographs (images, particle or continuum runs).

What a microscopist does by hand with a kymogram of a contracting cell aggregate, done
reproducibly: the aggregate is a bright band whose extent along the line shrinks roughly
linearly in time; the contraction rate is minus the slope of the extent, in µm/h.

Algorithm of :func:`contraction_rate`:

1. Light smoothing: a Gaussian of ``smooth_px`` pixels along x in each row (rows are
   never mixed, so every frame's edges are measured from that frame only).
2. Threshold, which only *finds* the aggregates (step 5 places the edges). Default
   ``"background"``: per frame, the background level plus 5 noise widths (median and 1.4826
   × MAD of the pixels at or below the frame's own Otsu threshold, or the global one where
   the frame is not bimodal; :func:`._threshold._background_thresholds`), and at least 5 %
   of the data's range above the background: everything clearly above background is
   aggregate, however dim, so an aggregate that is dim early and bright once compacted is
   found whole in every frame. ``"otsu"``: Otsu's threshold of all pixels, one for all
   frames (the method before; on movies rendered from patch runs it cut the dim early frames
   and read 10-40 % slow, benchmarks/rendered_movies.py). ``"frame"``: Otsu per frame. Or
   the caller's number. With ``bleach_correction`` every frame is first corrected as by
   Fiji's simple ratio.
3. Segmentation: runs of above-threshold pixels along x in each row; runs narrower than
   ``min_width_px`` are noise and dropped.
4. Tracking (:mod:`._tracks`): a run continues the aggregate whose previous-frame run it
   overlaps. Gaps of at most ``merge_gap_px`` pixels inside a run are bridged (a noisy
   dip is not a split). At a fusion (several aggregates overlap one run) or a fission
   (one aggregate overlaps several runs) every aggregate involved ends and every run
   starts a new one, so an extent never jumps; the events are reported
   (:class:`TopologyEvent`). Unmatched runs start new aggregates.
5. Edges: at half height between the local background and the local plateau, each
   edge on its own (``edge_window_px`` = 8, :func:`._tracks.local_edges`), so uneven
   illumination, a slow background, bleaching and brightening do not move them; with
   ``edge_window_px=0`` at the threshold crossing. Sub-pixel, by linear interpolation
   between the two pixels that straddle the level. A run touching the image border has
   an unknown extent: such frames are never fitted.
6. Fit: ordinary least squares of extent against time over the window, per aggregate;
   the standard error of the slope is sqrt(SSR / (n − 2) / Σ(t − t̄)²), inflated by
   sqrt((1 + ρ)/(1 − ρ)) for the residuals' lag-1 correlation ρ (frames are not
   independent: the edges wander; see :func:`_ols`). Aggregates with
   fewer than ``min_frames`` fitted frames are dropped. With several aggregates the
   reported rate is their inverse-variance weighted mean Σ w_a r_a / Σ w_a, w_a = 1/se_a²
   (a 3-frame noisy track counts less than a clean one), with standard error
   (Σ w_a)^(-1/2) · max(1, sqrt(χ²/(A − 1))), χ² = Σ w_a (r_a − r̄)²: the Birge-ratio
   scaling, so aggregates that really differ widen the error instead of being averaged
   as if they measured one rate (:func:`_combine`).

:func:`soft_extent` and :func:`soft_contraction_rate` are a differentiable counterpart in
``jax.numpy`` (sigmoid soft threshold, closed-form least squares) for use inside losses.

Errors about the input are :class:`KymographError` (a ``ValueError``) naming the parameter
at fault and the fix. Kymograph images are read by
:func:`jaxnodule._io.read_kymograph_image`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import KymographError
from ._kymograph import Kymograph
from ._threshold import (
    _background_thresholds,
    _bleach_corrected,
    _frame_thresholds,
    _smooth_rows,
    otsu_threshold,
)
from ._tracks import TopologyEvent, track


class RateResult(NamedTuple):
    """Result of :func:`contraction_rate`. A = number of aggregates, T = number of frames.

    Attributes:
        rate_um_per_h: contraction rate, µm/h, positive = shrinking (inverse-variance
            weighted mean over aggregates).
        stderr_um_per_h: its standard error, µm/h (Birge-scaled over aggregates).
        t_window_h: (start, end) of the frames fitted, hours (over all aggregates).
        extent_um: (A, T) extent right − left per frame, µm; NaN where not segmented.
        left_um, right_um: (A, T) sub-pixel edges, µm; NaN where not segmented. At the
            image border an edge is clipped to the border pixel (and the frame not fitted).
        n_aggregates: A.
        rates_um_per_h, stderrs_um_per_h: (A,) per aggregate, ordered by mean position.
        used: (A, T) bool, frames entering each fit.
        t_h: (T,) frame times, hours.
        threshold: threshold applied to the smoothed data (units of ``kymo.data``): a
            (T,) array, one per frame, for ``"background"`` and ``"frame"``; a number
            for ``"otsu"`` or a given level.
        n_frames: number of distinct frames fitted (over all aggregates).
        origin, fate: (A,) how each aggregate began (``"first frame"``, ``"appeared"``,
            ``"fusion"``, ``"fission"``, ``"rearrangement"``) and ended (``"last frame"``,
            ``"vanished"`` or one of the three events).
        events: the fusions, fissions and rearrangements, in time order
            (:class:`TopologyEvent`; aggregate indices as in the arrays above).
    """

    rate_um_per_h: float
    stderr_um_per_h: float
    t_window_h: tuple[float, float]
    extent_um: np.ndarray
    left_um: np.ndarray
    right_um: np.ndarray
    n_aggregates: int
    rates_um_per_h: np.ndarray
    stderrs_um_per_h: np.ndarray
    used: np.ndarray
    t_h: np.ndarray
    threshold: float | np.ndarray
    n_frames: int
    origin: tuple[str, ...] = ()
    fate: tuple[str, ...] = ()
    events: tuple[TopologyEvent, ...] = ()

    def aggregates(self) -> list[dict]:
        """One JSON-ready dict per aggregate (the rows of ``jaxnodule rate --csv``):
        index (1-based, by mean position), mean centre, rate and error, frames fitted and
        their time span, origin and fate. Non-finite numbers become ``None``."""

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        rows = []
        for a in range(self.n_aggregates):
            u = self.used[a]
            rows.append(
                {
                    "aggregate": a + 1,
                    "centre_um": num(np.nanmean(0.5 * (self.left_um[a] + self.right_um[a]))),
                    "rate_um_per_h": num(self.rates_um_per_h[a]),
                    "stderr_um_per_h": num(self.stderrs_um_per_h[a]),
                    "n_frames": int(u.sum()),
                    "t0_h": float(self.t_h[u][0]),
                    "t1_h": float(self.t_h[u][-1]),
                    "origin": self.origin[a] if self.origin else "",
                    "fate": self.fate[a] if self.fate else "",
                }
            )
        return rows


# --------------------------------------------------------------------------------------
# Segmentation and fit (NumPy)
# --------------------------------------------------------------------------------------


def _check_size(T: int, X: int, what: str) -> None:
    if T < 3:
        raise KymographError(
            f"{what} has {T} frame(s) (rows); at least 3 frames are needed for a rate and "
            "its error. Time must run down the rows: transpose the image if time runs across."
        )
    if X < 3:
        raise KymographError(
            f"{what} has {X} pixel(s) along x (columns); at least 3 are needed to locate "
            "edges. Position must run across the columns."
        )


def _validate_kymograph(kymo):
    for attr in ("data", "t_h", "x_um"):
        if not hasattr(kymo, attr):
            raise KymographError(
                f"kymo must be a Kymograph (data, t_h, x_um), got {type(kymo).__name__}; use "
                "read_kymograph_image(...) or Kymograph(data, t_h, x_um)."
            )
    try:
        data = np.array(kymo.data, dtype=np.float64)
        t = np.array(kymo.t_h, dtype=np.float64)
        x = np.array(kymo.x_um, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise KymographError(f"kymo: data, t_h and x_um must be numeric arrays ({exc}).") from None
    if data.ndim != 2:
        raise KymographError(
            f"kymo.data must be 2D (T frames, X positions), got shape {data.shape}."
        )
    if data.size == 0:
        raise KymographError(f"kymo.data is empty (shape {data.shape}); nothing to measure.")
    T, X = data.shape
    if t.shape != (T,) or x.shape != (X,):
        raise KymographError(
            f"kymo: t_h has shape {t.shape} and x_um {x.shape}, but data is {data.shape}; "
            "they must be (T,) and (X,)."
        )
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise KymographError("kymo.t_h must be finite and strictly increasing (row 0 = earliest).")
    if not (np.all(np.isfinite(x)) and np.all(np.diff(x) > 0)):
        raise KymographError("kymo.x_um must be finite and strictly increasing.")
    bad = ~np.isfinite(data)
    if bad.any():
        raise KymographError(
            f"kymo.data has {int(bad.sum())} non-finite value(s) (NaN/inf); replace them "
            "before measuring."
        )
    _check_size(T, X, "kymo")
    if not data.max() > data.min():
        raise KymographError(
            f"kymo.data has no contrast (every value equals {data.min():g}); nothing to segment."
        )
    return data, t, x


def _check_int(name: str, value, lowest: int, why: str = "") -> None:
    """Raises KymographError unless ``value`` is an integer (not a bool) >= ``lowest``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        raise KymographError(f"{name}={value!r} must be an integer >= {lowest}{why}.")


def _combine(rates: np.ndarray, ses: np.ndarray) -> tuple[float, float]:
    """Inverse-variance weighted mean of per-aggregate rates and its (Birge-scaled) error.

    A track with a zero or infinite error cannot be weighted: then the plain mean and
    sqrt(Σ se²)/A are returned.
    """
    if rates.size == 1:
        return float(rates[0]), float(ses[0])
    if not (np.all(np.isfinite(ses)) and np.all(ses > 0)):
        return float(rates.mean()), float(math.sqrt(float(np.sum(ses**2))) / rates.size)
    w = 1.0 / ses**2
    mean = float(np.sum(w * rates) / np.sum(w))
    chi2 = float(np.sum(w * (rates - mean) ** 2))
    birge = max(1.0, math.sqrt(chi2 / (rates.size - 1)))
    return mean, float(birge / math.sqrt(float(np.sum(w))))


def _ols(t: np.ndarray, y: np.ndarray):
    """Slope of y(t) and its standard error, allowing for serially correlated frames.

    An aggregate's edges wander (cells move, the threshold crossing jitters with the
    texture), so the residuals of successive frames are correlated, and the plain OLS
    error sqrt(SSR / (n − 2) / Σ(t − t̄)²) assumes they are not. For a linear trend with
    AR(1) residuals of lag-1 correlation ρ, the variance of the OLS slope is the plain one
    times (1 + ρ)/(1 − ρ) (to leading order in 1/n). ρ is estimated from the residuals
    with the small-sample bias correction ρ̂ + (1 + 3ρ̂)/n (the residual autocorrelation
    of a short series is biased low), clipped to [0, 0.9]: negative correlation is not
    used to shrink the error, and ρ → 1 (a random walk) is not a line. Measured coverage
    of the 95 % interval: tests/test_rate.py.
    """
    tm = t.mean()
    sxx = float(np.sum((t - tm) ** 2))
    slope = float(np.sum((t - tm) * (y - y.mean())) / sxx)
    resid = y - (y.mean() + slope * (t - tm))
    n = t.size
    dof = n - 2
    if dof <= 0:
        return slope, float("inf")
    se = math.sqrt(float(np.sum(resid**2)) / dof / sxx)
    ss = float(np.sum(resid**2))
    rho = float(np.sum(resid[1:] * resid[:-1]) / ss) if ss > 0 and n > 3 else 0.0
    rho = min(max(rho + (1 + 3 * rho) / n, 0.0), 0.9)
    return slope, se * math.sqrt((1 + rho) / (1 - rho))


def contraction_rate(
    kymo: Kymograph,
    *,
    threshold="background",
    window=None,
    min_frames: int = 3,
    smooth_px: float = 1.0,
    min_width_px: int = 2,
    bleach_correction: bool = False,
    merge_gap_px: int = 2,
    edge_window_px: int = 8,
) -> RateResult:
    """Contraction rate of the bright aggregate(s) of a kymograph (see module docstring).

    Args:
        kymo: (T, X) kymograph, aggregate bright (``read_kymograph_image`` inverts dark
            images), ``t_h`` in hours and ``x_um`` in µm, both increasing.
        threshold: how aggregates are found (module docstring, step 2):
            ``"background"`` (default; ``None`` means the same), ``"otsu"`` (one Otsu
            threshold for all frames), ``"frame"`` (Otsu per frame,
            :func:`_frame_thresholds`), or a number in units of ``kymo.data`` (for
            images: the fraction of the intensity range, 0–1).
        window: ``(t0_h, t1_h)``, only frames with t0 <= t <= t1 are fitted. Default: all
            frames where the aggregate is segmented and clear of the image border.
        min_frames: fewest fitted frames per aggregate (>= 3: two for a line, one more
            for its error).
        smooth_px: Gaussian sigma of the smoothing along x, pixels (0 = none).
        min_width_px: runs narrower than this (pixels) are ignored as noise.
        merge_gap_px: gaps of at most this many pixels below the threshold inside one
            aggregate are bridged (a noisy dip, not a fission). A fission is recorded
            once the gap between the pieces is wider. 0 = no bridging.
        edge_window_px: > 0 (default 8): each edge at half height between the local
            background and the local plateau, medians of this many pixels taken this
            far outside and inside the edge (:func:`._tracks.local_edges`); 0: edges
            where the row crosses the threshold.
        bleach_correction: correct each frame (row) for photobleaching and illumination
            drift before thresholding, as Fiji's "Simple Ratio": subtract the row's 5th
            percentile (background) and scale its mean signal to the median over rows
            (:func:`_bleach_corrected`). It assumes the signal along the line is
            conserved, as for an aggregate that compacts along the line (it gets
            brighter as it shrinks); with one global threshold a fading aggregate would
            seem to shrink. A ``threshold`` then applies to the corrected data. Off by
            default: it changes what is measured when the signal along the line is not
            conserved (a band that narrows at constant brightness reads 8 % slower with
            it), and model rates in :func:`jaxnodule.fit` use one global threshold.

    Returns:
        :class:`RateResult`; ``rate_um_per_h`` > 0 for a shrinking aggregate.

    Raises:
        KymographError: invalid kymograph (shape, non-finite, no contrast, < 3 frames),
            invalid parameters, or no aggregate segmented in ``min_frames`` frames.
    """
    data, t, x = _validate_kymograph(kymo)
    _check_int("min_frames", min_frames, 3, " (a slope and its standard error need 3 frames)")
    _check_int("min_width_px", min_width_px, 1)
    _check_int("edge_window_px", edge_window_px, 0, " (pixels; 0 = edges at the threshold)")
    _check_int("merge_gap_px", merge_gap_px, 0, " (pixels; 0 = no bridging)")
    try:
        smooth_px = float(smooth_px)
    except (TypeError, ValueError):
        raise KymographError(f"smooth_px={smooth_px!r} must be a number >= 0 (pixels).") from None
    if not (math.isfinite(smooth_px) and smooth_px >= 0):
        raise KymographError(f"smooth_px={smooth_px!r} must be a finite number >= 0 (pixels).")
    if window is not None:
        try:
            w0, w1 = (float(v) for v in window)
        except (TypeError, ValueError):
            raise KymographError(
                f"window={window!r} must be a pair (t0_h, t1_h) of times in hours."
            ) from None
        if not (math.isfinite(w0) and math.isfinite(w1) and w0 < w1):
            raise KymographError(
                f"window={window!r} must be finite hours with t0_h < t1_h (CLI --window T0 T1)."
            )
        in_win = (t >= w0 - 1e-9 * max(1.0, abs(w0))) & (t <= w1 + 1e-9 * max(1.0, abs(w1)))
        if in_win.sum() < min_frames:
            raise KymographError(
                f"window={window!r} holds {int(in_win.sum())} frame(s) of the kymograph "
                f"(t from {t[0]:g} to {t[-1]:g} h); at least min_frames={min_frames} are needed."
            )
    else:
        in_win = np.ones(t.size, bool)
    sm = _smooth_rows(data, smooth_px)
    if bleach_correction:
        sm = _bleach_corrected(sm)
    lo, hi = float(sm.min()), float(sm.max())
    if threshold is None:
        threshold = "background"
    if isinstance(threshold, str):
        if threshold not in ("otsu", "frame", "background"):
            raise KymographError(
                f"threshold={threshold!r}: use 'background' (the default), 'otsu', 'frame' "
                "or a number."
            )
        thr = otsu_threshold(sm)
        if threshold == "frame":
            thr = _frame_thresholds(sm, thr)
        elif threshold == "background":
            thr = _background_thresholds(sm, thr)
    else:
        try:
            thr = float(threshold)
        except (TypeError, ValueError):
            raise KymographError(
                f"threshold={threshold!r} must be a number or one of 'background', 'otsu', 'frame'."
            ) from None
        if not math.isfinite(thr):
            raise KymographError(f"threshold={threshold!r} must be finite.")
        if not lo <= thr < hi:
            raise KymographError(
                f"threshold={thr:g} lies outside the (smoothed) data range [{lo:g}, {hi:g}); "
                "nothing or everything would be foreground. For images the range is 0-1."
            )
    tracks, raw_events = track(
        sm, x, thr, int(min_width_px), int(merge_gap_px), int(edge_window_px)
    )
    T = t.size
    kept = []
    any_touch_only = False
    for k, tr in enumerate(tracks):
        f = np.asarray(tr.frames)
        ok = ~np.asarray(tr.touch) & in_win[f]
        if ok.sum() >= min_frames:
            kept.append((tr, f, ok, k))
        elif np.asarray(tr.touch).sum() >= min_frames:
            any_touch_only = True
    if not kept:
        if any_touch_only:
            raise KymographError(
                "every region above the threshold that lasts min_frames frames touches the "
                "image border, so no aggregate extent can be measured. Check the polarity: a "
                "dark aggregate on a bright background needs dark=True (CLI --dark), a bright "
                "one dark=False; otherwise crop so that the aggregate lies inside the image."
            )
        raise KymographError(
            f"no aggregate is segmented in at least min_frames={min_frames} frames"
            + ("" if window is None else f" within window={window!r}")
            + f" (threshold {float(np.median(thr)):g}); pass a threshold (0-1 for images), "
            "widen the window or check the polarity (dark=)."
        )
    kept.sort(key=lambda k: float(np.mean(np.add(k[0].left, k[0].right))))
    A = len(kept)
    left = np.full((A, T), np.nan)
    right = np.full((A, T), np.nan)
    used = np.zeros((A, T), bool)
    rates, ses = np.empty(A), np.empty(A)
    index = {k: a for a, (*_, k) in enumerate(kept)}  # track -> aggregate
    events = tuple(
        TopologyEvent(
            i,
            float(t[i]),
            kind,
            tuple(index.get(k, -1) for k in ps),
            tuple(index.get(k, -1) for k in cs),
        )
        for i, kind, ps, cs in raw_events
    )
    for a, (tr, f, ok, _) in enumerate(kept):
        left[a, f] = tr.left
        right[a, f] = tr.right
        used[a, f[ok]] = True
        slope, se = _ols(t[f[ok]], np.asarray(tr.right)[ok] - np.asarray(tr.left)[ok])
        rates[a], ses[a] = -slope, se
    frames_used = np.flatnonzero(used.any(axis=0))
    combined = _combine(rates, ses)
    return RateResult(
        rate_um_per_h=combined[0],
        stderr_um_per_h=combined[1],
        t_window_h=(float(t[frames_used[0]]), float(t[frames_used[-1]])),
        extent_um=right - left,
        left_um=left,
        right_um=right,
        n_aggregates=A,
        rates_um_per_h=rates,
        stderrs_um_per_h=ses,
        used=used,
        t_h=t,
        threshold=thr,
        n_frames=int(frames_used.size),
        origin=tuple(k[0].origin for k in kept),
        fate=tuple(k[0].fate for k in kept),
        events=events,
    )


# --------------------------------------------------------------------------------------
# Differentiable counterpart (jax.numpy)
# --------------------------------------------------------------------------------------


def _cell_widths(x):
    x = jnp.asarray(x)
    if x.shape[0] == 1:
        return jnp.ones_like(x)
    mid = 0.5 * (x[1:] + x[:-1])
    lo = x[0] - (mid[0] - x[0])
    hi = x[-1] + (x[-1] - mid[-1])
    edges = jnp.concatenate([lo[None], mid, hi[None]])
    return jnp.diff(edges)


def soft_extent(kymo_data, x, *, threshold, sharpness):
    """Differentiable extent: Σ_j sigmoid(sharpness · (ρ_j − threshold)) Δx_j.

    For one aggregate on a background far below the threshold this is its extent (to
    within the sigmoid's tails, a relative error ≈ 2·exp(−sharpness·|level − threshold|));
    with several aggregates it is the total above-threshold length.

    Args:
        kymo_data: (..., X) values (e.g. a (T, X) kymograph).
        x: (X,) positions, increasing (Δx_j: widths of the cells around them).
        threshold: level of the soft threshold, units of ``kymo_data``.
        sharpness: inverse width of the sigmoid, 1/(units of ``kymo_data``); the
            indicator goes from 12 % to 88 % over ±2/sharpness around the threshold.

    Returns:
        (...,) extents, units of ``x``.
    """
    data = jnp.asarray(kymo_data)
    w = _cell_widths(x).astype(data.dtype)
    return jax.nn.sigmoid(sharpness * (data - threshold)) @ w


def soft_contraction_rate(data, t, x, *, threshold=None, sharpness=None, weights=None):
    """Differentiable contraction rate: minus the least-squares slope of :func:`soft_extent`.

    Closed form: rate = −Σ w (t − t̄)(e − ē) / Σ w (t − t̄)², t̄ and ē weighted means.

    Args:
        data: (T, X) kymograph values (aggregate bright).
        t: (T,) times (hours for µm/h).
        x: (X,) positions (µm for µm/h).
        threshold: soft threshold; default the middle of the data range,
            (min + max)/2 (differentiable almost everywhere).
        sharpness: sigmoid sharpness; default 20/(max − min).
        weights: optional (T,) non-negative frame weights (e.g. a 0/1 window mask).

    Returns:
        Scalar rate, units of x per unit of t; positive = shrinking.
    """
    data = jnp.asarray(data)
    t = jnp.asarray(t, data.dtype)
    if threshold is None:
        threshold = 0.5 * (jnp.min(data) + jnp.max(data))
    if sharpness is None:
        sharpness = 20.0 / (jnp.max(data) - jnp.min(data))
    e = soft_extent(data, x, threshold=threshold, sharpness=sharpness)
    w = jnp.ones_like(t) if weights is None else jnp.asarray(weights, data.dtype)
    sw = jnp.sum(w)
    tm = jnp.sum(w * t) / sw
    em = jnp.sum(w * e) / sw
    slope = jnp.sum(w * (t - tm) * (e - em)) / jnp.sum(w * (t - tm) ** 2)
    return -slope
