"""Leave-one-out calibration of fitted parameters against known truths.

A fit route whose model is not the data's (the continuum route fitted to particle-model
rates, docs/fitting.md "Cross-validation of the routes") returns biased values with
intervals that are too narrow. With a set of synthetic data sets whose truths are known,
the bias in log θ can be estimated and corrected, and the scatter of the fits around it
gives honest intervals. For each held-out point p the other n points give the mean
offset b̂ = mean(log θ_true − log θ̂) and the sample covariance S of the offsets, and

    log θ̂_p + b̂ ± t(1 − (1 − level)/2, n − 1) ((1 + 1/n) S_ii)^(1/2)

is the textbook prediction interval for a new draw from the offsets' distribution. It
holds at ``level`` when the points are exchangeable and the offsets Gaussian
(``tests/test_calibration.py`` checks it by Monte Carlo). S contains each training fit's
own noise, so the held-out fit's covariance is not added again.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._errors import FitError

__all__ = ["LeaveOneOutCalibration", "calibrated_intervals", "leave_one_out_calibration"]


class LeaveOneOutCalibration(NamedTuple):
    """Result of :func:`leave_one_out_calibration`; P points, K parameters.

    Attributes:
        estimate: (P, K) calibrated values of each held-out point, θ̂ e^b̂.
        lower, upper: (P, K) its prediction interval.
        covers: (P, K) whether the interval holds the truth.
        coverage: (K,) fraction of points covered, per parameter.
        offset: (K,) mean log(true/fitted) over all P points (the calibration to apply to
            a new fit: multiply by e^offset).
        offset_sd: (K,) standard deviation of log(true/fitted) over the points (ddof 1).
        level: the intervals' nominal level.
    """

    estimate: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    covers: np.ndarray
    coverage: np.ndarray
    offset: np.ndarray
    offset_sd: np.ndarray
    level: float


def leave_one_out_calibration(truth, fitted, level: float = 0.95) -> LeaveOneOutCalibration:
    """Calibrates fitted values against known truths, leaving each point out in turn.

    Args:
        truth: (P, K) true parameter values (> 0), one row per synthetic data set.
        fitted: (P, K) the fitted values of the same data sets (> 0).
        level: nominal level of the prediction intervals, in (0, 1).

    Returns:
        :class:`LeaveOneOutCalibration`.

    Raises:
        FitError: for mismatched shapes, fewer than 3 points, values that are not finite
            and positive, or a level outside (0, 1).
    """
    from scipy.stats import t as student_t

    truth = np.asarray(truth, float)
    fitted = np.asarray(fitted, float)
    if truth.ndim != 2 or truth.shape != fitted.shape:
        raise FitError(
            f"leave_one_out_calibration: truth {truth.shape} and fitted {fitted.shape} must "
            "both be (points, parameters)."
        )
    n_pts = truth.shape[0]
    if n_pts < 3:
        raise FitError(
            f"leave_one_out_calibration: {n_pts} points; at least 3 are needed (two to "
            "train on, with a spread, for each held-out one)."
        )
    for name, arr in (("truth", truth), ("fitted", fitted)):
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise FitError(
                f"leave_one_out_calibration: {name} must be finite and > 0 (parameters are "
                "calibrated in log space); drop the failed fits first."
            )
    try:
        level = float(level)
    except (TypeError, ValueError):
        level = float("nan")
    if not 0.0 < level < 1.0:
        raise FitError(f"leave_one_out_calibration: level={level!r} must lie in (0, 1).")
    r = np.log(truth) - np.log(fitted)
    n = n_pts - 1
    quantile = float(student_t.ppf(0.5 + 0.5 * level, n - 1))
    est = np.empty_like(r)
    half = np.empty_like(r)
    for p in range(n_pts):
        train = np.delete(r, p, axis=0)
        b = train.mean(axis=0)
        var = train.var(axis=0, ddof=1)
        est[p] = np.log(fitted[p]) + b
        half[p] = quantile * np.sqrt((1.0 + 1.0 / n) * var)
    covers = np.abs(np.log(truth) - est) <= half
    return LeaveOneOutCalibration(
        estimate=np.exp(est),
        lower=np.exp(est - half),
        upper=np.exp(est + half),
        covers=covers,
        coverage=covers.mean(axis=0),
        offset=r.mean(axis=0),
        offset_sd=r.std(axis=0, ddof=1),
        level=float(level),
    )


def calibrated_intervals(values, stderr_log, spread, n_points: int, level: float = 0.95):
    """Prediction intervals of a calibrated fit: its own error and the calibration's.

    For a fit whose values already carry the calibration offset (a continuum fit with
    ``CALIBRATED_BRIDGE``), the interval for the truth is the one above for a new point,
    trained on all ``n_points``, with the fit's own variance added:

        log θ̂ ± t(1 − (1 − level)/2, n − 1) ((1 + 1/n) s² + se²)^(1/2),

    s the calibration's spread of log(true/fitted) and se the fit's standard error of
    log θ̂. Adding se² is conservative: the spread already holds the training fits' own
    noise, which on the cross-validation design (1–2 % rate errors) was a few per cent
    in log θ against s = 0.16–0.34; on noisier data se dominates, and it must count.

    Args:
        values: dict name -> calibrated value.
        stderr_log: dict name -> standard error of its log (may be inf).
        spread: dict name -> s; names without a spread get no interval.
        n_points: the calibration's number of points (≥ 3).
        level: nominal level.

    Returns:
        dict name -> (low, high) for the names in both ``values`` and ``spread``.
    """
    from scipy.stats import t as student_t

    if n_points < 3:
        raise FitError(f"calibrated_intervals: n_points={n_points!r} must be >= 3.")
    q = float(student_t.ppf(0.5 + 0.5 * float(level), n_points - 1))
    out = {}
    for name, s in spread.items():
        if name not in values or name not in stderr_log:
            continue
        se = float(stderr_log[name])
        if not np.isfinite(se):
            out[name] = (0.0, float("inf"))
            continue
        half = q * np.sqrt((1.0 + 1.0 / n_points) * float(s) ** 2 + se**2)
        v = float(values[name])
        out[name] = (v * float(np.exp(-half)), v * float(np.exp(half)))
    return out
