"""The seed-set bootstrap of the particle-route fit (jaxnodule/_fit/_bootstrap.py).

On a linear model with a known Jacobian the linearised bootstrap is exact, so the
covariance of its replicate offsets must equal the sandwich formula written here from
the definition of the estimator: δ = −(JᵀWJ)⁻¹JᵀW (R − y*), with Cov(R − y*) =
diag σ² + Ĉ/S, Ĉ the per-seed covariance of the conditions' rates (one seed is one
simulation of every condition, so the conditions are correlated through it). Mutants
this catches: data not redrawn (Cov loses diag σ²), each condition resampling its seeds
on its own (Ĉ loses its off-diagonal part), the wrong sign of the step, the replicate
solved outside the identified subspace.
"""

import numpy as np
import pytest

from jaxnodule.internal import jacobian_noise, percentile_interval, seed_bootstrap

RNG = np.random.default_rng(20261224)
M, S, P = 5, 400, 2
J = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [1.0, -1.0], [2.0, 0.5]])
MU = np.array([10.0, 12.0, 9.0, 11.0, 14.0])
L = np.array([[1.0, 0.2], [1.1, 0.1], [0.9, 0.3], [1.0, -0.2], [1.2, 0.0]])  # common part
TAU = np.array([0.3, 0.4, 0.3, 0.5, 0.2])  # each condition's own noise
SIGMA = np.array([0.05, 0.06, 0.05, 0.07, 0.08])  # data errors, comparable with s
XI = RNG.standard_normal((S, 2))
RATES = MU[:, None] + L @ XI.T + TAU[:, None] * RNG.standard_normal((M, S))  # (M, S)
GRADS = np.broadcast_to(J[:, None, :], (M, S, P)).copy()  # a noise-free Jacobian


def _sandwich(sigma, c_hat, identified=None):
    """Cov δ = A⁻¹ JᵀW Σ W J A⁻¹ within the identified subspace."""
    u = np.eye(P) if identified is None else identified
    ju = J @ u
    w = np.diag(1.0 / (sigma**2 + np.diag(c_hat) * S / (S - 1) / S))
    sig = np.diag(sigma**2) + c_hat / S
    a_inv = np.linalg.inv(ju.T @ w @ ju)
    cov_k = a_inv @ ju.T @ w @ sig @ w @ ju @ a_inv
    return u @ cov_k @ u.T


def test_bootstrap_covariance_is_the_sandwich_of_data_and_seed_noise():
    b = 20_000
    d = seed_bootstrap(SIGMA, RATES, GRADS, n_boot=b, seed=1)
    assert d.shape == (b, P) and np.all(np.isfinite(d))
    c_hat = np.cov(RATES, bias=True)  # the bootstrap resamples the empirical distribution
    want = _sandwich(SIGMA, c_hat)
    got = np.cov(d.T)
    sd_w, sd_g = np.sqrt(np.diag(want)), np.sqrt(np.diag(got))
    # the sd of a sample sd over B draws is sd/sqrt(2B) = 0.5 %; the replicate weights
    # 1/(σ² + s_b²) vary by ~sqrt(2/S) = 7 % around their mean, a second-order effect
    np.testing.assert_allclose(sd_g, sd_w, rtol=0.03)
    corr_w = want[0, 1] / np.prod(sd_w)
    corr_g = got[0, 1] / np.prod(sd_g)
    assert corr_g == pytest.approx(corr_w, abs=0.03)
    # the replicates centre on the fit: |mean| within 4 standard errors of zero
    assert np.all(np.abs(d.mean(0)) < 4 * sd_g / np.sqrt(b))
    # the conditions' shared seeds matter here: without Ĉ's off-diagonal part (each
    # condition resampled on its own) the sandwich differs by more than the tolerance
    indep = _sandwich(SIGMA, np.diag(np.diag(c_hat)))
    assert np.max(np.abs(np.sqrt(np.diag(indep)) / sd_w - 1)) > 0.15
    # and without the data's own noise, too
    no_data = _sandwich(np.full(M, 1e-9), c_hat)
    assert np.max(np.abs(np.sqrt(np.diag(no_data)) / sd_w - 1)) > 0.15


