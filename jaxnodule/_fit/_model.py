"""The continuum forward model of the fit layer: contraction rates of a model aggregate.

Route (a), ``route="continuum"``: the particle parameters are mapped to the 1D
self-tensioned Maxwell fluid of :mod:`continuum` through the bridge of
``docs/continuum.md`` (units d0 = 10 µm, F0, 1/B = 10 min; 1 h = 6 time units):

    Ẽ = k d0,      C̃ = C k d0 / F*,      α̃ = F0 ρ0 / (α d0),      σ*(ρ0) = F* ρ0.

The forward model (:func:`continuum_rate`) starts from a defined aggregate -- a band of
width ``width_um`` and density ρ0 = 1 cell/d0 with smooth (tanh) edges on an almost empty
layer, tension-free (σ = 0, as the particle model's force-free initial state) -- solves
the continuum model with diffrax and measures the contraction rate of the band (µm/h)
with :func:`jaxnodule.soft_contraction_rate`: minus the least-squares slope of the
soft-thresholded extent (threshold ρ0/2) over a time window [t0_h, t1_h]. Everything is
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
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import D0_UM, PER_HOUR, Params
from .._errors import FitError
from .._misc import is_concrete, renamed
from ._data import _FACTOR, DEFAULT_AGGREGATE, MODEL_NAMES, SETUP_COLUMNS

__all__ = [
    "MEASURED_BRIDGE",
    "MATCHED_SETUP",
    "CALIBRATED_BRIDGE",
    "ContinuumSetup",
    "continuum_rate",
    "continuum_rates",
    "simulate_condition",
]


class ContinuumSetup(NamedTuple):
    """Static configuration of the continuum forward model (hashable: one compile each).

    Geometry and initial state: a band of width ``width_um`` (µm, default the shared
    :data:`DEFAULT_AGGREGATE`'s 60 µm, as the particle route's patch; per-condition
    override ``width_um``) with density ``rho_band`` cells/d0 and tanh edges of half-width
    ``edge_um`` on a background ``rho_background`` × rho_band, centred in a no-flux domain
    of length ``domain_um`` on ``n_cells`` cells (the same grid for every condition, so
    conditions differ only physically; a band must leave ``min_margin_um`` free on each
    side); stress σ = 0 (tension-free links, as in the particle model's initial state).

    Model: bridge Ẽ = k d0, C̃ = C k d0/F*, α̃ = F0 ρ0/(α d0) with ρ0 = ``rho_band``
    (F0 = 1, d0 = 1 in model units); stress law σ* = F*(1 + ρ0/ρ_sat) ρ/(1 + ρ/ρ_sat)
    (``rho_sat`` in cells/d0; ``None``: the paper's σ* = F*ρ, which collapses bands
    instead of shrinking them steadily).

    Observable: :func:`jaxnodule.soft_contraction_rate` of the kymograph ρ(x, t) at
    ``n_frames`` equispaced times in [``t0_h``, ``t1_h``] (hours, default the shared
    0.5–2 h; overrides ``t0_h``, ``t1_h``), linearly interpolated ``upsample``-fold along
    x, soft threshold ``threshold`` × rho_band with sharpness ``sharpness`` / rho_band.
    ``observable="variance"`` measures the width as the particle route does instead,
    sqrt(12 Var x) of the density above twice its background (:func:`variance_width`),
    with the same least-squares slope: the two observables differ by up to 33 % on one
    band (docs/fitting.md, "Cross-validation of the routes"), so routes are compared on
    one.

    Bridge: ``bridge`` = (c_E, c_C, c_α, c_σ) multiplies the single-chain estimates of
    Ẽ, C̃, α̃ and σ*'ρ0 (default 1: the assumed bridge). :data:`MEASURED_BRIDGE` holds the
    ratios measured on the remodelled particle layer (docs/bridge.md). Because the four
    coefficients are a one-to-one function of (F*, α, C, k), factors on σ*, α̃ and C̃ at
    fixed Ẽ are the same model as fitted values scaled by constants: a fit with factors
    c returns F*/c_σ, α c_α and C c_E/(c_C c_σ) of the fit without them.

    Substrate: ``k0`` (F0/d0 per cell, e.g. the particle model's ``Params.k0`` = 5) puts
    the substrate spring in series with the drag (``continuum.MaxwellParams.k0``); ``None``
    (default) is the paper's quasi-static drag. The spring screens the stress over
    (Ẽ/(k0ρ0))^(1/2) = 1.4 d0 and relaxes at α k0 = 0.5 per unit at the defaults, scales a
    60 µm aggregate over its first 2 h does not average out (docs/fitting.md,
    "Cross-validation of the routes").

    Coefficients: ``coefficients="density"`` scales Ẽ and α̃ with the local density
    (``continuum.MaxwellParams.coefficients``; floor ``density_floor`` × rho_band, kept
    apart from ``rho_background`` so that the resting background is not at the floor's
    kink), so that the
    band's empty surroundings carry neither stiffness nor drag, as the particle model's
    cell-free substrate does. ``"uniform"`` (the paper's constants) gives the background
    the band's modulus and drag, and the band then drags and stretches a phantom medium.
    ``density_floor`` (× rho_band) bounds the coefficients from below: at 1e-3 the
    background that a fast band sweeps empties to ~1e-7 and the explicit solve blows up
    (5 of the 9 cross-validation truths); 1e-2 runs all of them and moves the default
    band's rates by −0.8 % (0–0.5 h) and −0.4 % (0.5–2 h) against 1e-3.
    Scaled coefficients raise the stiffest rate of a sharp edge by at most 2
    (ρ_cell/ρ_face ≤ 2), inside tsit5's stability margin at ``cfl`` = 1.

    Solver: ``solver`` "tsit5" (default) with ``dt="auto"``: constant steps at
    ``cfl`` / λ_max, λ_max = 4Ẽ/(α̃ dx²) + C̃ the fastest (stress-diffusion) rate of the
    grid (tsit5 is stable up to λ dt ≈ 3.4; at cfl = 1 the rate's step-count jitter is
    ~3e-8 relative, the level of the minmod limiter's own non-smoothness),
    capped at ``dt_max`` time units and rounded so that an integer number of steps ends
    at t1. The step count is piecewise constant in the parameters: between its changes
    (jumps of ~3e-8 relative in the rate) the rate is smooth and the adjoint gradient is
    its exact derivative (with a fixed float ``dt`` central differences agree to ~1e-5).
    ``dt=None``: adaptive PID steps with
    ``rtol``/``atol`` (needed for "kvaerno5", whose chord iterations fail at constant
    steps); then diffrax stops gradients through the step sizes, so gradients differ
    from finite differences by ~0.2-1 % and the loss carries ~1e-5 step-selection noise,
    which stalls line searches (measured in docs/fitting.md). A float ``dt``: that
    constant step (time units).
    """

    n_cells: int = 128
    width_um: float = DEFAULT_AGGREGATE.width_um
    domain_um: float = 200.0
    min_margin_um: float = 20.0
    edge_um: float = 10.0
    rho_band: float = 1.0
    rho_background: float = 1e-3
    rho_sat: float | None = 1.0
    t0_h: float = DEFAULT_AGGREGATE.t0_h
    t1_h: float = DEFAULT_AGGREGATE.t1_h
    n_frames: int = 25
    threshold: float = 0.5
    sharpness: float = 8.0
    upsample: int = 4
    observable: str = "threshold"
    solver: str = "tsit5"
    dt: float | str | None = "auto"
    cfl: float = 1.0
    dt_max: float = 0.25
    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 200_000
    bridge: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    k0: float | None = None
    coefficients: str = "uniform"
    density_floor: float = 1e-2

    def validate(self) -> ContinuumSetup:
        """Checks the values; returns self."""
        checks = [
            ("n_cells", self.n_cells >= 16, ">= 16"),
            ("width_um", self.width_um > 0, "> 0"),
            ("domain_um", self.domain_um > 0, "> 0"),
            ("min_margin_um", self.min_margin_um >= 0, ">= 0"),
            (
                "width_um",
                self.width_um <= self.domain_um - 2 * self.min_margin_um,
                "<= domain_um - 2 min_margin_um",
            ),
            ("edge_um", self.edge_um > 0, "> 0"),
            ("rho_band", self.rho_band > 0, "> 0"),
            ("rho_background", 0 <= self.rho_background < 1, "in [0, 1)"),
            ("rho_sat", self.rho_sat is None or self.rho_sat > 0, "None or > 0"),
            ("t0_h", self.t0_h >= 0, ">= 0"),
            ("t1_h", self.t1_h > self.t0_h, "> t0_h"),
            ("n_frames", self.n_frames >= 3, ">= 3"),
            ("threshold", 0 < self.threshold < 1, "in (0, 1)"),
            ("sharpness", self.sharpness > 0, "> 0"),
            ("upsample", self.upsample >= 1, ">= 1"),
            (
                "observable",
                self.observable in ("threshold", "variance"),
                "'threshold' (the kymograph's soft-threshold width, default) or 'variance' "
                "(sqrt(12 Var x), the particle route's width)",
            ),
            ("solver", self.solver in ("tsit5", "kvaerno5"), "'tsit5' or 'kvaerno5'"),
            (
                "dt",
                self.dt is None
                or (self.dt == "auto" and self.solver == "tsit5")
                or (not isinstance(self.dt, str) and self.dt > 0),
                "'auto' (tsit5 only), None (adaptive) or a step > 0",
            ),
            ("cfl", 0 < self.cfl <= 3.0, "in (0, 3] (tsit5 is unstable above ~3.4)"),
            ("dt_max", self.dt_max > 0, "> 0"),
            ("k0", self.k0 is None or (math.isfinite(self.k0) and self.k0 > 0), "None or > 0"),
            (
                "coefficients",
                self.coefficients in _coefficient_choices(),
                "'uniform' (Ẽ, α̃ constant, also in the empty background) or 'density' "
                "(Ẽ, α̃ ∝ ρ: each cell brings its links and its anchor)",
            ),
            ("density_floor", 0 < self.density_floor < 1, "in (0, 1) (× rho_band)"),
            (
                "bridge",
                len(self.bridge) == 4 and all(math.isfinite(b) and b > 0 for b in self.bridge),
                "4 finite factors > 0 on (Ẽ, C̃, α̃, σ*), e.g. MEASURED_BRIDGE",
            ),
        ]
        for name, ok, want in checks:
            if not ok:
                raise FitError(f"ContinuumSetup: {name}={getattr(self, name)!r} must be {want}.")
        return self


def _coefficient_choices():
    import continuum

    return continuum.COEFFICIENTS


_DEFAULT_SETUP = ContinuumSetup()

#: Measured/assumed ratios of (Ẽ, C̃, α̃, σ*'ρ0) on the remodelled particle layer at the
#: defaults (docs/bridge.md, "The bridge in one call": N = 144, 4 seeds, 8 h):
#: 9.88/10, 0.726/0.833, 9.77/10 and 2.09/2. Their seed errors are 7 %, 3 %, 4 % and 10 %.
MEASURED_BRIDGE = (0.988, 0.871, 0.977, 1.045)

#: The continuum aggregate that contracts like the particle route's patch (issue 15;
#: docs/fitting.md, "Cross-validation of the routes"): the particle model's substrate
#: spring k0 in series, a sharp 2 µm edge on 256 cells, Ẽ and α̃ scaled with the local
#: density (no phantom medium in the empty background), the particle route's width
#: sqrt(12 Var x), and constant steps of 0.01 units (with the spring the stiffest rate is
#: the anchors', so "auto" steps are 60 times smaller than needed; 0.01 reproduces them
#: to 1e-6 at the 9 cross-validation truths, 0.02 blows up at one of them). At the
#: defaults it gives 16.7 and 13.1 µm/h over 0–0.5 h and 0.5–2 h with
#: :data:`MEASURED_BRIDGE` and 20.5 and 15.1 with :data:`CALIBRATED_BRIDGE`, against the
#: particle patch's 20.55 ± 0.23 and 15.45 ± 0.23 (16 seeds that the calibration did not
#: use, at a θ that is not one of its points); with constant coefficients, 8.7 and 9.3.
MATCHED_SETUP = ContinuumSetup(
    k0=float(Params().k0),
    edge_um=2.0,
    n_cells=256,
    coefficients="density",
    observable="variance",
    dt=0.01,
    bridge=MEASURED_BRIDGE,
)

#: :data:`MEASURED_BRIDGE` times the leave-one-point-out calibration of the 9-point
#: cross-validation with :data:`MATCHED_SETUP` (σ* × 1.534, α̃ × 1.244, C̃ × 0.788;
#: ``benchmarks/fit_route_crossval.py --phase fit``): a continuum fit with these factors
#: returns the calibrated values directly. Its own 95 % intervals are far too narrow
#: (the fits' χ² is 28–1,715 on 5 degrees of freedom); the honest ones are the
#: calibration's prediction intervals, about ×/÷ 2.5 on F* and α and ×/÷ 1.5 on C, which
#: covered 24 of the 27 held-out truths.
CALIBRATED_BRIDGE = (0.988, 0.871 * 0.788, 0.977 * 1.244, 1.045 * 1.534)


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
    if setup.dt == "auto":
        dx = L / n
        lam = jax.lax.stop_gradient(4.0 * params.E / (params.alpha * dx**2) + params.C)
        n_steps = jnp.ceil(t_end / jnp.minimum(setup.cfl / lam, setup.dt_max))
        kw = {"stepsize_controller": diffrax.ConstantStepSize(), "dt0": t_end / n_steps}
    elif setup.dt is not None:
        kw = {"stepsize_controller": diffrax.ConstantStepSize(), "dt0": float(setup.dt)}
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
    with diffrax and its soft-threshold extent fitted by least squares over the window.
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
