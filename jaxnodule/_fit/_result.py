"""Results of the continuum-route fits.

:class:`FitResult` (values, Laplace uncertainties, correlations, the optimiser's record),
the Laplace approximation itself (:func:`_laplace`: covariance of the log-parameters from
the Hessian of chi²/2) and the Hessian's eigen-analysis (:class:`Identifiability`: which
parameter combinations the data identify).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "FitResult",
    "Identifiability",
]


class Identifiability(NamedTuple):
    """Eigen-analysis of the Hessian H of chi²/2 in log-parameters.

    Attributes:
        names: (P,) parameter names.
        hessian: (P, P).
        eigvals: (P,) ascending.
        eigvecs: (P, P), column j is the unit eigenvector of ``eigvals[j]``.
        stderr_log: (P,) ``1/sqrt(eigvals)``: the standard error of the log of the
            combination Π θ_i^{v_ij}; inf for eigenvalues below 1e-10 of the largest
            (not identified).
        combinations: (P,) human-readable combinations, best identified first.
    """

    names: tuple
    hessian: np.ndarray
    eigvals: np.ndarray
    eigvecs: np.ndarray
    stderr_log: np.ndarray
    combinations: tuple


def _describe(names, v) -> str:
    v = np.asarray(v, float)
    j = int(np.argmax(np.abs(v)))
    v = v / v[j]
    parts = [f"{n}^{c:+.2f}" for n, c in zip(names, v, strict=True) if abs(c) >= 0.005]
    return " · ".join(parts)


_EIG_CUT = 1e-10


def _eigen(names, H) -> Identifiability:
    H = 0.5 * (np.asarray(H, float) + np.asarray(H, float).T)
    lam, vec = np.linalg.eigh(H)
    # Eigenvalues below 1e-10 of the largest are rounding: those directions are not
    # identified (same cut as the covariance in _laplace).
    ok = lam > _EIG_CUT * max(float(np.max(np.abs(lam))), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        se = np.where(ok, 1.0 / np.sqrt(np.where(ok, lam, 1.0)), np.inf)
    order = np.argsort(-lam)
    combos = []
    for j in order:
        v = vec[:, j]
        j0 = int(np.argmax(np.abs(v)))
        # The combination normalised to a unit exponent on its dominant parameter has log
        # standard error se / |v_j0|.
        s = se[j] / abs(v[j0]) if np.isfinite(se[j]) else np.inf
        rel = f"±{100 * s:.3g}% (log s.e. {s:.3g})" if np.isfinite(s) else "not identified"
        combos.append(f"{_describe(names, v)}: {rel}, eigenvalue {lam[j]:.4g}")
    return Identifiability(tuple(names), H, lam, vec, se, tuple(combos))


class FitResult(NamedTuple):
    """Result of :func:`fit` / :func:`fit_kymograph`.

    Attributes:
        names: fitted parameter names.
        values: dict name -> best-fit value (fitted and fixed).
        stderr_log: dict name -> standard error of log(value) (≈ relative error),
            Laplace approximation; inf where the data do not identify the parameter.
        stderr: dict name -> value × stderr_log (delta method), same units as the value.
        ci95: dict name -> (low, high), exp(log value ± 1.96 stderr_log).
        cov_log: (P, P) covariance of the log-parameters (inverse Hessian of chi²/2).
        corr: (P, P) correlation matrix.
        hessian: (P, P) Hessian of chi²/2 in log-parameters at the optimum.
        identifiability: :class:`Identifiability` of that Hessian.
        chi2: best-fit chi² (sum of squared normalised residuals).
        dof: degrees of freedom (data − fitted parameters).
        predictions: (M,) model rates at the optimum (µm/h; kymograph fits: (T, X) model).
        residuals: (M,) (data − model)/error.
        loss_history: chi²/2 after each step.
        n_evals: loss (and gradient) evaluations, including line-search trials.
        n_steps: optimiser steps taken.
        wall_s: wall time of the fit (including compilation), s.
        converged: gradient tolerance reached, or Newton decrement < 1e-4.
        newton_decrement: ½ gᵀH⁻¹g at the end: the decrease of chi²/2 still available
            (the optimum is sqrt(2 × this) standard errors away).
        message: why the optimiser stopped.
        route, optimizer: as requested.
        fixed: dict of fixed parameters.
        conditions: condition names.
        ci95_calibrated: dict name -> (low, high) or None: for a continuum fit with
            ``CALIBRATED_BRIDGE`` on the default aggregate (``calibration_applies``), the
            95 % prediction interval that adds the
            cross-validation's scatter of the route against the particle model
            (``CALIBRATION_SPREAD``; :func:`calibrated_intervals`) to the fit's own
            error. ``ci95`` alone is the continuum model's own interval, which the
            cross-validation found far too narrow (it covered 3 of 9 truths).
    """

    names: tuple
    values: dict
    stderr_log: dict
    stderr: dict
    ci95: dict
    cov_log: np.ndarray
    corr: np.ndarray
    hessian: np.ndarray
    identifiability: Identifiability
    chi2: float
    dof: int
    predictions: np.ndarray
    residuals: np.ndarray
    loss_history: list
    n_evals: int
    n_steps: int
    wall_s: float
    converged: bool
    newton_decrement: float
    message: str
    route: str
    optimizer: str
    fixed: dict
    conditions: tuple
    ci95_calibrated: dict | None = None

    def summary(self) -> str:
        """Human-readable table of values, uncertainties, correlations and combinations."""
        lines = [
            f"fit ({self.route}, {self.optimizer}): {self.message}; chi2 = {self.chi2:.4g} "
            f"(dof {self.dof}), {self.n_steps} steps, {self.n_evals} evaluations, "
            f"{self.wall_s:.1f} s; Newton decrement {self.newton_decrement:.1e}"
        ]
        lines.append(
            f"{'parameter':>10s} {'value':>12s} {'± s.e.':>12s} {'rel.':>8s}   95% interval"
        )
        for n in self.names:
            v, s, sl = self.values[n], self.stderr[n], self.stderr_log[n]
            lo, hi = self.ci95[n]
            rel = f"{100 * sl:.3g}%" if math.isfinite(sl) else "inf"
            lines.append(f"{n:>10s} {v:12.5g} {s:12.3g} {rel:>8s}   [{lo:.4g}, {hi:.4g}]")
        for n, v in self.fixed.items():
            lines.append(f"{n:>10s} {v:12.5g} {'(fixed)':>12s}")
        if self.ci95_calibrated:
            lines.append(
                "95% intervals with the route's calibrated model error (use these; "
                "docs/fitting.md, cross-validation):"
            )
            for n, (lo, hi) in self.ci95_calibrated.items():
                lines.append(f"{n:>10s} [{lo:.4g}, {hi:.4g}]")
        if len(self.names) > 1:
            lines.append("correlations (log-parameters):")
            head = " " * 10 + "".join(f"{n:>9s}" for n in self.names)
            lines.append(head)
            for i, n in enumerate(self.names):
                row = "".join(
                    f"{c:9.3f}" if np.isfinite(c) else f"{'nan':>9s}" for c in self.corr[i]
                )
                lines.append(f"{n:>10s}{row}")
        lines.append("identified combinations (Hessian eigenvectors, best first):")
        lines.extend(f"  {c}" for c in self.identifiability.combinations)
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-able dict (inf/NaN as None)."""

        def num(x):
            x = float(x)
            return x if math.isfinite(x) else None

        def mat(a):
            return [[num(v) for v in row] for row in np.asarray(a)]

        return {
            "route": self.route,
            "optimizer": self.optimizer,
            "names": list(self.names),
            "values": {k: num(v) for k, v in self.values.items()},
            "stderr": {k: num(v) for k, v in self.stderr.items()},
            "stderr_log": {k: num(v) for k, v in self.stderr_log.items()},
            "ci95": {k: [num(a), num(b)] for k, (a, b) in self.ci95.items()},
            "ci95_calibrated": (
                {k: [num(a), num(b)] for k, (a, b) in self.ci95_calibrated.items()}
                if self.ci95_calibrated
                else None
            ),
            "fixed": {k: num(v) for k, v in self.fixed.items()},
            "correlation": mat(self.corr),
            "cov_log": mat(self.cov_log),
            "hessian": mat(self.hessian),
            "combinations": list(self.identifiability.combinations),
            "eigenvalues": [num(v) for v in self.identifiability.eigvals],
            "eigenvectors": mat(self.identifiability.eigvecs),
            "chi2": num(self.chi2),
            "dof": int(self.dof),
            "conditions": list(self.conditions),
            "predictions": (
                [num(v) for v in self.predictions]
                if isinstance(self.predictions, np.ndarray) and self.predictions.ndim == 1
                else None
            ),
            "residuals": (
                [num(v) for v in self.residuals]
                if isinstance(self.residuals, np.ndarray) and self.residuals.ndim == 1
                else None
            ),
            "n_evals": int(self.n_evals),
            "n_steps": int(self.n_steps),
            "wall_s": float(self.wall_s),
            "converged": bool(self.converged),
            "newton_decrement": num(self.newton_decrement),
            "message": self.message,
            "loss_history": [num(v) for v in self.loss_history],
        }