def test_each_replicate_is_the_weighted_least_squares_step_on_its_resampled_seeds():
    # the documented draw: default_rng(seed), seed indices integers(0, S, (B, S)) shared
    # by every condition, then the data's standard_normal((M, B)); each replicate is then
    # recomputed here by weighted least squares (numpy lstsq), independently of the code
    b, seed = 6, 11
    jn = GRADS + 0.1 * RNG.standard_normal(GRADS.shape)  # a noisy Jacobian this time
    kw = dict(n_boot=b, seed=seed, resample_jacobian=True)
    d = seed_bootstrap(SIGMA, RATES, jn, **kw)
    np.testing.assert_array_equal(d, seed_bootstrap(SIGMA, RATES, jn, **kw))
    fixed = seed_bootstrap(SIGMA, RATES, jn, n_boot=b, seed=seed)  # the default: the fit's J
    noise = np.array([[30.0, 5.0], [5.0, 20.0]])  # subtracted from each normal matrix
    less = seed_bootstrap(SIGMA, RATES, jn, n_boot=b, seed=seed, noise=noise)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, S, size=(b, S))
    eps = rng.standard_normal((M, b))
    for k in range(b):
        r = RATES[:, idx[k]]
        y_star = RATES.mean(1) + SIGMA * eps[:, k]
        sw = 1.0 / np.sqrt(SIGMA**2 + r.var(1, ddof=1) / S)
        # minimise Σ w (R_b + J_b δ − y*)²: lstsq of sqrt(w) J_b δ = −sqrt(w)(R_b − y*)
        for got, jk in [(d[k], jn[:, idx[k]].mean(1)), (fixed[k], jn.mean(1))]:
            rhs = -sw * (r.mean(1) - y_star)
            want = np.linalg.lstsq(sw[:, None] * jk, rhs, rcond=None)[0]
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        jw = sw[:, None] * jn.mean(1)
        want = np.linalg.solve(jw.T @ jw - noise, jw.T @ (-sw * (r.mean(1) - y_star)))
        np.testing.assert_allclose(less[k], want, rtol=1e-9, atol=1e-12)


def test_unidentified_direction_gets_no_step_and_percentiles_follow_quantiles():
    # the second parameter has a zero Jacobian column: solved within the first axis only
    g0 = GRADS.copy()
    g0[..., 1] = 0.0
    u = np.array([[1.0], [0.0]])
    d = seed_bootstrap(SIGMA, RATES, g0, n_boot=3000, seed=2, identified=u)
    assert np.all(d[:, 1] == 0.0) and np.all(np.isfinite(d[:, 0]))
    want = _sandwich(SIGMA, np.cov(RATES, bias=True), identified=u)
    assert d[:, 0].std() == pytest.approx(np.sqrt(want[0, 0]), rel=0.06)
    # without the subspace the normal matrix is singular: every replicate is NaN
    bad = seed_bootstrap(SIGMA, RATES, g0, n_boot=10, seed=2)
    assert np.all(np.isnan(bad))
    lo, hi, sd = percentile_interval(np.log([2.0, 0.1]), d)
    q = np.quantile(d[:, 0], [0.025, 0.975])
    assert lo[0] == pytest.approx(2.0 * np.exp(q[0])) and hi[0] == pytest.approx(2.0 * np.exp(q[1]))
    # the robust s.e.: half the central 68.27 % range, the sd for normal replicates
    q1 = np.quantile(d[:, 0], [0.15865525, 0.84134475])
    assert sd[0] == pytest.approx((q1[1] - q1[0]) / 2, rel=1e-6)
    assert sd[0] == pytest.approx(d[:, 0].std(), rel=0.06)
    with pytest.raises(ValueError, match="n_boot=0"):
        seed_bootstrap(SIGMA, RATES, GRADS, n_boot=0)
    with pytest.raises(ValueError, match=">= 2 seeds"):
        seed_bootstrap(SIGMA, RATES[:, :1], GRADS[:, :1], n_boot=5)


