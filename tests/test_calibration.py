"""``leave_one_out_calibration``: the prediction intervals behind the cross-validation's
coverage claim (docs/fitting.md, "Cross-validation of the routes").

* Coverage by Monte Carlo: exchangeable points whose fitted log θ are the truth plus a
  common bias plus correlated Gaussian noise. For each held-out point
  (x_new − x̄)/(s (1 + 1/n)^(1/2)) is Student-t with n − 1 degrees of freedom, so the
  interval covers at exactly 95 %. 6,000 replicates of 9 points; the standard error of the
  pooled coverage is at most (0.95 · 0.05 / 6000)^(1/2) = 0.0028 (the 9 points of one
  replicate are positively dependent, so it lies between that and a ninth of it), and the
  test allows ±0.009. Mutants: a normal quantile in place of t(7) covers 0.909; dropping the
  (1 + 1/n) factor 0.939; t with n instead of n − 1 degrees of freedom 0.945 in theory (not caught,
  1.8 standard errors).
* The estimate by hand for one held-out point, and the errors.
"""

import numpy as np
import pytest

import jaxnodule as jn


def _replicate(rng, n=9, bias=(0.4, -0.2, 0.2), sd=(0.3, 0.3, 0.15), rho=0.5):
    truth = np.exp(rng.uniform(-1.0, 1.0, (n, 3)))
    cov = np.outer(sd, sd) * (rho + (1 - rho) * np.eye(3))
    noise = rng.multivariate_normal(np.zeros(3), cov, size=n)
    return truth, truth * np.exp(np.asarray(bias) + noise)


def test_intervals_cover_at_their_level():
    rng = np.random.default_rng(20261224)
    hits = np.zeros(3)
    reps = 6000
    for _ in range(reps):
        truth, fitted = _replicate(rng)
        hits += jn.leave_one_out_calibration(truth, fitted).covers.mean(axis=0)
    coverage = hits / reps
    np.testing.assert_allclose(coverage, 0.95, atol=0.009)


def test_held_out_estimate_by_hand():
    truth = np.array([[1.0, 2.0], [2.0, 1.0], [4.0, 0.5], [1.5, 1.5]])
    fitted = truth * np.exp(np.array([[0.1, -0.2], [0.3, 0.0], [0.2, -0.1], [0.0, -0.3]]))
    res = jn.leave_one_out_calibration(truth, fitted, level=0.9)
    # point 0: the other three offsets log(true/fitted) are (-0.3, 0), (-0.2, 0.1), (0, 0.3)
    b = np.array([-0.5 / 3, 0.4 / 3])
    np.testing.assert_allclose(res.estimate[0], fitted[0] * np.exp(b), rtol=1e-12)
    sd = np.array([np.std([-0.3, -0.2, 0.0], ddof=1), np.std([0.0, 0.1, 0.3], ddof=1)])
    half = 2.919986 * sd * np.sqrt(1 + 1 / 3)  # t(0.95, 2)
    np.testing.assert_allclose(res.upper[0] / res.estimate[0], np.exp(half), rtol=1e-6)
    np.testing.assert_allclose(res.offset, -np.log(fitted / truth).mean(axis=0), rtol=1e-12)
    assert res.covers.shape == (4, 2) and res.level == 0.9


def test_calibration_input_is_checked():
    with pytest.raises(jn.FitError, match="at least 3 are needed"):
        jn.leave_one_out_calibration(np.ones((2, 3)), np.ones((2, 3)))
    with pytest.raises(jn.FitError, match="must be finite and > 0"):
        jn.leave_one_out_calibration(np.ones((4, 3)), np.zeros((4, 3)))
    with pytest.raises(jn.FitError, match="must both be"):
        jn.leave_one_out_calibration(np.ones((4, 3)), np.ones((4, 2)))
    with pytest.raises(jn.FitError, match="level=nan"):
        jn.leave_one_out_calibration(np.ones((4, 3)), 2 * np.ones((4, 3)), level="high")
    with pytest.raises(jn.FitError, match="level=1.5"):
        jn.leave_one_out_calibration(np.ones((4, 3)), 2 * np.ones((4, 3)), level=1.5)


def test_calibrated_intervals_of_a_new_fit_cover_at_their_level():
    """calibrated_intervals for a new point: calibrate on n = 9 training offsets
    r_i ~ N(μ, σ²), fit a new point whose log θ̂ = log θ − r_0 + ε with its own noise
    ε ~ N(0, se²), shift it by the training mean and take the interval. Its error
    r_0 − r̄ − ε has variance σ²(1 + 1/n) + se². With se = 0 the t(n − 1) interval is
    exact: 20,000 replicates, coverage within ±0.006 of 0.95 (4 standard errors of
    0.0015). With se = σ it is approximate (the t quantile for a partly known variance)
    and must not undercover: ≥ 0.945 (0.973 in 200,000 replicates). Mutants, computed
    from t(8) or by Monte Carlo: (1 + 1/n) dropped covers 0.940 at se = 0; se left out
    0.868 at se = σ; a normal quantile 0.914 at se = 0."""
    rng = np.random.default_rng(20261225)
    n, mu, sigma = 9, 0.4, 0.3
    for se, lo, hi in ((0.0, 0.944, 0.956), (sigma, 0.945, 1.0)):
        hits = 0
        reps = 20_000
        for _ in range(reps):
            r = rng.normal(mu, sigma, n + 1)
            train, r0 = r[:n], r[n]
            log_true = rng.uniform(-1.0, 1.0)
            fitted = log_true - r0 + rng.normal(0.0, se) if se else log_true - r0
            value = np.exp(fitted + train.mean())
            (a, b) = jn.calibrated_intervals(
                {"F_star": value}, {"F_star": se}, {"F_star": train.std(ddof=1)}, n
            )["F_star"]
            hits += a <= np.exp(log_true) <= b
        assert lo <= hits / reps <= hi, (se, hits / reps)


def test_calibrated_intervals_input():
    out = jn.calibrated_intervals(
        {"F_star": 2.0, "k": 10.0}, {"F_star": float("inf"), "k": 0.1}, {"F_star": 0.3}, 9
    )
    assert out == {"F_star": (0.0, float("inf"))}  # an unidentified value has no bound
    with pytest.raises(jn.FitError, match="n_points=2 must be >= 3"):
        jn.calibrated_intervals({}, {}, {}, 2)