def _laplace(names, H):
    """Covariance, standard errors and correlations from the Hessian (pseudo-inverse on the
    identified subspace; inf variance along non-positive/negligible eigenvalues)."""
    ident = _eigen(names, H)
    lam, vec = ident.eigvals, ident.eigvecs
    cut = max(float(np.max(np.abs(lam))), 1e-300) * _EIG_CUT
    good = lam > cut
    inv = np.where(good, 1.0 / np.where(good, lam, 1.0), 0.0)
    cov = (vec * inv) @ vec.T
    # Variance along unidentified directions is infinite: any parameter with a
    # component there has infinite standard error.
    bad_comp = np.abs(vec[:, ~good]).max(axis=1) if np.any(~good) else np.zeros(len(names))
    var = np.where(bad_comp > 1e-6, np.inf, np.diag(cov))
    se = np.sqrt(var)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
    corr = np.where(np.outer(bad_comp > 1e-6, np.ones(len(names))), np.nan, corr)
    corr = np.where(np.outer(np.ones(len(names)), bad_comp > 1e-6), np.nan, corr)
    np.fill_diagonal(corr, 1.0)
    cov = np.where(np.isfinite(corr), cov, np.nan)
    for i in range(len(names)):
        cov[i, i] = var[i]
    return cov, se, corr, ident


