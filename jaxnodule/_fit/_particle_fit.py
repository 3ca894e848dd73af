"""Route (b) of :func:`jaxnodule.fit`: fitting F*, α and C through the particle model.

Each condition's model rate is the ensemble mean contraction rate of a free patch of cells
(:class:`jaxnodule.PatchSetup`) over a fixed set of seeds (common random
numbers across conditions), and its gradient is the pathwise +
score-function estimator of :func:`jaxnodule.rates_and_gradients`
(conditions that differ only in their rate window share one simulation per seed). The
loss χ²/2 = ½ Σ_c ((R̄_c − y_c)/σ_c)² is minimised over log θ. Default: one fixed seed
set, so that the sample-average objective is deterministic, minimised by
Levenberg–Marquardt with the estimated Jacobian; the lowest-χ² evaluation, after a final
Gauss–Newton step with a 4× larger ensemble's Jacobian, is returned. Alternatives: optax
Adam on the same objective (``method="adam"``), or fresh seeds every iteration with a 1/t
step decay and Polyak averaging of the last third (``resample=True``, Adam).
Uncertainties (:mod:`._particle_errors`): the sandwich covariance of the weighted least
squares, with the Jacobian and the model's Monte-Carlo covariance between conditions
from that larger ensemble, the Fisher errors beside it, and a seed-set bootstrap. The
Fisher matrix's eigenvectors say which parameter combinations the rates identify.
"""

from __future__ import annotations

import sys
import time
from typing import NamedTuple

import numpy as np

from .._core import Params
from .._errors import FitError
from ._particle_errors import finish_fit
from ._particle_grad import FITTABLE, PatchSetup
from ._particle_rates import particle_rates


def _num(v):
    """A float for JSON: inf and NaN as None."""
    v = float(v)
    return v if np.isfinite(v) else None


__all__ = ["ParticleFitResult", "fit_particle"]


