"""Levels that separate an aggregate from the background in a kymograph, and frame
corrections: Otsu's threshold, the per-frame detection threshold (background + 5 noise
widths), Otsu per frame, the Gaussian smoothing along x and Fiji's simple-ratio bleach
correction. Used by :func:`jaxnodule.contraction_rate` (NumPy)."""

from __future__ import annotations

import math

import numpy as np

from .._errors import KymographError


def otsu_threshold(values, nbins: int = 256) -> float:
    """Otsu's threshold: maximises the between-class variance of a two-class split.

    Args:
        values: array of any shape; non-finite entries are ignored.
        nbins: histogram bins over [min, max].

    Returns:
        The threshold (units of ``values``): pixels ``> threshold`` are foreground. When
        several bin edges tie (an empty gap between two classes) the middle of the tied
        range is returned.

    Raises:
        KymographError: fewer than 2 distinct finite values.
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0 or not v.max() > v.min():
        raise KymographError(
            "otsu_threshold: the data have no contrast (fewer than 2 distinct finite values)."
        )
    hist, edges = np.histogram(v, bins=int(nbins), range=(v.min(), v.max()))
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)[:-1].astype(float)
    w1 = v.size - w0
    m = np.cumsum(hist * centres)
    mu0 = m[:-1] / np.where(w0 > 0, w0, 1)
    mu1 = (m[-1] - m[:-1]) / np.where(w1 > 0, w1, 1)
    between = np.where((w0 > 0) & (w1 > 0), w0 * w1 * (mu0 - mu1) ** 2, -1.0)
    best = between.max()
    ties = np.flatnonzero(between >= best - 1e-12 * abs(best))
    return float(0.5 * (edges[ties[0] + 1] + edges[ties[-1] + 1]))


def _smooth_rows(data: np.ndarray, sigma_px: float) -> np.ndarray:
    if sigma_px <= 0:
        return data
    rad = max(1, int(math.ceil(3 * sigma_px)))
    k = np.exp(-0.5 * (np.arange(-rad, rad + 1) / sigma_px) ** 2)
    k /= k.sum()
    pad = np.pad(data, ((0, 0), (rad, rad)), mode="edge")
    X = data.shape[1]
    out = np.zeros_like(data)
    for i, w in enumerate(k):
        out += w * pad[:, i : i + X]
    return out


def _bleach_corrected(sm: np.ndarray) -> np.ndarray:
    """Fiji's "Simple Ratio" bleach correction, per kymograph row.

    Each row loses its own background (its 5th percentile: camera offset and background
    fluorescence, which fade too) and is then scaled so that its mean signal equals the
    median over rows. Photobleaching and illumination drift scale a whole frame; the
    total signal of a contracting aggregate does not change (the cells are still there,
    only closer: the aggregate gets brighter as it shrinks), so the ratio removes the
    fading and keeps the compaction. A row without signal is left at zero.
    """
    sig = sm - np.percentile(sm, 5, axis=1, keepdims=True)
    total = sig.mean(axis=1, keepdims=True)
    ref = float(np.median(total))
    scale = np.where(total > 0, ref / np.where(total > 0, total, 1.0), 1.0)
    return sig * scale


def _background_thresholds(
    sm: np.ndarray, global_thr: float, k: float = 5.0, floor: float = 0.05
) -> np.ndarray:
    """Per frame: the background level plus k noise widths, and at least ``floor`` of
    the data's range above it (noise-free model kymographs have no noise width, and their
    smooth tails would otherwise all count), (T,).

    The background pixels of a frame are those at or below that frame's own Otsu
    threshold where the frame is bimodal (:func:`_frame_thresholds`; an aggregate that
    brightens several-fold as it compacts can lie wholly below the global threshold in
    its early frames, measured on a rendered movie of two patches), else at or below the
    global one (a frame the aggregate fills from border to border has no background of
    its own); level = their median, noise width = 1.4826 × their median absolute
    deviation. Never above the threshold that split them.
    """
    out = np.full(sm.shape[0], float(global_thr))
    span = float(sm.max() - sm.min())
    rows = _frame_thresholds(sm, global_thr)  # the global one where a row is not bimodal
    for i, row in enumerate(sm):
        low = row[row <= rows[i]]
        if low.size < 3:
            continue
        med = float(np.median(low))
        noise = 1.4826 * float(np.median(np.abs(low - med)))
        out[i] = min(med + max(k * noise, floor * span), rows[i])
    return out


def _frame_thresholds(sm: np.ndarray, global_thr: float) -> np.ndarray:
    """Otsu's threshold of each frame (row) on its own, (T,).

    An aggregate that compacts gets brighter (the same cells in less length), and one
    threshold over all frames then falls between the dim early and the bright late
    aggregate: early frames are cut into pieces. Measured on movies rendered from patch
    runs (benchmarks/rendered_movies.py): with one threshold, up to 3 fragments and rates
    half the truth. A row whose two Otsu classes are not separated by 5 noise widths of
    the lower class (1.4826 × its median absolute deviation) holds no aggregate; it
    keeps the global threshold, so that noise is not segmented.
    """
    out = np.full(sm.shape[0], float(global_thr))
    for i, row in enumerate(sm):
        if not row.max() > row.min():
            continue
        t = otsu_threshold(row)
        low, high = row[row <= t], row[row > t]
        if low.size == 0 or high.size == 0:
            continue
        noise = 1.4826 * float(np.median(np.abs(low - np.median(low))))
        if float(np.median(high) - np.median(low)) > 5 * noise:
            out[i] = t
    return out
