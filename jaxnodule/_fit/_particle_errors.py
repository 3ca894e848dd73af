"""The uncertainties of a particle-route fit at its reported point (:func:`particle_fit_errors`).

Given the fit's per-seed rates and gradient terms, it computes what
:class:`~._particle_fit.ParticleFitResult` reports about the errors: the Fisher
(Gauss–Newton) covariance with each rate weighted by 1/(σ² + s²), the identified
combinations, the seed-set bootstrap (:mod:`._bootstrap`), the convergence test, χ² and
its p-value, and the warnings of the message. It runs no simulation, so a benchmark can
reevaluate saved fits through the same code (``benchmarks/particle_fit_coverage.py``).
"""

from __future__ import annotations

import numpy as np

from ._bootstrap import bootstrap_intervals, jacobian_noise
from ._result import _laplace

__all__ = ["particle_fit_errors"]


def particle_fit_errors(
    names, z_fit, y, err, pred, pred_se, r_s, g_s, g_j, *, n_bootstrap: int = 2000, seed: int = 0
) -> dict:
    """The error fields of a particle-route fit.

    Args:
        names: fitted names (P).
        z_fit: (P,) log θ̂.
        y, err: (M,) measured rates and their errors σ, µm/h.
        pred, pred_se: (M,) the model rates at θ̂ over the fit's S seeds and their
            Monte-Carlo standard errors s.
        r_s, g_s: (M, S) per-seed rates and (M, S, P) per-seed gradient terms over the
            fit's seeds (the bootstrap resamples these).
        g_j: (M, S_J, P) per-seed gradient terms of the Jacobian ensemble (S_J ≥ S; its
            mean is the Jacobian ĝ of every error below).
        n_bootstrap: bootstrap replicates (0: none).
        seed: the bootstrap's resampling seed.

    Returns:
        dict of the :class:`~._particle_fit.ParticleFitResult` fields stderr_log, stderr,
        cov_log, fisher_eigvals, fisher_eigvecs, residuals, chi2, converged, message,
        ci95, ci95_bootstrap, stderr_log_bootstrap, n_bootstrap, dof, chi2_pvalue,
        fisher_noise and jacobian.
    """
    names = tuple(names)
    values = {k: float(np.exp(z_fit[i])) for i, k in enumerate(names)}
    y, err, pred, pred_se = (np.asarray(a, float) for a in (y, err, pred, pred_se))
    g_j = np.asarray(g_j, float)
    eff = np.sqrt(err**2 + pred_se**2)  # data error and the model's Monte-Carlo error
    g = g_j.mean(1)
    # The Fisher information of the estimated gradients, Σ ĝĝᵀ/(σ² + s²). Each ĝ is a mean
    # over the seeds and E[ĝĝᵀ] = ggᵀ + Cov ĝ, so it overstates the information by the
    # gradients' own noise (jacobian_noise), most along the weakest combination. Measured
    # over 20 synthetic data sets (docs/fitting.md, "Uncertainties"): with the fit's own 8
    # seeds 95 % coverage was 0.75 and 0.70 for F* and α, and subtracting the noise
    # turned the smallest eigenvalue negative in 6 of the 20 fits: the noise estimate is
    # as noisy as the information it corrects. So the noise is cut at its source, a
    # larger Jacobian ensemble (fit_particle's jacobian_seeds), and not subtracted; the
    # message says when its share of a direction's information is still large.
    noise = jacobian_noise(eff, g_j)
    fisher = (g / eff[:, None] ** 2).T @ g
    # inf variance along directions the data do not identify (as the continuum route)
    cov, se_log, _, _ = _laplace(names, fisher)
    w, v = np.linalg.eigh(fisher)
    good = w > max(float(np.abs(w).max()), 1e-300) * 1e-10
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(good, np.einsum("pk,pq,qk->k", v, noise, v) / w, np.nan)
    # converged when a Gauss-Newton step from the reported point would lower χ² by less
    # than 1 (the step stays inside the 1-σ region of the identified directions)
    grad = (g / eff[:, None]).T @ ((pred - y) / eff)
    drop = float(np.sum((v[:, good].T @ grad) ** 2 / w[good]))
    converged = bool(np.isfinite(drop) and drop < 1.0 and good.any())
    ci95 = {
        k: (values[k] * np.exp(-1.96 * se_log[i]), values[k] * np.exp(1.96 * se_log[i]))
        for i, k in enumerate(names)
    }
    ci_boot, se_boot, n_ok = bootstrap_intervals(
        names,
        z_fit,
        se_log,
        err,
        r_s,
        g_s,
        n_boot=n_bootstrap,
        seed=seed,
        identified=v[:, good],
        jacobian=g,
    )
    message = (
        f"converged: a Gauss-Newton step would lower chi2 by {drop:.3g} < 1"
        if converged
        else f"not converged: a Gauss-Newton step would still lower chi2 by {drop:.3g} "
        f"(>= 1); raise steps"
    )
    # goodness of fit: "converged" is local, and a fit can settle in a wrong valley of
    # the sloppy direction (measured in docs/fitting.md: χ² = 44.6 for 5 dof, F* +46 %)
    chi2 = float(np.sum(((pred - y) / eff) ** 2))
    dof = len(y) - int(good.sum())
    from scipy.stats import chi2 as _chi2_dist  # scipy comes with the fit extras, not core

    p_value = float(_chi2_dist.sf(chi2, dof)) if dof > 0 else float("nan")
    if np.any(share > 0.5):
        k = int(np.nanargmax(share))
        comb = " ".join(f"{c:+.2f}·log {n}" for c, n in zip(v[:, k], names, strict=True))
        message += (
            f"; the gradient estimator's noise is {share[k]:.0%} of the information along "
            f"{comb}: its errors there may be too small (docs/fitting.md); raise "
            "jacobian_seeds"
        )
    if p_value < 1e-3:
        message += (
            f"; but chi2 = {chi2:.3g} for {dof} dof (p = {p_value:.2g}): the model does not "
            "fit these data here, possibly a local minimum; try n_starts > 1"
        )
    return dict(
        stderr_log=dict(zip(names, se_log.tolist(), strict=True)),
        stderr={k: values[k] * se_log[i] for i, k in enumerate(names)},
        cov_log=cov,
        fisher_eigvals=w,
        fisher_eigvecs=v,
        residuals=(pred - y) / eff,
        chi2=chi2,
        converged=converged,
        message=message,
        ci95=ci95,
        ci95_bootstrap=ci_boot,
        stderr_log_bootstrap=se_boot,
        n_bootstrap=n_ok,
        dof=dof,
        chi2_pvalue=p_value,
        fisher_noise=noise,
        jacobian=g,
    )
