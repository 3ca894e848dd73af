"""The continuum forward model of the fit layer: contraction rates of a model aggregate.

Route (a), ``route="continuum"``: the particle parameters are mapped to the 1D
self-tensioned Maxwell fluid of :mod:`continuum` through the bridge of
``docs/continuum.md`` (units d0 = 10 µm, F0, 1/B = 10 min; 1 h = 6 time units):

    Ẽ = k d0,      C̃ = C k d0 / F*,      α̃ = F0 ρ0 / (α d0),      σ*(ρ0) = F* ρ0.

The forward model (:func:`continuum_rate`) starts from a defined aggregate -- a band of
width ``width_um`` and density ρ0 = 1 cell/d0 with tanh edges on an almost empty layer,
tension-free (σ = 0, as the particle model's force-free initial state) -- solves the
continuum model with diffrax and measures the contraction rate of the band (µm/h): minus
the least-squares slope over a time window [t0_h, t1_h] of its width, by default the
particle route's sqrt(12 Var x) (``ContinuumSetup.observable``; "threshold" takes
:func:`jaxnodule.soft_contraction_rate`'s soft-thresholded extent). Everything is
``jax.numpy``, so rates are differentiable with ``jax.grad`` through diffrax
(``RecursiveCheckpointAdjoint``).

Why a saturating stress law: with the paper's σ* = F*ρ an isolated band does not shrink
at a steady speed -- wide bands (W ≫ ℓ = sqrt(αF*/C) d0) form edge peaks that sharpen
towards the grid scale and narrow ones collapse to a point (the aggregation described in
``docs/continuum.md``), so the rate varies in time and with the grid. With
σ* = F*(1 + ρ0/ρ_sat) ρ / (1 + ρ/ρ_sat) (normalised so that σ*(ρ0) = F*ρ0 as in the
bridge; ρ_sat = ρ0 by default) the band's interior is nearly neutral, the edge pile-up
stays bounded and, after the tension build-up, the extent shrinks at a nearly steady
rate. The measurements behind these choices, the identifiability analysis and the
recovery benchmark are in ``docs/fitting.md``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._core import D0_UM, PER_HOUR, Params
from .._errors import FitError
from .._misc import is_concrete, renamed
from ._data import _FACTOR, MODEL_NAMES, SETUP_COLUMNS
from ._setup import _DEFAULT_SETUP, ContinuumSetup

__all__ = [
    "continuum_rate",
    "continuum_rates",
    "simulate_condition",
]


def _defaults() -> dict[str, float]:
    p = Params()
    return {n: float(getattr(p, n)) for n in Params._fields}


def _cond_table(overrides_list, setup: ContinuumSetup):
    """Per-condition arrays for the vectorised continuum model."""
    m = len(overrides_list)
    absm = np.zeros((m, 4), bool)
    absv = np.ones((m, 4))
    fac = np.ones((m, 4))
    width = np.full(m, float(setup.width_um))
    t0 = np.full(m, float(setup.t0_h))
    t1 = np.full(m, float(setup.t1_h))
    allowed = set(MODEL_NAMES) | {n + _FACTOR for n in MODEL_NAMES} | set(SETUP_COLUMNS)
    for i, ov in enumerate(overrides_list):
        for name, v in ov.items():
            if name not in allowed:
                raise FitError(
                    f"condition {i + 1}: override {name!r} does not enter the continuum model "
                    f"(route 'continuum' uses {', '.join(MODEL_NAMES)} through the bridge, their "
                    f"'_factor' versions and {', '.join(SETUP_COLUMNS)}); remove the column or "
                    "use another route."
                )
            if name == "width_um":
                width[i] = v
            elif name == "t0_h":
                t0[i] = v
            elif name == "t1_h":
                t1[i] = v
            elif name.endswith(_FACTOR):
                fac[i, MODEL_NAMES.index(name[: -len(_FACTOR)])] = v
            else:
                j = MODEL_NAMES.index(name)
                absm[i, j] = True
                absv[i, j] = v
        if width[i] > setup.domain_um - 2 * setup.min_margin_um:
            raise FitError(
                f"condition {i + 1}: width_um={float(width[i])!r} does not fit in the model domain "
                f"({setup.domain_um:g} µm with {setup.min_margin_um:g} µm free on each side); "
                "raise ContinuumSetup.domain_um (and n_cells in proportion)."
            )
        if not t1[i] > t0[i]:
            raise FitError(
                f"condition {i + 1}: time window t0_h={float(t0[i])!r}, t1_h={float(t1[i])!r} "
                "is empty; "
                "t1_h must be larger than t0_h."
            )
    return absm, absv, fac, width, t0, t1


def _table_arrays(table):
    return tuple(jnp.asarray(a) for a in table)


def _maxwell(values, setup: ContinuumSetup):
    import continuum

    F_star, alpha, C, k = values[0], values[1], values[2], values[3]
    rho0 = setup.rho_band
    if setup.rho_sat is None:
        law, f_eff = continuum.LinearStress(), F_star
    else:
        law = continuum.SaturatingStress(float(setup.rho_sat))
        f_eff = F_star * (1.0 + rho0 / setup.rho_sat)
    c_e, c_c, c_a, c_s = setup.bridge
    return continuum.MaxwellParams(
        E=c_e * k,  # Ẽ = k d0 (d0 = 1)
        C=c_c * C * k / F_star,  # C̃ = C k d0 / F*
        alpha=c_a * rho0 / alpha,  # α̃ = F0 ρ0 / (α d0) (F0 = 1)
        rho0=rho0,
        F_star=c_s * f_eff,  # σ*'ρ0 = F* ρ0
        stress_law=law,
        k0=setup.k0,
        coefficients=setup.coefficients,
        density_floor=setup.density_floor,
    )


def _solve_one(values, width_um, t1_h, ts_units, setup: ContinuumSetup, adjoint):
    """Solves one condition; returns (Solution, x (N,), L)."""
    import diffrax

    import continuum

    W = width_um / D0_UM
    L = setup.domain_um / D0_UM
    n = setup.n_cells
    x = (jnp.arange(n, dtype=jnp.result_type(float)) + 0.5) * L / n
    w = setup.edge_um / D0_UM
    xl, xr = 0.5 * (L - W), 0.5 * (L + W)
    bump = 0.5 * (jnp.tanh((x - xl) / w) - jnp.tanh((x - xr) / w))
    rb = setup.rho_band
    rho_init = rb * (setup.rho_background + (1.0 - setup.rho_background) * bump)
    params = _maxwell(values, setup)
    t_end = t1_h * PER_HOUR
    kw = {}
    if setup.dt == "auto" and _courant_steps(setup):
        kw = {
            "stepsize_controller": continuum.NonNegative(
                continuum.CourantController(
                    courant=setup.courant, cfl=setup.cfl, dt_max=setup.courant_dt_max
                )
            ),
            "reject_negative": False,  # NonNegative rejects negative densities without NaNs
        }
    elif setup.dt == "auto":
        dx = L / n
        lam = jax.lax.stop_gradient(4.0 * params.E / (params.alpha * dx**2) + params.C)
        n_steps = jnp.ceil(t_end / jnp.minimum(setup.cfl / lam, setup.dt_max))
        kw = {"stepsize_controller": diffrax.ConstantStepSize(), "dt0": t_end / n_steps}
    elif setup.dt is not None:
        kw = {"stepsize_controller": diffrax.ConstantStepSize(), "dt0": float(setup.dt)}
    else:
        # continuum.solve's own PID controller, but rejecting negative densities without
        # NaNs, which would make the gradient NaN at every rejection.
        pid = diffrax.PIDController(
            rtol=setup.rtol, atol=setup.atol, dtmin=1e-10 * t_end, force_dtmin=False
        )
        kw = {
            "stepsize_controller": continuum.NonNegative(
                diffrax.ClipStepSizeController(pid, step_ts=ts_units)
            ),
            "reject_negative": False,
        }
    sol = continuum.solve(
        params,
        rho_init,
        jnp.zeros_like(rho_init),
        t_end=t_end,
        length=L,
        bc="noflux",
        ts=ts_units,
        solver=setup.solver,
        rtol=setup.rtol,
        atol=setup.atol,
        rho_cap=1e3 * rb,
        max_steps=setup.max_steps,
        adjoint=adjoint,
        **kw,
    )
    return sol, x, L


def _courant_steps(setup: ContinuumSetup) -> bool:
    """Whether ``dt="auto"`` steps with :class:`continuum.CourantController`.

    With the substrate spring or density-scaled coefficients the stress-diffusion bound
    of the constant "auto" step is far too strict (the spring screens it), and the limit
    that matters is the Courant number of the near-empty background, which grows as the
    band contracts (docs/fitting.md, "Solver")."""
    return setup.k0 is not None or setup.coefficients == "density"


def _frame_times_units(t0_h, t1_h, setup):
    s = jnp.linspace(0.0, 1.0, setup.n_frames)
    return (t0_h + (t1_h - t0_h) * s) * PER_HOUR


def variance_width(rho, x, background):
    """sqrt(12 Var x) of a density profile above twice its background, length units of x.

    The particle route's width (``patch_width``: sqrt(12 Var x) of the cells) for a
    continuum profile: a uniform band of width W gives W. The background is subtracted so
    that the near-empty domain around the band, whose x² weight is large, does not count.

    Args:
        rho: (..., N) densities on cell centres x (N,).
        x: (N,) positions.
        background: the background density (cells/d0).
    """
    w = jnp.maximum(rho - 2.0 * background, 0.0)
    mass = jnp.sum(w, axis=-1, keepdims=True)
    xm = jnp.sum(w * x, axis=-1, keepdims=True) / mass
    return jnp.sqrt(12.0 * jnp.sum(w * (x - xm) ** 2, axis=-1) / mass[..., 0])


def _rate_one(values, width_um, t0_h, t1_h, setup: ContinuumSetup, adjoint):
    from .._observables import soft_contraction_rate

    ts = _frame_times_units(t0_h, t1_h, setup)
    sol, x, _ = _solve_one(values, width_um, t1_h, ts, setup, adjoint)
    if setup.observable == "variance":
        th = ts / PER_HOUR
        e = variance_width(sol.rho, x, setup.rho_background * setup.rho_band) * D0_UM
        slope = jnp.sum((th - th.mean()) * (e - e.mean())) / jnp.sum((th - th.mean()) ** 2)
        return -slope, sol.report.code
    up = setup.upsample
    xf = jnp.linspace(x[0], x[-1], (setup.n_cells - 1) * up + 1)
    rho = sol.rho
    if up > 1:
        rho = jax.vmap(lambda r: jnp.interp(xf, x, r))(rho)
    rb = setup.rho_band
    rate = soft_contraction_rate(
        rho,
        ts / PER_HOUR,
        xf * D0_UM,
        threshold=setup.threshold * rb,
        sharpness=setup.sharpness / rb,
    )
    return rate, sol.report.code


def _adjoint(kind: str):
    import diffrax

    if kind == "reverse":
        return diffrax.RecursiveCheckpointAdjoint()
    if kind == "forward":
        return diffrax.ForwardMode()
    raise ValueError(kind)


@functools.lru_cache(maxsize=32)
def _rates_fn(setup: ContinuumSetup, kind: str):
    """Jitted (C, 4) values + per-condition setup arrays -> ((C,) rates, (C,) codes)."""
    adj = _adjoint(kind)

    def rates(values, width, t0, t1):
        return jax.lax.map(lambda a: _rate_one(*a, setup, adj), (values, width, t0, t1))

    return jax.jit(rates)


def _values_per_condition(logv4, table):
    absm, absv, fac = table[:3]
    base = jnp.exp(logv4)
    return jnp.where(jnp.asarray(absm), jnp.asarray(absv), jnp.asarray(fac) * base[None, :])


def _resolve_theta(theta: Mapping[str, Any] | None) -> dict[str, Any]:
    d = _defaults()
    out = {n: d[n] for n in MODEL_NAMES}
    if theta is not None:
        for k, v in theta.items():
            if k not in MODEL_NAMES:
                raise FitError(
                    f"theta: {k!r} does not enter the continuum model; use "
                    f"{', '.join(MODEL_NAMES)}."
                )
            out[k] = v
    return out


def continuum_rates(
    theta=None,
    overrides=None,
    setup: ContinuumSetup | None = None,
    *,
    throw: bool = True,
    check: bool | None = None,
):
    """Continuum contraction rates (µm/h) of several conditions at once (vectorised).

    Args:
        theta: dict with any of ``F_star``, ``alpha``, ``C``, ``k`` (particle-model units
            F0, 1/B, d0; missing ones take the ``Params`` defaults). Values may be JAX
            tracers (for ``jax.grad``).
        overrides: sequence of per-condition dicts (see :class:`RateData`); default one
            condition without overrides.
        setup: :class:`ContinuumSetup`.
        throw: raise ``FitError`` if a solve stopped early (concrete values only; the
            code of each condition is a :class:`continuum.RESULTS`).
        check: deprecated name of ``throw``.

    Returns:
        (M,) rates, µm/h.
    """
    throw = renamed("continuum_rates", "check", check, "throw", throw if check is None else None)
    setup = (setup or _DEFAULT_SETUP).validate()
    ovs = [{}] if overrides is None else [dict(o) for o in overrides]
    table = _cond_table(ovs, setup)
    th = _resolve_theta(theta)
    logv = jnp.log(
        jnp.stack([jnp.asarray(th[n], dtype=jnp.result_type(float)) for n in MODEL_NAMES])
    )
    vals = _values_per_condition(logv, table)
    rates, codes = _rates_fn(setup, "reverse")(
        vals, jnp.asarray(table[3]), jnp.asarray(table[4]), jnp.asarray(table[5])
    )
    if throw and is_concrete(codes):
        _check_codes(np.asarray(codes), ovs)
    return rates


def _check_codes(codes: np.ndarray, ovs) -> None:
    bad = np.nonzero(codes != 0)[0]
    if bad.size:
        from continuum import RESULTS

        i = int(bad[0])
        raise FitError(
            f"continuum solve of condition {i + 1} (overrides {ovs[i]}) stopped early: "
            f"{RESULTS(int(codes[i])).message}. The parameters are probably far outside the "
            "model's range (e.g. a huge alpha makes the stress equation very stiff); raise "
            "ContinuumSetup.max_steps, use solver='kvaerno5', or start closer."
        )


def continuum_rate(theta=None, condition_overrides=None, setup: ContinuumSetup | None = None):
    """Contraction rate (µm/h, positive = shrinking) of the continuum model's aggregate.

    ``theta`` maps (F*, α, C) (+ optionally k) to :class:`continuum.MaxwellParams` through
    the bridge (see :class:`ContinuumSetup` and the module docstring); the band is solved
    with diffrax and its width (``setup.observable``) fitted by least squares over the window.
    Differentiable: ``jax.grad(lambda th: continuum_rate(th))`` goes through diffrax
    (``RecursiveCheckpointAdjoint``).

    Args:
        theta: dict with ``F_star``, ``alpha``, ``C`` (and optionally ``k``); missing
            entries take the ``Params`` defaults (F* = 2, α = 0.1, C = 1/6, k = 10).
        condition_overrides: dict of overrides for this condition (``F_star_factor``,
            ``k``, ``width_um``, ``t0_h``, ...; see :class:`RateData`).
        setup: :class:`ContinuumSetup` (default ``ContinuumSetup()``).

    Returns:
        Scalar rate, µm/h.
    """
    ovs = [dict(condition_overrides or {})]
    return continuum_rates(theta, ovs, setup)[0]


def simulate_condition(theta=None, condition_overrides=None, setup=None, *, times_h=None):
    """Runs the forward model of one condition and returns the continuum solution.

    Args:
        theta, condition_overrides, setup: as in :func:`continuum_rate`.
        times_h: save times in hours (default the rate window's frames).

    Returns:
        ``continuum.Solution`` (``rho`` (T, N) in cells/d0, ``x`` in d0, ``ts`` in units of
        1/B); pass it to :func:`jaxnodule.continuum_kymograph` for a Kymograph.
    """
    setup = (setup or _DEFAULT_SETUP).validate()
    table = _cond_table([dict(condition_overrides or {})], setup)
    th = _resolve_theta(theta)
    logv = jnp.log(
        jnp.stack([jnp.asarray(th[n], dtype=jnp.result_type(float)) for n in MODEL_NAMES])
    )
    vals = _values_per_condition(logv, table)[0]
    t0, t1 = float(table[4][0]), float(table[5][0])
    if times_h is None:
        ts = _frame_times_units(t0, t1, setup)
        t_end = t1
    else:
        ts = jnp.asarray(times_h, dtype=jnp.result_type(float)) * PER_HOUR
        t_end = float(np.max(np.asarray(times_h)))
    sol, _, _ = _solve_one(vals, float(table[3][0]), t_end, ts, setup, _adjoint("reverse"))
    return sol