def _result(
    names,
    values,
    H,
    *,
    chi2,
    dof,
    pred,
    resid,
    history,
    n_evals,
    n_steps,
    wall,
    converged,
    decrement,
    msg,
    route,
    optimizer,
    fixed,
    conditions,
) -> FitResult:
    cov, se, corr, ident = _laplace(names, H)
    se_d = {n: float(s) for n, s in zip(names, se, strict=True)}
    ci = {}
    for n in names:
        s = se_d[n]
        ci[n] = (
            (values[n] * math.exp(-1.96 * s), values[n] * math.exp(1.96 * s))
            if math.isfinite(s)
            else (0.0, math.inf)
        )
    return FitResult(
        names=tuple(names),
        values=values,
        stderr_log=se_d,
        stderr={n: values[n] * se_d[n] for n in names},
        ci95=ci,
        cov_log=cov,
        corr=corr,
        hessian=np.asarray(H),
        identifiability=ident,
        chi2=chi2,
        dof=dof,
        predictions=pred,
        residuals=resid,
        loss_history=history,
        n_evals=n_evals,
        n_steps=n_steps,
        wall_s=wall,
        converged=converged,
        newton_decrement=float(decrement),
        message=msg,
        route=route,
        optimizer=optimizer,
        fixed=dict(fixed),
        conditions=tuple(conditions),
    )
