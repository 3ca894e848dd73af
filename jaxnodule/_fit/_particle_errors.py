"""The end of a particle-route fit: its Jacobian ensemble, final step and uncertainties.

* :func:`finish_fit`: at the best evaluation of a fixed-seed fit, one joint evaluation
  of a 4× larger seed ensemble (the Jacobian and the model's Monte-Carlo covariance
  between conditions), a final Gauss–Newton step with that Jacobian, kept if it lowers χ²
  on the fit's seeds, then the errors. :func:`~._particle_fit.fit_particle` ends with
  it, and ``benchmarks/particle_fit_coverage.py --reevaluate`` runs it on saved fits.
* :func:`particle_fit_errors` (no simulation): what
  :class:`~._particle_fit.ParticleFitResult` reports about the errors: the sandwich
  covariance of the weighted least squares with the shared-seed covariance of the model
  rates, the Fisher (Gauss–Newton) errors with each rate weighted by 1/(σ² + s²), the
  identified combinations, the seed-set bootstrap (:mod:`._bootstrap`), the convergence
  test, χ² and its p-value, and the warnings of the message.
"""

from __future__ import annotations

import numpy as np

from .._core import Params
from ._bootstrap import bootstrap_intervals, jacobian_noise
from ._particle_grad import PatchSetup
from ._particle_rates import particle_rates
from ._result import _laplace

__all__ = ["finish_fit", "particle_fit_errors"]