class ParticleFitResult(NamedTuple):
    """Result of a particle-route fit.

    Attributes:
        names: fitted parameters.
        values: fitted values (the lowest-χ² evaluation on the fixed seeds; with
            ``resample=True`` the average of the last third of the iterates).
        stderr_log, stderr: standard errors of log θ and of θ (delta method), from
            ``cov_log``; inf for a parameter with a component along a direction the data
            do not identify (Fisher eigenvalue below 1e-10 of the largest).
        cov_log: covariance of log θ, the sandwich A⁺ĝᵀWΣWĝA⁺ of the weighted least
            squares the fit solves: A = ĝᵀWĝ the Fisher information, W = diag 1/(σ² + s²)
            (σ the data error, s the model rate's Monte-Carlo standard error over the
            fit's seeds, as in χ²), Σ = diag σ² + Cov(per-seed rates)/S, the model's
            Monte-Carlo covariance between conditions that share their S seeds (the
            per-seed covariance from the Jacobian ensemble). inf variance, NaN
            covariances along unidentified directions. ``fisher_noise`` is the part of A
            that is the estimated gradients' own noise
            (:func:`~jaxnodule.internal.jacobian_noise`); the message warns where that is
            more than half of a direction's information.
        fisher_eigvals, fisher_eigvecs: the identified (large eigenvalue) and poorly
            identified combinations of log θ.
        predictions, prediction_se: model rates at the fit and their Monte-Carlo errors.
        residuals: (prediction − data)/error.
        chi2: Σ residuals².
        loss_history: χ²/2 per evaluation (LM: of the trial points, kept or not).
        path: (steps, P) evaluated parameters.
        seeds: the ensemble of the reported evaluation.
        wall_s: fit time.
        route: ``"particle"``.
        conditions: condition names.
        method: ``"lm"`` or ``"adam"``.
        converged: a Gauss–Newton step from the reported point would lower χ² by less
            than 1, i.e. it stays inside the 1-σ region of every identified direction.
        message: the convergence verdict and the predicted χ² drop.
        ci95: 95 % intervals, name → (lo, hi) = exp(log θ ± 1.96 s.e.).
        ci95_bootstrap: seed-set bootstrap 95 % percentile intervals, name → (lo, hi)
            (:func:`~jaxnodule.internal.seed_bootstrap`: the fit's seeds resampled with
            replacement and the data redrawn at the fit, linearised at θ̂); (0, inf) for a
            parameter that is not identified; empty with ``n_bootstrap=0``.
        stderr_log_bootstrap: the bootstrap's standard errors of log θ.
        n_bootstrap: bootstrap replicates used (singular replicates dropped).
        seed_rates, seed_grads: (M, S) per-seed rates and (M, S, P) per-seed gradient
            terms at the reported point, for another bootstrap
            (:func:`~jaxnodule.internal.seed_bootstrap`).
        dof: rates minus identified parameter combinations.
        chi2_pvalue: P(χ²_dof ≥ chi2); below 1e-3 the message says the fit is implausible
            (a local minimum, or a model that does not describe the data); NaN for dof 0.
        fisher_noise: (P, P) the part of Σ ĝĝᵀ/(σ² + s²) that is the gradient estimator's
            own noise, E[Σ Cov(ĝ)/(σ² + s²)].
        jacobian: (M, P) ĝ, the Jacobian of the rates in log θ behind the errors: the
            mean gradient over ``jacobian_seeds`` at the reported point.
        jacobian_seeds: its ensemble (``seeds`` first, then the further seeds).
        jacobian_grads: (M, len(jacobian_seeds), P) its per-seed gradient terms (its
            own leave-one-out baseline, so the first ``len(seeds)`` columns differ from
            ``seed_grads`` when the ensemble is larger).
        jacobian_rates: (M, len(jacobian_seeds)) its per-seed rates (their covariance
            across conditions enters ``cov_log``).
        jacobian_at: the parameters where the Jacobian ensemble ran (``values``, or the
            point before the final Gauss–Newton step when ``polished``).
        polished: the final Gauss–Newton step with the ensemble Jacobian was kept (it
            lowered χ² on the fit's seeds).
        stderr_log_fisher, ci95_fisher: the Fisher errors and intervals, which treat the
            model rates' Monte-Carlo errors as independent between conditions.
    """

    names: tuple
    values: dict
    stderr_log: dict
    stderr: dict
    cov_log: np.ndarray
    fisher_eigvals: np.ndarray
    fisher_eigvecs: np.ndarray
    predictions: np.ndarray
    prediction_se: np.ndarray
    residuals: np.ndarray
    chi2: float
    loss_history: list
    path: np.ndarray
    seeds: tuple
    wall_s: float
    route: str
    conditions: tuple
    method: str = "lm"
    converged: bool = False
    message: str = ""
    ci95: dict = {}
    ci95_bootstrap: dict = {}
    stderr_log_bootstrap: dict = {}
    n_bootstrap: int = 0
    seed_rates: np.ndarray | None = None
    seed_grads: np.ndarray | None = None
    dof: int = 0
    chi2_pvalue: float = float("nan")
    fisher_noise: np.ndarray | None = None
    jacobian: np.ndarray | None = None
    jacobian_seeds: tuple = ()
    jacobian_grads: np.ndarray | None = None
    jacobian_rates: np.ndarray | None = None
    jacobian_at: dict = {}
    polished: bool = False
    stderr_log_fisher: dict = {}
    ci95_fisher: dict = {}

    def summary(self) -> str:
        """Human-readable table of the fit."""
        lines = [
            f"particle-route fit ({len(self.seeds)} seeds per condition, "
            f"{len(self.loss_history)} {'Levenberg-Marquardt' if self.method == 'lm' else 'Adam'} "
            f"evaluations, errors from a {len(self.jacobian_seeds) or len(self.seeds)}-seed "
            f"Jacobian, {self.wall_s:.0f} s): chi2 = {self.chi2:.3g}",
            f"  {self.message}",
        ]
        for k in self.names:
            line = (
                f"  {k:>7s} = {self.values[k]:.4g} ± {self.stderr[k]:.2g} "
                f"(log s.e. {self.stderr_log[k]:.2g})"
            )
            if k in self.ci95:
                line += f"  95 % [{self.ci95[k][0]:.4g}, {self.ci95[k][1]:.4g}]"
            if k in self.ci95_fisher:
                lo, hi = self.ci95_fisher[k]
                line += f", Fisher [{lo:.4g}, {hi:.4g}]"
            if k in self.ci95_bootstrap:
                lo, hi = self.ci95_bootstrap[k]
                line += f", seed bootstrap [{lo:.4g}, {hi:.4g}]"
            lines.append(line)
        lines.append("identified combinations of log θ (Fisher eigenvalue: vector):")
        for val, vec in zip(self.fisher_eigvals[::-1], self.fisher_eigvecs.T[::-1], strict=True):
            comb = " + ".join(f"{c:+.2f}·log {k}" for c, k in zip(vec, self.names, strict=True))
            lines.append(f"  {val:10.3g}: {comb}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "route": self.route,
            "names": list(self.names),
            "values": self.values,
            "stderr": {k: _num(v) for k, v in self.stderr.items()},
            "stderr_log": {k: _num(v) for k, v in self.stderr_log.items()},
            "cov_log": [[_num(c) for c in row] for row in self.cov_log.tolist()],
            "fisher_eigvals": self.fisher_eigvals.tolist(),
            "fisher_eigvecs": self.fisher_eigvecs.tolist(),
            "predictions": self.predictions.tolist(),
            "prediction_se": self.prediction_se.tolist(),
            "residuals": self.residuals.tolist(),
            "chi2": self.chi2,
            "loss_history": self.loss_history,
            "seeds": list(self.seeds),
            "method": self.method,
            "converged": self.converged,
            "message": self.message,
            "ci95": {k: [_num(a), _num(b)] for k, (a, b) in self.ci95.items()},
            "stderr_log_fisher": {k: _num(v) for k, v in self.stderr_log_fisher.items()},
            "ci95_fisher": {k: [_num(a), _num(b)] for k, (a, b) in self.ci95_fisher.items()},
            "polished": self.polished,
            "ci95_bootstrap": {k: [_num(a), _num(b)] for k, (a, b) in self.ci95_bootstrap.items()},
            "stderr_log_bootstrap": {k: _num(v) for k, v in self.stderr_log_bootstrap.items()},
            "n_bootstrap": self.n_bootstrap,
            "dof": self.dof,
            "chi2_pvalue": _num(self.chi2_pvalue),
            "seed_rates": None if self.seed_rates is None else self.seed_rates.tolist(),
            "seed_grads": None if self.seed_grads is None else self.seed_grads.tolist(),
            "jacobian": None if self.jacobian is None else self.jacobian.tolist(),
            "jacobian_seeds": list(self.jacobian_seeds),
            "wall_s": self.wall_s,
            "conditions": list(self.conditions),
        }


