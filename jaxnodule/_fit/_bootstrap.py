"""The seed-set bootstrap of a particle-route fit (:func:`seed_bootstrap`).

A particle-route fit minimises χ²/2 of ensemble-mean model rates over one fixed set of S
simulation seeds. Its estimate θ̂ therefore carries two errors: the data's (σ per rate)
and the seed set's (another set of S seeds gives another sample objective, and another
minimum). The Fisher errors of :func:`~._particle_fit.fit_particle` add the two as
σ² + s² per rate, with the model's Jacobian taken as known. This bootstrap resamples both
instead, at the reported point and without new simulations:

* a replicate seed set: S seeds drawn with replacement from the fit's S seeds, the same
  draw for every condition (they share their seeds: common random numbers, so the
  replicate keeps the correlation of the model's Monte-Carlo error across conditions and
  windows, which the Fisher errors leave out), which gives replicate model rates R_b and,
  with ``resample_jacobian=True``, a replicate Jacobian J_b (the estimator's own noise;
  by default the fit's Jacobian J is kept, see below);
* replicate data y*_b = R̄(θ̂) + σ ε_b, ε_b ~ N(0, 1) (a parametric bootstrap of the data
  at the fitted model);
* the replicate estimate θ*_b = θ̂ + δ_b, δ_b the minimiser of the replicate's χ²/2 with
  the model linearised at θ̂ (one Gauss–Newton step, exact for the linearised problem):
  δ_b = −(J_bᵀ W_b J_b)⁻¹ J_bᵀ W_b (R_b − y*_b), W_b = diag 1/(σ² + s_b²).

This is the linearised ("one-step") bootstrap: it does not follow the model's curvature
in θ over the interval. Why the Jacobian is kept by default: θ̂ moves with the seed set
through the sample objective's rates, whose slope over the interval's scale is the
expected derivative, not one noisy estimate of it. A replicate Jacobian divides by that
noise: with 4 seeds its 1-parameter spread came out 19 times the Fisher error, driven by
replicates whose resampled slope was near 0 (measured in
``tests/test_particle_grad.py``'s fit). Both variants' coverage is measured in
``docs/fitting.md`` (``benchmarks/particle_fit_coverage.py``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["seed_bootstrap", "percentile_interval", "jacobian_noise", "bootstrap_intervals"]


def jacobian_noise(eff, grads_s) -> np.ndarray:
    """The part of the Fisher matrix ĝᵀWĝ that is the gradient estimator's own noise.

    Each condition's gradient ĝ_m is a mean over S seeds, so E[ĝ_m ĝ_mᵀ] = g_m g_mᵀ +
    Cov(ĝ_m): the plain Fisher matrix Σ_m ĝ_m ĝ_mᵀ/eff_m² overstates the information by
    Σ_m Cov(ĝ_m)/eff_m², most along the weakly identified directions, whose errors it
    therefore understates. Subtracting this estimate (the per-seed covariance over S)
    removes that bias on average (an errors-in-variables correction).

    Args:
        eff: (M,) total error of each rate, sqrt(σ² + s²), µm/h.
        grads_s: (M, S, P) per-seed gradient terms.

    Returns:
        (P, P) Σ_m Cov(ĝ_m)/eff_m².
    """
    g = np.asarray(grads_s, float)
    m, s, p = g.shape
    if s < 2:
        raise ValueError(f"the Jacobian's noise needs >= 2 seeds, got {s}")
    d = g - g.mean(1, keepdims=True)
    cov = np.einsum("msp,msq->mpq", d, d) / ((s - 1) * s)
    return np.einsum("mpq,m->pq", cov, 1.0 / np.asarray(eff, float) ** 2)


def seed_bootstrap(
    err,
    rates_s,
    grads_s,
    *,
    n_boot: int = 2000,
    seed: int = 0,
    identified=None,
    resample_jacobian: bool = False,
    noise=None,
    jacobian=None,
) -> np.ndarray:
    """Replicate offsets δ_b of log θ from the seed-set bootstrap.

    The replicates are drawn, in this order, from ``numpy.random.default_rng(seed)``:
    the seed indices ``integers(0, S, (B, S))``, then ``standard_normal((M, B))`` for the
    data. The measured rates themselves do not enter: the replicate data are drawn at the
    fitted model (a parametric bootstrap), so δ_b centres on the reported point.

    Args:
        err: (M,) their errors σ, µm/h (> 0).
        rates_s: (M, S) per-seed model rates at the fit, µm/h; column s is seed s of every
            condition.
        grads_s: (M, S, P) per-seed gradient terms ∂rate/∂log θ at the fit.
        n_boot: replicates B.
        seed: seed of the resampling (NumPy ``default_rng``).
        identified: (P, K) orthonormal basis of the identified directions of log θ (the
            Fisher eigenvectors kept); ``None``: all of them. δ_b is solved within it.
        resample_jacobian: use each replicate's resampled mean gradient J_b (True) or
            the fit's J (False, the default) in the step.
        noise: (P, P) subtracted from each replicate's normal matrix JᵀW_bJ (the
            estimator's own noise, :func:`jacobian_noise`, as the fit's Fisher matrix
            subtracts it); ``None``: nothing.
        jacobian: (M, P) the Jacobian of every replicate when it is not resampled (the
            fit's, from a larger ensemble of seeds than ``rates_s``'); ``None``: the mean
            of ``grads_s``.

    Returns:
        (B, P) offsets δ_b of log θ; NaN where a replicate's normal matrix is not
        positive definite within the identified subspace (counted by the caller).
    """
    err = np.asarray(err, float)
    rates_s, grads_s = np.asarray(rates_s, float), np.asarray(grads_s, float)
    m, s = rates_s.shape
    p = grads_s.shape[-1]
    if s < 2:
        raise ValueError(f"the seed bootstrap needs >= 2 seeds, got {s}")
    if n_boot < 1:
        raise ValueError(f"n_boot={n_boot} must be >= 1")
    u = np.eye(p) if identified is None else np.asarray(identified, float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, s, size=(n_boot, s))  # one draw of seeds for all conditions
    rb = rates_s[:, idx]  # (M, B, S)
    r_mean = rb.mean(-1)
    r_se = rb.std(-1, ddof=1) / np.sqrt(s)
    if resample_jacobian:
        if jacobian is not None:
            raise ValueError("pass either resample_jacobian=True or a fixed jacobian")
        jb = grads_s[:, idx].mean(2)  # (M, B, P)
    else:
        j = grads_s.mean(1) if jacobian is None else np.asarray(jacobian, float)
        if j.shape != (m, p):
            raise ValueError(f"jacobian has shape {j.shape}, expected (M, P) = {(m, p)}")
        jb = np.broadcast_to(j[:, None, :], (m, n_boot, p))
    y_star = rates_s.mean(1)[:, None] + err[:, None] * rng.standard_normal((m, n_boot))
    w = 1.0 / (err[:, None] ** 2 + r_se**2)  # (M, B)
    ju = jb @ u  # (M, B, K): the Jacobian within the identified subspace
    a = np.einsum("mbk,mb,mbl->bkl", ju, w, ju)
    if noise is not None:
        a = a - (u.T @ np.asarray(noise, float) @ u)[None]
    g = np.einsum("mbk,mb->bk", ju, w * (r_mean - y_star))
    out = np.full((n_boot, p), np.nan)
    if u.shape[1] == 0:
        return out
    # a replicate whose normal matrix is not positive definite has no minimum (possible
    # once the estimator's noise is subtracted): dropped, and counted by the caller
    ok = np.all(np.linalg.eigvalsh(a) > 0, axis=1)
    out[ok] = -np.einsum("pk,bk->bp", u, np.linalg.solve(a[ok], g[ok][..., None])[..., 0])
    return out


def bootstrap_intervals(
    names, z_hat, se_log, err, rates_s, grads_s, *, n_boot, seed, identified, jacobian=None
):
    """The fit's bootstrap summary: 95 % intervals, robust log s.e. and replicates kept.

    Args:
        names: fitted names; z_hat: (P,) log θ̂; se_log: (P,) Fisher log s.e. (inf marks a
            parameter along an unidentified direction: it gets (0, inf) and inf).
        err, rates_s, grads_s, n_boot, seed, identified, jacobian: as
            :func:`seed_bootstrap`
            (``n_boot = 0``: no bootstrap, empty dicts).

    Returns:
        (name → (lo, hi), name → s.e. of log θ, number of finite replicates).
    """
    if not n_boot:
        return {}, {}, 0
    deltas = seed_bootstrap(
        err,
        rates_s,
        grads_s,
        n_boot=n_boot,
        seed=seed,
        identified=identified,
        jacobian=jacobian,
    )
    lo, hi, sd = percentile_interval(z_hat, deltas)
    ci, se = {}, {}
    for i, k in enumerate(names):
        bounded = bool(np.isfinite(se_log[i]))
        ci[k] = (float(lo[i]), float(hi[i])) if bounded else (0.0, np.inf)
        se[k] = float(sd[i]) if bounded else np.inf
    return ci, se, int(np.all(np.isfinite(deltas), axis=1).sum())


def percentile_interval(z_hat, deltas, level: float = 0.95):
    """Percentile interval of θ from bootstrap offsets of log θ.

    Args:
        z_hat: (P,) log θ̂.
        deltas: (B, P) offsets (NaN rows are dropped).
        level: coverage of the interval.

    Returns:
        (lo (P,), hi (P,)) in θ, and robust bootstrap standard errors of log θ (P,): half
        the width of the central 68.27 % of the offsets (the sd of a normal; unlike the
        sample sd it stays finite when a few replicates run far out).
    """
    d = np.asarray(deltas, float)
    d = d[np.all(np.isfinite(d), axis=1)]
    if len(d) < 2:
        nan = np.full(np.shape(z_hat), np.nan)
        return nan, nan, nan
    q = np.quantile(d, [(1 - level) / 2, (1 + level) / 2], axis=0)
    z = np.asarray(z_hat, float)
    q1 = np.quantile(d, [0.5 - 0.6826895 / 2, 0.5 + 0.6826895 / 2], axis=0)
    return np.exp(z + q[0]), np.exp(z + q[1]), (q1[1] - q1[0]) / 2
