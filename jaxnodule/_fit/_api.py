"""Fitting particle-model parameters (F*, α, C) to measured contraction rates.

:func:`fit` is the entry point of the fit layer: it dispatches to the continuum route
(the forward model of :mod:`._model`), a user ``model`` or the particle route
(:func:`~._particle_fit.fit_particle`); :func:`identifiability` analyses rate data on
the continuum route before fitting. Both use the compiled chi²/2 of rate data and its
Hessian (:func:`_continuum_fns`).

Fitting (:func:`fit`) minimises the negative log-likelihood chi²/2 (independent Gaussian
errors, no ridge or prior) in log-parameters with optax (L-BFGS with a zoom line search,
or Adam); uncertainties come from the Laplace approximation (inverse Hessian of chi²/2 in
log-parameters, exact second derivatives through diffrax), and the Hessian's
eigenvectors name the parameter combinations the data identify.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitError
from ._calibration import calibrated_intervals
from ._data import DEFAULT_FIT, MODEL_NAMES, RateData
from ._model import (
    _DEFAULT_SETUP,
    ContinuumSetup,
    _adjoint,
    _check_codes,
    _cond_table,
    _defaults,
    _rate_one,
    _table_arrays,
    _values_per_condition,
)
from ._optimise import (
    _analysis_point,
    _Counter,
    _hessian_generic,
    _newton_check,
    _optimizer_steps,
    _run_optimizer,
    _setup_names,
)
from ._particle_fit import fit_particle
from ._particle_grad import PatchSetup
from ._result import FitResult, Identifiability, _eigen, _result
from ._setup import CALIBRATION_POINTS, CALIBRATION_SPREAD, calibration_applies

__all__ = [
    "fit",
    "identifiability",
]


def _rates_raw(vals, width, t0, t1, setup, kind):
    # lax.map (a scan), not vmap: each condition integrates only to its own t1 (under
    # vmap every condition would take as many steps as the longest window).
    adj = _adjoint(kind)
    return jax.lax.map(lambda a: _rate_one(*a, setup, adj), (vals, width, t0, t1))


@functools.lru_cache(maxsize=16)
def _continuum_fns(setup: ContinuumSetup, idx: tuple):
    """Compiled pieces of the rate loss for a setup and fitted-parameter slots ``idx``
    (data enter as arguments, so fits of other data of the same size reuse the code)."""
    sl = np.asarray(idx)

    def rates(z, u_fixed, tab, kind):
        u = u_fixed.at[sl].set(z)
        return _rates_raw(_values_per_condition(u, tab), tab[3], tab[4], tab[5], setup, kind)

    def loss(z, u_fixed, tab, y, err, kind):
        r, codes = rates(z, u_fixed, tab, kind)
        return 0.5 * jnp.sum(((r - y) / err) ** 2), (r, codes)

    vg = jax.jit(jax.value_and_grad(lambda z, *a: loss(z, *a, "reverse"), has_aux=True))
    hess = jax.jit(jax.jacfwd(jax.jacfwd(lambda z, *a: loss(z, *a, "forward")[0])))
    return vg, hess


def fit(
    data: RateData,
    *,
    route: str = "continuum",
    model: Callable | None = None,
    init: Mapping[str, float] | None = None,
    fit: Sequence[str] | str = DEFAULT_FIT,
    fixed: Mapping[str, float] | None = None,
    setup: ContinuumSetup | None = None,
    optimizer: str = "lbfgs",
    steps: int | None = None,
    lr: float | None = None,
    gtol: float = 1e-3,
    progress: bool = True,
    seed: int = 0,
    n_starts: int = 1,
    executor=None,
) -> FitResult:
    """Fits particle-model parameters to measured contraction rates by gradient descent.

    Minimises chi²/2 = ½ Σ_i ((model_i − rate_i)/error_i)² (no ridge, no prior) over the
    log of the fitted parameters with optax, then takes the Laplace approximation: the
    covariance of the log-parameters is the inverse Hessian of chi²/2 at the optimum
    (exact second derivatives, forward-over-forward through diffrax), and the Hessian's
    eigenvectors are the parameter combinations the data identify (see
    :class:`Identifiability`).

    Args:
        data: :class:`RateData` (e.g. from :func:`read_rates_csv` or
            :func:`rates_from_images`).
        route: ``"continuum"`` (the 1D Maxwell fluid through the bridge) or
            ``"particle"`` (the particle model on a contracting patch, with the pathwise +
            score-function gradient estimator; returns a
            :class:`~jaxnodule.ParticleFitResult`, see
            :func:`~jaxnodule.internal.fit_particle`; ``setup`` is then a
            :class:`~jaxnodule.PatchSetup`, ``seed`` the first seed of the
            ensemble, and the optimiser Adam).
        model: optional ``callable(theta_dict, overrides) -> rate`` (µm/h), differentiable
            with JAX; replaces the route's model. ``theta_dict`` maps the fitted and fixed
            names to JAX scalars, ``overrides`` is the condition's dict.
        init: starting values of fitted parameters (default the ``Params`` defaults:
            F* = 2, α = 0.1, C = 1/6).
        fit: names of the fitted parameters (continuum: any of F_star, alpha, C, k).
        fixed: values of parameters that are not fitted (default ``Params`` defaults).
        setup: :class:`ContinuumSetup` of the continuum route.
        optimizer: ``"lbfgs"`` (optax L-BFGS with zoom line search; default) or ``"adam"``.
            The particle route, whose gradient is a Monte-Carlo estimate, runs
            Levenberg–Marquardt for ``"lbfgs"`` or ``"lm"`` and Adam for ``"adam"``.
        steps: iteration limit (default 100 for L-BFGS, 500 for Adam).
        lr: learning rate (L-BFGS: None = line search only; Adam: default 0.05 in log space).
        gtol: stop when max |∂(chi²/2)/∂ log θ| < gtol.
        progress: print progress to stderr every 5 steps.
        seed: unused by the deterministic continuum route (kept so a stochastic model can
            take it).
        n_starts: particle route only: Levenberg–Marquardt multi-start (see
            :func:`~jaxnodule.internal.fit_particle`).
        executor: particle route only: where each iteration's seeds run, ``None`` (this
            process) or a :class:`~jaxnodule.DaskExecutor` (docs/distributed.md).

    Returns:
        :class:`FitResult`.

    Raises:
        FitError: bad data or options, an override that does not enter the model, or a
            forward solve that fails.
    """
    t_start = time.perf_counter()
    if not isinstance(data, RateData):
        raise FitError(
            f"data must be RateData (read_rates_csv / rate_data), got {type(data).__name__}."
        )
    if route == "particle" and model is None:
        if setup is not None and not isinstance(setup, PatchSetup):
            raise FitError(
                f"route='particle' takes setup=PatchSetup(...), got {type(setup).__name__}"
            )
        if optimizer not in ("lbfgs", "lm", "adam"):
            raise FitError(f"optimizer={optimizer!r} is unknown; use 'lm' or 'adam'.")
        return fit_particle(
            data,
            init=dict(init) if init else None,
            fit=fit,
            fixed=dict(fixed) if fixed else None,
            setup=setup or PatchSetup(),
            seed=seed,
            steps=30 if steps is None else int(steps),
            lr=0.15 if lr is None else float(lr),
            progress=progress,
            method="adam" if optimizer == "adam" else "lm",
            n_starts=n_starts,
            executor=executor,
        )
    if executor is not None:
        raise FitError("executor= is a particle-route option (the continuum route is one process)")
    if n_starts != 1:
        raise FitError(f"n_starts={n_starts}: multi-start is a particle-route option")
    del seed
    route, names, fixed_d, init_d = _setup_names(route, model, fit, fixed, init)
    steps = _optimizer_steps(optimizer, steps)
    if steps < 1:
        raise FitError(f"steps={steps!r} must be >= 1.")
    defaults = _defaults()
    start = {n: init_d.get(n, defaults.get(n, 1.0)) for n in names}
    z0 = np.log(np.asarray([start[n] for n in names], dtype=float))
    y = jnp.asarray(data.rate, dtype=float)
    err = jnp.asarray(data.error, dtype=float)

    if route == "continuum":
        setup = (setup or _DEFAULT_SETUP).validate()
        fixed_full = {n: fixed_d.get(n, defaults[n]) for n in MODEL_NAMES if n not in names}
        full = {**fixed_full, **start}
        idx = tuple(MODEL_NAMES.index(n) for n in names)
        vg, hess = _continuum_fns(setup, idx)
        tab = _table_arrays(_cond_table(data.overrides, setup))
        u_fixed = jnp.log(jnp.asarray([full[n] for n in MODEL_NAMES], dtype=float))
        args = (u_fixed, tab, y, err)
        host = _Counter(vg, *args)
        host(z0)
        _check_codes(np.asarray(host.aux[1]), data.overrides)

        def hessian(z):
            return np.asarray(hess(jnp.asarray(z), *args))

        def predict(z):
            host(z)
            _check_codes(np.asarray(host.aux[1]), data.overrides)
            return np.asarray(host.aux[0])

    else:
        fixed_full = dict(fixed_d)
        ovs = [dict(o) for o in data.overrides]

        def rates_of(z):
            th = {n: jnp.exp(z[i]) for i, n in enumerate(names)}
            th.update({n: jnp.asarray(v) for n, v in fixed_full.items()})
            return jnp.stack([jnp.asarray(model(th, ov)).reshape(()) for ov in ovs])

        def loss(z):
            r = rates_of(z)
            return 0.5 * jnp.sum(((r - y) / err) ** 2), r

        host = _Counter(jax.value_and_grad(loss, has_aux=True))

        def hessian(z):
            return _hessian_generic(lambda q: loss(q)[0], jnp.asarray(z))

        def predict(z):
            host(z)
            return np.asarray(host.aux)

    z, history, n_steps, msg, converged = _run_optimizer(
        host,
        z0,
        optimizer=optimizer,
        steps=steps,
        lr=lr,
        gtol=gtol,
        progress=progress,
        names=names,
        label="jaxnodule fit",
    )
    pred = predict(z)
    H = hessian(z)
    decrement, converged, msg = _newton_check(H, host.grad, converged, msg)
    resid = (np.asarray(data.rate) - pred) / np.asarray(data.error)
    values = {n: math.exp(float(v)) for n, v in zip(names, z, strict=True)}
    values.update(fixed_full)
    res = _result(
        names,
        values,
        H,
        chi2=float(np.sum(resid**2)),
        dof=data.n - len(names),
        pred=pred,
        resid=resid,
        history=history,
        n_evals=host.n,
        n_steps=n_steps,
        wall=time.perf_counter() - t_start,
        converged=converged,
        decrement=decrement,
        msg=msg,
        route=route,
        optimizer=optimizer,
        fixed=fixed_full,
        conditions=tuple(data.condition),
    )
    if route == "continuum" and calibration_applies(setup):
        # The calibration's scatter is the model error of this route against the
        # particle model; the Laplace interval alone covered 3 of 9 truths.
        res = res._replace(
            ci95_calibrated=calibrated_intervals(
                res.values, res.stderr_log, CALIBRATION_SPREAD, CALIBRATION_POINTS
            )
        )
    return res


def identifiability(
    data: RateData,
    values: Mapping[str, float] | None = None,
    *,
    fit: Sequence[str] | str = DEFAULT_FIT,
    setup: ContinuumSetup | None = None,
) -> Identifiability:
    """Eigen-analysis of the Hessian of chi²/2 (continuum route) at ``values``.

    With noise-free data generated at ``values`` this is the Fisher information
    JᵀΣ⁻¹J in log-parameters: eigenvectors with large eigenvalues are the combinations
    Π θ_i^{v_i} that the conditions of ``data`` pin down, small ones the sloppy
    directions. Use it to design experiments before fitting.
    """
    setup, names, idx, u, z = _analysis_point(values, fit, setup)
    _, hess = _continuum_fns(setup, idx)
    tab = _table_arrays(_cond_table(data.overrides, setup))
    H = np.asarray(hess(z, u, tab, jnp.asarray(data.rate), jnp.asarray(data.error)))
    return _eigen(names, H)
