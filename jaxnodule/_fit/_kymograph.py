"""Kymograph data: the continuum model sampled as ρ(x, t) and fitted to whole kymographs.

:func:`model_kymograph` samples the density of one condition at given times and
positions; :func:`fit_kymograph` fits (F*, α, C) to one or several kymographs by least
squares on the pixels, and :func:`kymograph_identifiability` is the Fisher information
of such data.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._core import D0_UM, PER_HOUR
from .._errors import FitError
from ._data import DEFAULT_FIT, MODEL_NAMES, rate_data
from ._model import (
    _DEFAULT_SETUP,
    ContinuumSetup,
    _adjoint,
    _cond_table,
    _defaults,
    _resolve_theta,
    _solve_one,
    _table_arrays,
    _values_per_condition,
)
from ._optimise import (
    _analysis_point,
    _Counter,
    _newton_check,
    _optimizer_steps,
    _run_optimizer,
    _setup_names,
)
from ._result import FitResult, Identifiability, _eigen, _result

__all__ = [
    "model_kymograph",
    "fit_kymograph",
    "kymograph_identifiability",
]


def _kymo_raw(values, width, times_h, xs_um, setup, kind):
    ts = times_h * PER_HOUR
    sol, x, L = _solve_one(values, width, jnp.max(times_h), ts, setup, _adjoint(kind))
    xs = xs_um / D0_UM + 0.5 * L
    return jax.vmap(lambda r: jnp.interp(xs, x, r))(sol.rho)


@functools.lru_cache(maxsize=16)
def _kymo_fns(setup: ContinuumSetup, idx: tuple):
    sl = np.asarray(idx)

    def model(z, u_fixed, tab, times, xs, kind):
        u = u_fixed.at[sl].set(z)
        vals = _values_per_condition(u, tab)[0]
        return _kymo_raw(vals, tab[3][0], times, xs, setup, kind)

    def loss(z, u_fixed, tab, times, xs, target, sig, kind):
        m = model(z, u_fixed, tab, times, xs, kind)
        return 0.5 * jnp.sum((m - target) ** 2) / sig**2, m

    vg = jax.jit(jax.value_and_grad(lambda z, *a: loss(z, *a, "reverse"), has_aux=True))
    hess = jax.jit(jax.jacfwd(jax.jacfwd(lambda z, *a: loss(z, *a, "forward")[0])))
    return vg, hess


@functools.lru_cache(maxsize=16)
def _kymo_model_fn(setup: ContinuumSetup):
    def model(u, tab, times, xs):
        vals = _values_per_condition(u, tab)[0]
        return _kymo_raw(vals, tab[3][0], times, xs, setup, "reverse")

    return jax.jit(model)


def model_kymograph(theta=None, condition_overrides=None, setup=None, *, times_h, x_um):
    """Continuum density ρ(x, t) (cells/d0) of one condition sampled at ``times_h`` (hours
    after the aggregate formed) and ``x_um`` (µm from the aggregate's centre), by linear
    interpolation in x; differentiable in ``theta``. Returns a (T, X) array."""
    setup = (setup or _DEFAULT_SETUP).validate()
    tab = _table_arrays(_cond_table([dict(condition_overrides or {})], setup))
    th = _resolve_theta(theta)
    u = jnp.log(jnp.stack([jnp.asarray(th[n], dtype=float) for n in MODEL_NAMES]))
    return _kymo_model_fn(setup)(
        u, tab, jnp.asarray(times_h, dtype=float), jnp.asarray(x_um, dtype=float)
    )


def _kymo_arrays(kymo, center_um, k):
    where = f"kymograph {k + 1}"
    data = np.asarray(kymo.data, dtype=float)
    t_h = np.asarray(kymo.t_h, dtype=float)
    x_um = np.asarray(kymo.x_um, dtype=float)
    if data.ndim != 2 or data.shape != (t_h.size, x_um.size) or t_h.size < 2:
        raise FitError(
            f"{where}: data must be (T, X) = ({t_h.size}, {x_um.size}) with T >= 2, got "
            f"{data.shape}."
        )
    if not np.all(np.isfinite(data)):
        raise FitError(f"{where}: data contain NaN/inf; replace them before fitting.")
    if np.any(np.diff(t_h) <= 0):
        raise FitError(f"{where}: t_h must be strictly increasing (row 0 = first frame).")
    if center_um is None:
        w0 = np.clip(data[0], 0, None)
        center_um = float(np.sum(w0 * x_um) / np.sum(w0)) if np.sum(w0) > 0 else float(x_um.mean())
    return data, t_h - t_h[0], x_um - float(center_um)


def _per_kymo(value, n, name):
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise FitError(f"{name}: {len(value)} entries for {n} kymographs.")
        return list(value)
    return [value] * n


def fit_kymograph(
    kymo,
    *,
    init: Mapping[str, float] | None = None,
    fit: Sequence[str] | str = DEFAULT_FIT,
    fixed: Mapping[str, float] | None = None,
    setup: ContinuumSetup | None = None,
    condition_overrides=None,
    noise: float | None = None,
    center_um=None,
    optimizer: str = "lbfgs",
    steps: int | None = None,
    lr: float | None = None,
    gtol: float = 1e-3,
    progress: bool = True,
) -> FitResult:
    """Fits (F*, α, C) to whole kymographs ρ(x, t) by least squares on the continuum model.

    Each model band (width from ``setup`` or the condition's ``width_um``) forms at its
    kymograph's first row; its density is compared with ``kymo.data`` at
    ``kymo.t_h − t_h[0]`` and ``kymo.x_um − center_um`` (default: the density-weighted
    centre of the first row). Loss ½ Σ_kymographs Σ_pixels (ρ_model − data)² / noise².
    ``noise`` (data units, common to all kymographs) defaults to the residual standard
    deviation at the optimum, sqrt(SSR/(n − p)), which then scales the reported chi²,
    Hessian and uncertainties. Data must be in the model's units (cells per d0, as
    :func:`jaxnodule.continuum_kymograph` gives); for microscope images fit rates
    (:func:`rates_from_images`) instead.

    Args:
        kymo: a :class:`jaxnodule.Kymograph` or a sequence of them (e.g. control and an
            inhibitor).
        condition_overrides: one dict, or one per kymograph (e.g. ``{"F_star_factor":
            0.25}`` for the inhibitor's kymograph).
        center_um: aggregate centre (µm in ``x_um``), one value or one per kymograph.
        init, fit, fixed, setup, optimizer, steps, lr, gtol, progress: as in :func:`fit`.

    Returns:
        :class:`FitResult`; ``predictions`` is the (T, X) model kymograph at the optimum
        (a list of them for several kymographs).
    """
    t_start = time.perf_counter()
    setup = (setup or _DEFAULT_SETUP).validate()
    _, names, fixed_d, init_d = _setup_names("continuum", None, fit, fixed, init)
    steps = _optimizer_steps(optimizer, steps)
    kymos = list(kymo) if isinstance(kymo, (list, tuple)) and not hasattr(kymo, "data") else [kymo]
    if not kymos:
        raise FitError("no kymographs given.")
    ovs = _per_kymo(condition_overrides, len(kymos), "condition_overrides")
    centers = _per_kymo(center_um, len(kymos), "center_um")
    sig = 1.0 if noise is None else float(noise)
    if not (math.isfinite(sig) and sig > 0):
        raise FitError(f"noise={noise!r} must be a finite number > 0 (data units).")
    d = _defaults()
    fixed_full = {n: fixed_d.get(n, d[n]) for n in MODEL_NAMES if n not in names}
    start = {**fixed_full, **{n: init_d.get(n, d[n]) for n in names}}
    idx = tuple(MODEL_NAMES.index(n) for n in names)
    u_fixed = jnp.log(jnp.asarray([start[n] for n in MODEL_NAMES], dtype=float))
    vg, hess = _kymo_fns(setup, idx)
    terms, datas = [], []
    for k, (ky, ov, c) in enumerate(zip(kymos, ovs, centers, strict=True)):
        if ov is not None:
            rate_data(["kymograph"], [0.0], [1.0], [ov])  # validates the override names
        data, times, xs = _kymo_arrays(ky, c, k)
        tab = _table_arrays(_cond_table([dict(ov or {})], setup))
        args = (u_fixed, tab, jnp.asarray(times), jnp.asarray(xs), jnp.asarray(data))
        terms.append((vg, (*args, jnp.asarray(sig))))
        datas.append(data)
    host = _Counter(None, terms=terms)
    z0 = np.log(np.asarray([start[n] for n in names], dtype=float))
    z, history, n_steps, msg, converged = _run_optimizer(
        host,
        z0,
        optimizer=optimizer,
        steps=steps,
        lr=lr,
        gtol=gtol,
        progress=progress,
        names=names,
        label="jaxnodule fit_kymograph",
    )
    zj = jnp.asarray(z)
    H = sum(np.asarray(hess(zj, *args)) for _, args in terms)
    host(z)
    preds = [np.asarray(a) for a in (host.aux if len(terms) > 1 else [host.aux])]
    g = host.grad
    ssr = float(sum(np.sum((p - dd) ** 2) for p, dd in zip(preds, datas, strict=True)))
    n = int(sum(dd.size for dd in datas))
    if noise is None:
        s2 = max(ssr / max(n - len(names), 1), np.finfo(float).tiny)
        H = H * sig**2 / s2
        g = g * sig**2 / s2
        history = [h * sig**2 / s2 for h in history]
        sig_eff = math.sqrt(s2)
    else:
        sig_eff = sig
    decrement, converged, msg = _newton_check(H, g, converged, msg)
    values = {nm: math.exp(float(v)) for nm, v in zip(names, z, strict=True)}
    values.update(fixed_full)
    resid = [(dd - p) / sig_eff for p, dd in zip(preds, datas, strict=True)]
    return _result(
        names,
        values,
        H,
        chi2=ssr / sig_eff**2,
        dof=n - len(names),
        pred=preds[0] if len(preds) == 1 else preds,
        resid=resid[0] if len(resid) == 1 else resid,
        history=history,
        n_evals=host.n,
        n_steps=n_steps,
        wall=time.perf_counter() - t_start,
        converged=converged,
        decrement=decrement,
        msg=msg,
        route="continuum-kymograph",
        optimizer=optimizer,
        fixed=fixed_full,
        conditions=tuple(str(getattr(k, "line", "") or "kymograph") for k in kymos),
    )


def kymograph_identifiability(
    times_h,
    x_um,
    values: Mapping[str, float] | None = None,
    *,
    noise: float,
    fit: Sequence[str] | str = DEFAULT_FIT,
    setup: ContinuumSetup | None = None,
    condition_overrides=None,
) -> Identifiability:
    """Eigen-analysis of the Fisher information of kymograph data at ``values``: pixel
    noise ``noise`` (cells/d0), frames at ``times_h`` (hours after formation), pixels at
    ``x_um`` (µm from the centre). ``condition_overrides``: one dict, or a list of dicts
    for several kymographs (their informations add)."""
    setup, names, idx, u, z = _analysis_point(values, fit, setup)
    vg, hess = _kymo_fns(setup, idx)
    times = jnp.asarray(times_h, dtype=float)
    xs = jnp.asarray(x_um, dtype=float)
    sig = jnp.asarray(float(noise))
    ovs = (
        condition_overrides
        if isinstance(condition_overrides, (list, tuple))
        else [condition_overrides]
    )
    H = np.zeros((len(names), len(names)))
    for ov in ovs:
        tab = _table_arrays(_cond_table([dict(ov or {})], setup))
        (_, target), _ = vg(z, u, tab, times, xs, jnp.zeros((times.size, xs.size)), sig)
        H = H + np.asarray(hess(z, u, tab, times, xs, target, sig))
    return _eigen(names, H)