def particle_fit_errors(
    names,
    z_fit,
    y,
    err,
    pred,
    pred_se,
    r_s,
    g_s,
    g_j,
    *,
    r_j=None,
    n_bootstrap: int = 2000,
    seed: int = 0,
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
        r_j: (M, S_J) per-seed rates of the Jacobian ensemble, whose covariance across
            conditions is the model's Monte-Carlo covariance in the sandwich (``None``:
            ``r_s``).
        n_bootstrap: bootstrap replicates (0: none).
        seed: the bootstrap's resampling seed.

    Returns:
        dict of the :class:`~._particle_fit.ParticleFitResult` fields stderr_log, stderr,
        cov_log, ci95 (the sandwich), stderr_log_fisher, ci95_fisher, fisher_eigvals,
        fisher_eigvecs, residuals, chi2, converged, message, ci95_bootstrap,
        stderr_log_bootstrap, n_bootstrap, dof, chi2_pvalue, fisher_noise and jacobian.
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
    cov_f, se_f, _, _ = _laplace(names, fisher)
    w, v = np.linalg.eigh(fisher)
    good = w > max(float(np.abs(w).max()), 1e-300) * 1e-10
    # The reported covariance is the sandwich A⁺ ĝᵀW Σ W ĝ A⁺ (A = ĝᵀWĝ, W = diag 1/eff²)
    # with Σ = diag σ² + Cov(model rates)/S. The model rates of all conditions come from
    # the same S seeds (common random numbers), so their Monte-Carlo errors are strongly
    # correlated (measured: 0.8–0.9 between conditions' onset windows). The Fisher matrix
    # alone treats them as independent: over 20 synthetic data sets its errors were 0.052
    # and 0.050 for log F* and log α against a scatter of 0.069 and 0.074, and 0.053
    # for log C against 0.040 (docs/fitting.md, "Uncertainties"). The per-seed
    # covariance comes from the Jacobian ensemble (S_J seeds: an M × M covariance from
    # the fit's 8 seeds alone has rank ≤ 7 and is too noisy to put in an interval).
    r_cov = np.asarray(r_s if r_j is None else r_j, float)
    s_fit = np.asarray(r_s).shape[1]
    sigma = np.diag(err**2) + np.cov(r_cov).reshape(len(y), len(y)) / s_fit
    a_plus = (v[:, good] / w[good]) @ v[:, good].T
    jw = g / eff[:, None] ** 2  # W ĝ
    sand = a_plus @ jw.T @ sigma @ jw @ a_plus
    # the Fisher covariance's inf/NaN pattern marks the unidentified directions
    se_log = np.where(np.isinf(se_f), np.inf, np.sqrt(np.maximum(np.diag(sand), 0.0)))
    cov = np.where(np.isnan(cov_f), np.nan, sand)
    np.fill_diagonal(cov, se_log**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(good, np.einsum("pk,pq,qk->k", v, noise, v) / w, np.nan)
    # converged when a Gauss-Newton step from the reported point would lower χ² by less
    # than 1 (the step stays inside the 1-σ region of the identified directions)
    grad = (g / eff[:, None]).T @ ((pred - y) / eff)
    drop = float(np.sum((v[:, good].T @ grad) ** 2 / w[good]))
    converged = bool(np.isfinite(drop) and drop < 1.0 and good.any())

    def interval(se):
        return {
            k: (values[k] * np.exp(-1.96 * se[i]), values[k] * np.exp(1.96 * se[i]))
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
        stderr_log_fisher=dict(zip(names, se_f.tolist(), strict=True)),
        ci95_fisher=interval(se_f),
        fisher_eigvals=w,
        fisher_eigvecs=v,
        residuals=(pred - y) / eff,
        chi2=chi2,
        converged=converged,
        message=message,
        ci95=interval(se_log),
        ci95_bootstrap=ci_boot,
        stderr_log_bootstrap=se_boot,
        n_bootstrap=n_ok,
        dof=dof,
        chi2_pvalue=p_value,
        fisher_noise=noise,
        jacobian=g,
    )


def finish_fit(
    data,
    names,
    z_fit,
    fit_eval,
    seeds,
    *,
    fixed: Params,
    setup: PatchSetup,
    jacobian_seeds: int,
    jacobian_seed: int | None = None,
    polish: bool = True,
    max_step: float = 1.0,
    best_loss: float | None = None,
    evaluate=None,
    executor=None,
    n_bootstrap: int = 2000,
    seed: int = 0,
) -> dict:
    """The end of a fixed-seed fit: the Jacobian ensemble, the final Gauss–Newton step and
    the errors (:func:`~._particle_fit.fit_particle`'s last stage, also run on saved
    fits by ``benchmarks/particle_fit_coverage.py --reevaluate``).

    Args:
        data: the fit's :class:`jaxnodule.RateData`.
        names: fitted names; z_fit: (P,) log θ of the best evaluation.
        fit_eval: (pred (M,), pred_se (M,), rates_s (M, S), grads_s (M, S, P)) there, over
            the fit's ``seeds``.
        fixed, setup: as :func:`~._particle_fit.fit_particle`.
        jacobian_seeds, jacobian_seed, polish, max_step, executor, n_bootstrap, seed: as
            :func:`~._particle_fit.fit_particle` (``jacobian_seeds`` a number here).
        best_loss: χ²/2 of the best evaluation (default: from ``fit_eval``).
        evaluate: ``z -> (χ²/2, fit_eval)`` on the fit's seeds (default: a fresh
            :func:`~._particle_rates.particle_rates` call);
            :func:`~._particle_fit.fit_particle` passes its own, which records the
            evaluation in the loss history.

    Returns:
        dict of :class:`~._particle_fit.ParticleFitResult` fields: values, predictions,
        prediction_se, seed_rates, seed_grads, the jacobian_* fields, polished and the
        errors of :func:`particle_fit_errors`.
    """
    y = np.asarray(data.rate, float)
    err = np.asarray(data.error, float)
    pred, pred_se, r_s, g_s = fit_eval
    values = {k: float(np.exp(z_fit[i])) for i, k in enumerate(names)}
    if evaluate is None:

        def evaluate(z):
            theta = {k: float(np.exp(z[i])) for i, k in enumerate(names)}
            p, ps, _, rs, gs = particle_rates(
                theta,
                data,
                fixed=fixed,
                setup=setup,
                seeds=seeds,
                executor=executor,
                per_seed=True,
            )
            return 0.5 * float(np.sum((p - y) ** 2 / (err**2 + ps**2))), (p, ps, rs, gs)

    if best_loss is None:
        best_loss = 0.5 * float(np.sum((pred - y) ** 2 / (err**2 + pred_se**2)))
    # The Jacobian behind the errors, from a larger ensemble at the reported point: one
    # joint evaluation of the fit's seeds and the further ones (joint, so that every
    # seed's score term has the whole ensemble's leave-one-out baseline). The prediction,
    # χ² and s stay the fit's own seeds' (θ̂ follows their noise); only the slope, an
    # expectation, and the covariance of the seeds' rates across conditions are better
    # estimated by more seeds.
    first = max(seeds) + 1 if jacobian_seed is None else int(jacobian_seed)
    jac_seeds = tuple(seeds) + tuple(range(first, first + jacobian_seeds - len(seeds)))
    r_j, g_j, jac_at = r_s, g_s, dict(values)
    if len(jac_seeds) > len(seeds):
        r_j, g_j = particle_rates(
            values,
            data,
            fixed=fixed,
            setup=setup,
            seeds=jac_seeds,
            executor=executor,
            per_seed=True,
        )[3:]
    polished = False
    if polish:
        # One Gauss–Newton step with that Jacobian, kept if it lowers χ²/2 on the fit's
        # seeds: LM's last steps used the fit's own noisy Jacobian and stop within about
        # 1 s.e. of the sample objective's minimum (measured in docs/fitting.md). The
        # errors keep the ensemble's Jacobian of the point before the step (≲ 1 s.e.).
        jac = g_j.mean(1)
        eff = np.sqrt(err**2 + pred_se**2)
        a = (jac / eff[:, None] ** 2).T @ jac
        w, v = np.linalg.eigh(a)
        good = w > max(float(np.abs(w).max()), 1e-300) * 1e-10
        step = -(v[:, good] / w[good]) @ (v[:, good].T @ (jac.T @ ((pred - y) / eff**2)))
        step *= min(1.0, max_step / max(float(np.abs(step).max()), 1e-300))
        loss, trial = evaluate(z_fit + step)
        if loss < best_loss:
            polished = True
            z_fit = z_fit + step
            pred, pred_se, r_s, g_s = trial
            values = {k: float(np.exp(z_fit[i])) for i, k in enumerate(names)}
    errors = particle_fit_errors(
        names,
        z_fit,
        y,
        err,
        pred,
        pred_se,
        r_s,
        g_s,
        g_j,
        r_j=r_j,
        n_bootstrap=n_bootstrap,
        seed=seed,
    )
    if polished:
        errors["message"] += "; includes a final Gauss-Newton step with the ensemble Jacobian"
    return dict(
        values=values,
        predictions=pred,
        prediction_se=pred_se,
        seed_rates=r_s,
        seed_grads=g_s,
        jacobian_seeds=jac_seeds,
        jacobian_grads=g_j,
        jacobian_rates=r_j,
        jacobian_at=jac_at,
        polished=polished,
        **errors,
    )