def test_jacobian_noise_removes_the_estimators_bias_from_the_fisher_matrix():
    """E[ĝĝᵀ] = ggᵀ + Cov ĝ: over 4000 replicate seed sets of S = 8 seeds with a known
    per-seed covariance, the plain Fisher matrix Σ ĝĝᵀ/eff² exceeds the true one by
    Σ Cov/(S eff²) (written out here), and subtracting ``jacobian_noise`` leaves it
    unbiased within 5 Monte-Carlo standard errors. Mutants: the covariance not divided by
    S, the 1/eff² weight dropped, ddof 0."""
    rng = np.random.default_rng(5)
    s, reps = 8, 4000
    eff = np.array([0.5, 0.8, 0.6, 1.0, 0.7])
    chol = [np.array([[2.0, 0.0], [0.6 * k, 1.0 + 0.2 * k]]) for k in range(M)]
    true = (J / eff[:, None] ** 2).T @ J
    excess = sum(c @ c.T / s / eff[k] ** 2 for k, c in enumerate(chol))
    plain, fixed = [], []
    for _ in range(reps):
        gs = J[:, None, :] + np.stack([rng.standard_normal((s, P)) @ chol[k].T for k in range(M)])
        g = gs.mean(1)
        f = (g / eff[:, None] ** 2).T @ g
        plain.append(f)
        fixed.append(f - jacobian_noise(eff, gs))
    plain, fixed = np.asarray(plain), np.asarray(fixed)
    se = fixed.std(0, ddof=1) / np.sqrt(reps)
    assert np.all(np.abs(fixed.mean(0) - true) < 5 * se), (fixed.mean(0), true, se)
    np.testing.assert_allclose(plain.mean(0) - true, excess, atol=float(5 * se.max()))
    assert np.all(np.diag(excess) > 10 * se.diagonal())  # the bias is resolved here
    with pytest.raises(ValueError, match=">= 2 seeds"):
        jacobian_noise(eff, np.zeros((M, 1, P)))


def test_reported_errors_are_the_sandwich_and_match_the_spread_of_repeated_fits():
    """particle_fit_errors' covariance against the scatter of the estimator it describes.

    A linear model R(θ) = MU + Jθ with the per-seed noise of RATES' law (conditions
    correlated through the seed, as the particle route's conditions share their seeds).
    Each of 4000 replicate "fits" draws 8 fit seeds and data y = MU + σε, and θ̂ is the
    weighted least-squares minimum with W = 1/(σ² + s²), s the 8 seeds' standard error:
    exactly the sample objective fit_particle minimises. The reported errors, with the
    model covariance from a 32-seed ensemble (the fit's 8 and 24 more), must match the
    empirical sd of θ̂; the Fisher errors, which treat the conditions as independent,
    must not (mutants: Σ diagonal, Σ without its 1/S, Σ from the data errors alone).
    """
    from jaxnodule.internal import particle_fit_errors

    rng = np.random.default_rng(7)
    b, s_fit, s_jac = 4000, 8, 32
    names = ("a", "b")
    thetas, se_rep, se_fis = [], [], []
    g_j = np.broadcast_to(J[:, None, :], (M, s_jac, P))
    for _ in range(b):
        xi = rng.standard_normal((s_jac, 2))
        r_j = MU[:, None] + L @ xi.T + TAU[:, None] * rng.standard_normal((M, s_jac))
        r_s = r_j[:, :s_fit]
        y = MU + SIGMA * rng.standard_normal(M)
        pred0, se = r_s.mean(1), r_s.std(1, ddof=1) / np.sqrt(s_fit)
        w = 1.0 / (SIGMA**2 + se**2)
        theta = -np.linalg.solve((J.T * w) @ J, (J.T * w) @ (pred0 - y))
        shift = (J @ theta)[:, None]  # the linear model's rates at θ̂
        e = particle_fit_errors(
            names,
            theta,
            y,
            SIGMA,
            pred0 + shift[:, 0],
            se,
            r_s + shift,
            g_j[:, :s_fit],
            g_j,
            r_j=r_j + shift,
            n_bootstrap=0,
        )
        # θ̂ is the minimum: the Gauss-Newton step from it is zero
        assert e["converged"] and "drop" not in e["message"]
        thetas.append(theta)
        se_rep.append([e["stderr_log"][k] for k in names])
        se_fis.append([e["stderr_log_fisher"][k] for k in names])
    sd = np.std(thetas, axis=0, ddof=1)
    rep = np.sqrt(np.mean(np.square(se_rep), axis=0))
    fis = np.sqrt(np.mean(np.square(se_fis), axis=0))
    # the sd of a sample sd over 4000 replicates is 1.1 %; the weights' own noise is a
    # second-order effect on the sandwich
    np.testing.assert_allclose(rep, sd, rtol=0.05)
    assert np.max(np.abs(fis / sd - 1)) > 0.15, (fis, sd)