def _halton(k: int, base: int) -> float:
    """k-th element (k ≥ 1) of the van der Corput sequence in ``base``, in (0, 1)."""
    f, x = 1.0, 0.0
    while k:
        f /= base
        x += f * (k % base)
        k //= base
    return x


def fit_particle(
    data,
    *,
    init: dict | None = None,
    fit=("F_star", "alpha", "C"),
    fixed: dict | None = None,
    setup: PatchSetup = PatchSetup(),
    n_seeds: int = 8,
    seed: int = 0,
    steps: int = 30,
    lr: float = 0.15,
    progress: bool = True,
    resample: bool = False,
    method: str = "lm",
    max_step: float = 1.0,
    n_starts: int = 1,
    start_spread: float = 4.0,
    explore_steps: int = 6,
    executor=None,
    n_bootstrap: int = 2000,
    jacobian_seeds: int | None = None,
    jacobian_seed: int | None = None,
    polish: bool = True,
) -> ParticleFitResult:
    """Fit θ ⊂ {F*, α, C} to measured contraction rates through the particle model.

    Args:
        data: :class:`jaxnodule.RateData` (overrides: any ``Params`` field, ``*_factor``,
            ``t0_h``/``t1_h`` within ``setup.hours``, ``width_um``).
        init: starting values (default the ``Params`` defaults).
        fit: fitted names (subset of F_star, alpha, C).
        fixed: other ``Params`` values.
        setup: the patch scene (size, duration, window, leap τ).
        n_seeds: ensemble size per condition and iteration; iteration t uses seeds
            ``seed + t·n_seeds`` …, the final evaluation 2·n_seeds further seeds.
        seed: first seed.
        steps: Adam iterations.
        lr: Adam learning rate in log space.
        progress: print a line per iteration to stderr.
        resample: ``False`` (default): one seed set for every iteration (common random
            numbers), so χ²/2 is a deterministic function of θ (the sample-average
            objective) and the result is the iterate with the lowest χ²/2 (the
            estimator's error is smooth in θ with fixed seeds, so the iterates can drift
            away from that minimum along weakly identified directions: measured in
            ``docs/fitting.md``). ``True``: fresh seeds every iteration, a 1/t step
            decay after the first quarter and the average of the last third (stochastic
            approximation; Adam only).
        method: ``"lm"`` (default): Levenberg–Marquardt with the estimated Jacobian of
            the rates (isotropic damping in log θ and a trust radius; a trial step is
            kept only if it lowers χ²/2 on the fixed seeds). ``"adam"``: optax Adam with
            learning rate ``lr``.
        max_step: largest LM step in any log θ component (1 = a factor e); the trust
            radius starts there, halves on a rejected step and doubles (up to it) on an
            accepted one.
        n_starts: LM only. 1 (default): one run from ``init``. K > 1: multi-start, a
            short LM run of ``explore_steps`` evaluations from ``init`` and from K − 1
            Halton points of the box ``init · start_spread^[−1, 1]`` in each parameter;
            the run that reached the lowest χ²/2 continues for the remaining ``steps``
            (which count every evaluation).
        start_spread: half-width factor of the multi-start box.
        explore_steps: evaluations of each short multi-start run.
        executor: where each iteration's seeds run: ``None`` (this process) or a
            :class:`jaxnodule.DaskExecutor` (entered here if it is not already; one task
            per seed and condition group). The fit is the same either way.
        n_bootstrap: replicates of the seed-set bootstrap at the reported point
            (``ci95_bootstrap``; no new simulations); 0 switches it off.
        polish: LM only: after the last LM evaluation, one Gauss–Newton step with the
            ensemble Jacobian (``jacobian_seeds``), kept if it lowers χ² on the fit's
            seeds (one more evaluation).
        jacobian_seeds: size of the ensemble whose mean gradient is the Jacobian behind
            the errors (Fisher, bootstrap, convergence test), evaluated at the reported
            point: its seeds plus ``jacobian_seeds − len(seeds)`` further ones (default
            4·n_seeds; ``n_seeds``: the fit's own Jacobian, no extra runs). The
            fit's own 8-seed Jacobian overstates the information along the sloppy
            combination (its noise adds to ĝĝᵀ), and its intervals covered 0.70–0.75;
            measured in docs/fitting.md, "Uncertainties".
        jacobian_seed: first of the further seeds (default: one past the last seed the
            fit used).
    """
    if executor is not None and getattr(executor, "client", True) is None:
        # a DaskExecutor not yet connected: connect for the whole fit, then close
        kwargs = {k: v for k, v in locals().items() if k not in ("data", "executor")}
        with executor:
            return fit_particle(data, executor=executor, **kwargs)
    import jax.numpy as jnp
    import optax

    t0 = time.perf_counter()
    names = (fit,) if isinstance(fit, str) else tuple(fit)
    bad = [k for k in names if k not in FITTABLE]
    if bad or not names:
        raise FitError(f"fit={names!r}: the particle route fits a subset of {FITTABLE}")
    if n_seeds < 2:
        raise FitError(f"n_seeds={n_seeds} must be >= 2 (the estimator's baseline)")
    if steps < 1:
        raise FitError(f"steps={steps} must be >= 1")
    if method not in ("lm", "adam"):
        raise FitError(f"method={method!r}: use 'lm' (Levenberg-Marquardt) or 'adam'")
    if method == "lm" and resample:
        raise FitError(
            "resample=True needs method='adam': Levenberg-Marquardt compares χ² on one "
            "fixed seed set"
        )
    if n_starts < 1 or (n_starts > 1 and method != "lm"):
        raise FitError(f"n_starts={n_starts} must be >= 1 (and > 1 only with method='lm')")
    if n_starts > 1 and not (start_spread > 1 and steps >= 2 * n_starts):
        raise FitError(
            f"multi-start needs start_spread > 1 (got {start_spread}) and steps >= "
            f"2·n_starts = {2 * n_starts} (got {steps})"
        )
    if n_bootstrap < 0:
        raise FitError(f"n_bootstrap={n_bootstrap} must be >= 0 (0: no bootstrap)")
    if not max_step > 0:
        raise FitError(f"max_step={max_step} must be > 0 (log units)")
    n_final = 2 * n_seeds if resample else n_seeds  # seeds of the reported evaluation
    n_jac = 4 * n_seeds if jacobian_seeds is None else int(jacobian_seeds)
    if n_jac < n_final:
        raise FitError(
            f"jacobian_seeds={jacobian_seeds} must be >= {n_final}, the seeds of the "
            f"reported evaluation (n_seeds{' × 2 with resample=True' if resample else ''}); "
            "use n_seeds for the fit's own Jacobian"
        )
    base = Params()._replace(**(fixed or {}))
    start = {k: float((init or {}).get(k, getattr(Params(), k))) for k in names}
    for k, v in start.items():
        if not v > 0:
            raise FitError(f"init {k}={v} must be > 0 (fitted in log space)")
    y = np.asarray(data.rate, float)
    err = np.asarray(data.error, float)

    # Stochastic approximation: fresh seeds every iteration (so that the estimator's
    # noise averages out over iterations instead of drifting the iterate along a poorly
    # identified direction, as measured with one fixed seed set), a step size that decays
    # as 1/t after the first quarter of the steps, and the average of the last third.
    def seeds_at(it):
        k = it if resample else 0
        return tuple(range(seed + k * n_seeds, seed + (k + 1) * n_seeds))

    def evaluate(z, it):
        theta = {k: float(np.exp(z[i])) for i, k in enumerate(names)}
        pred, pred_se, g, r_s, g_s = particle_rates(
            theta,
            data,
            fixed=base,
            setup=setup,
            seeds=seeds_at(it),
            executor=executor,
            per_seed=True,
        )
        # the model rate is itself a Monte-Carlo mean: its error adds to the data's
        eff = np.sqrt(err**2 + pred_se**2)
        r = (pred - y) / eff
        loss = 0.5 * float(np.sum(r**2))
        history.append(loss)
        path.append(np.asarray(z))
        evals.append((pred, pred_se, g, r_s, g_s))
        if progress:
            vals = ", ".join(f"{k}={v:.4g}" for k, v in theta.items())
            label = f"step {it + 1}/{steps}" if it < steps else "final Gauss-Newton step"
            print(f"[particle fit] {label}: chi2/2={loss:.4g}  {vals}", file=sys.stderr)
        return loss, r, g / eff[:, None]

    history, path, evals = [], [], []
    z = np.log(np.asarray([start[k] for k in names]))
    if method == "lm":
        # Levenberg–Marquardt on the sample-average objective (fixed seeds, so a trial
        # point's χ² is comparable with the current one): the Gauss–Newton step moves
        # straight onto the well-identified overall-rate combination and takes damped
        # steps along the sloppy ones, where Adam's per-coordinate step of size lr
        # wandered (measured in docs/fitting.md).
        def lm(state, n_evals, it0):
            """n_evals more LM evaluations from ``state`` = (z, loss, r, jac, λ, radius)
            (the point of ``state`` is already evaluated); returns the new state."""
            z, loss, r, jac, lam, radius = state
            for it in range(it0, it0 + n_evals):
                a = jac.T @ jac
                # Levenberg damping λ·(mean curvature)·I, not Marquardt's λ·diag(JᵀJ): a
                # parameter the rates hardly see has a tiny Jacobian column, and scaling
                # its damping by that column kept its (noise-driven) step at the cap every
                # time; measured: C ran from 0.5 to 52 on one seed set. The ∞-norm step
                # is also bounded by a trust radius that halves on every rejected step.
                damp = lam * max(np.trace(a) / len(names), 1e-300)
                step = -np.linalg.solve(a + damp * np.eye(len(names)), jac.T @ r)
                step *= min(1.0, radius / max(np.abs(step).max(), 1e-300))
                trial = evaluate(z + step, it)
                if trial[0] < loss:
                    z = z + step
                    loss, r, jac = trial
                    lam = max(lam / 3.0, 1e-6)
                    radius = min(max_step, 2.0 * radius)
                else:
                    lam *= 4.0
                    radius *= 0.5
            return z, loss, r, jac, lam, radius

        def started(z, it):
            return (z, *evaluate(z, it), 1e-2, max_step)

        if n_starts > 1:
            # multi-start (as Data2Dynamics / PESTO do for rough, multi-modal fits): a
            # short LM run from the init and from n_starts − 1 Halton points in the box
            # init · spread^[−1, 1] per parameter, then the best one continues
            explore = max(2, min(explore_steps, steps // n_starts))
            ends = []
            for k in range(n_starts):
                h = np.array([_halton(k, b) for b in (2, 3, 5, 7)[: len(names)]])
                zk = z + np.log(start_spread) * (2 * h - 1) if k else z
                ends.append(lm(started(zk, k * explore), explore - 1, k * explore + 1))
            lm(min(ends, key=lambda e: e[1]), steps - n_starts * explore, n_starts * explore)
        else:
            lm(started(z, 0), steps - 1, 1)
        best = int(np.argmin(history))
        z_fit = path[best]
        seeds = seeds_at(0)
        pred, pred_se, g, r_s, g_s = evals[best]
    else:
        t_decay = max(1, steps // 4)
        if resample:
            schedule = lambda t: lr * jnp.minimum(1.0, t_decay / (t + 1.0))  # noqa: E731
        else:
            schedule = lr
        zj = jnp.asarray(z)
        opt = optax.adam(schedule)
        state = opt.init(zj)
        for it in range(steps):
            _, r, jac = evaluate(np.asarray(zj), it)
            updates, state = opt.update(jnp.asarray(r @ jac), state, zj)
            zj = optax.apply_updates(zj, updates)
        path.append(np.asarray(zj))
        if resample:
            z_fit = np.asarray(path)[-max(1, len(path) // 3) :].mean(0)
            # the final evaluation uses a fresh ensemble twice the size
            seeds = tuple(range(seed + steps * n_seeds, seed + (steps + 2) * n_seeds))
            values = {k: float(np.exp(z_fit[i])) for i, k in enumerate(names)}
            pred, pred_se, g, r_s, g_s = particle_rates(
                values,
                data,
                fixed=base,
                setup=setup,
                seeds=seeds,
                executor=executor,
                per_seed=True,
            )
        else:  # the best iterate was evaluated on these seeds already
            best = int(np.argmin(history))
            z_fit, seeds = path[best], seeds_at(0)
            pred, pred_se, g, r_s, g_s = evals[best]
    if method != "lm":
        polish = False

    def evaluate_final(z):
        loss = evaluate(z, steps)[0]
        pred, pred_se, _, r_s, g_s = evals[-1]
        return loss, (pred, pred_se, r_s, g_s)

    fin = finish_fit(
        data,
        names,
        z_fit,
        (pred, pred_se, r_s, g_s),
        seeds,
        fixed=base,
        setup=setup,
        jacobian_seeds=n_jac,
        jacobian_seed=jacobian_seed,
        polish=polish,
        max_step=max_step,
        best_loss=min(history),
        evaluate=evaluate_final,
        executor=executor,
        n_bootstrap=n_bootstrap,
        seed=seed,
    )
    path = np.asarray(path)
    return ParticleFitResult(
        names=names,
        loss_history=history,
        path=np.exp(path),
        seeds=seeds,
        wall_s=time.perf_counter() - t0,
        route="particle",
        conditions=tuple(data.condition),
        method=method,
        **fin,
    )
