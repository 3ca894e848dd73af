"""The continuum route's configuration: the model aggregate, its observable and solver,
and the bridge factors (measured, calibrated) that map particle parameters onto it."""

from __future__ import annotations

import math
from typing import NamedTuple

from .._core import Params
from .._errors import FitError
from ._data import DEFAULT_AGGREGATE

__all__ = [
    "CALIBRATED_BRIDGE",
    "CALIBRATION_POINTS",
    "CALIBRATION_SPREAD",
    "MATCHED_SETUP",
    "MEASURED_BRIDGE",
    "PAPER_BAND_SETUP",
    "ContinuumSetup",
    "calibration_applies",
]

#: Measured/assumed ratios of (Ẽ, C̃, α̃, σ*'ρ0) on the remodelled particle layer at the
#: defaults (docs/bridge.md, "The bridge in one call": N = 144, 4 seeds, 8 h):
#: 9.88/10, 0.726/0.833, 9.77/10 and 2.09/2. Their seed errors are 7 %, 3 %, 4 % and 10 %.
MEASURED_BRIDGE = (0.988, 0.871, 0.977, 1.045)

#: The particle model's substrate spring (F0/d0 per cell), the default aggregate's k0.
_PARTICLE_K0 = float(Params().k0)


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

    Defaults: the aggregate that contracts like the particle route's patch (issue 15;
    docs/fitting.md, "Cross-validation of the routes"), so that one CSV row means the
    same aggregate, window and width on either route: the particle model's substrate
    spring ``k0`` = ``Params().k0`` in series with the drag, a sharp 2 µm edge on 256
    cells, Ẽ and α̃ scaled with the local density, the particle route's width
    sqrt(12 Var x), :data:`MEASURED_BRIDGE`, and Courant steps. :data:`PAPER_BAND_SETUP`
    is the earlier default (the paper's quasi-static drag and constant coefficients on
    a soft 10 µm edge, threshold width, the assumed bridge), 8.5 and 3 times slower than
    the particle patch.

    Observable: ``observable="variance"`` (default) measures the width as the particle
    route does, sqrt(12 Var x) of the density above twice its background
    (:func:`variance_width`), at ``n_frames`` equispaced times in [``t0_h``, ``t1_h``]
    (hours, default the shared 0.5–2 h; overrides ``t0_h``, ``t1_h``), and the rate is
    minus its least-squares slope. ``"threshold"`` takes
    :func:`jaxnodule.soft_contraction_rate` of the kymograph ρ(x, t) instead, linearly
    interpolated ``upsample``-fold along x, soft threshold ``threshold`` × rho_band with
    sharpness ``sharpness`` / rho_band: with the default aggregate the two differ by
    0.4–1.7 %, with :data:`PAPER_BAND_SETUP` by up to 33 %.

    Bridge: ``bridge`` = (c_E, c_C, c_α, c_σ) multiplies the single-chain estimates of
    Ẽ, C̃, α̃ and σ*'ρ0 (default :data:`MEASURED_BRIDGE`, the ratios measured on the
    remodelled particle layer, docs/bridge.md; (1, 1, 1, 1) is the assumed single-chain
    bridge). Because the four
    coefficients are a one-to-one function of (F*, α, C, k), factors on σ*, α̃ and C̃ at
    fixed Ẽ are the same model as fitted values scaled by constants: a fit with factors
    c returns F*/c_σ, α c_α and C c_E/(c_C c_σ) of the fit without them.

    Substrate: ``k0`` (F0/d0 per cell, e.g. the particle model's ``Params.k0`` = 5) puts
    the substrate spring in series with the drag (``continuum.MaxwellParams.k0``; default
    ``Params().k0``); ``None`` is the paper's quasi-static drag. The spring screens the stress over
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

    Solver: ``solver`` "tsit5" (default) with ``dt="auto"``. With the spring or
    density-scaled coefficients (the default aggregate) that is
    :class:`continuum.CourantController`: each step at min(``courant`` dx/max|v|,
    ``cfl``/λ_lin, ``dt_max``) from the state it starts at, since the limit is the
    Courant number of the near-empty background, which grows 4-fold as a band contracts
    (with :data:`CALIBRATED_BRIDGE` a constant 0.01 fails at one of the 9
    cross-validation truths, point 6 under C×3). The step sizes are continuous in the
    parameters and held fixed in the gradient, which then agrees with converged central
    differences to 1e-4–1e-3 at smooth points and to 3 % at that collapsing one
    (docs/fitting.md, "Solver: Courant steps"). The Courant steps are also capped at
    ``courant_dt_max`` = 0.02 where the Courant number does not bound them: the derivative of
    the discrete rate (the minmod limiter and the density floor are not smooth) is less
    accurate than the rate, and with a cap of 0.05 it was 1.2e-3 off the rate's trend at
    the defaults (0.25: 0.7 % at point 0), with 0.02 8e-5, the level of constant steps of
    0.01. Otherwise constant steps at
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

    n_cells: int = 256
    width_um: float = DEFAULT_AGGREGATE.width_um
    domain_um: float = 200.0
    min_margin_um: float = 20.0
    edge_um: float = 2.0
    rho_band: float = 1.0
    rho_background: float = 1e-3
    rho_sat: float | None = 1.0
    t0_h: float = DEFAULT_AGGREGATE.t0_h
    t1_h: float = DEFAULT_AGGREGATE.t1_h
    n_frames: int = 25
    threshold: float = 0.5
    sharpness: float = 8.0
    upsample: int = 4
    observable: str = "variance"
    solver: str = "tsit5"
    dt: float | str | None = "auto"
    cfl: float = 1.0
    courant: float = 0.5
    courant_dt_max: float = 0.02
    dt_max: float = 0.25
    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 200_000
    bridge: tuple[float, float, float, float] = MEASURED_BRIDGE
    k0: float | None = _PARTICLE_K0
    coefficients: str = "density"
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
                "'variance' (sqrt(12 Var x), the particle route's width; default) or "
                "'threshold' (the kymograph's soft-threshold width)",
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
            ("courant", 0 < self.courant <= 2.0, "in (0, 2] (|v| dt/dx of the Courant steps)"),
            ("dt_max", self.dt_max > 0, "> 0"),
            ("courant_dt_max", self.courant_dt_max > 0, "> 0 (time units)"),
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


#: The continuum aggregate that contracts like the particle route's patch: the default
#: :class:`ContinuumSetup` (kept under this name, which earlier releases used for it
#: while the default was :data:`PAPER_BAND_SETUP`). At the defaults it gives 16.7 and
#: 13.1 µm/h over 0–0.5 h and 0.5–2 h with :data:`MEASURED_BRIDGE` and 20.5 and 15.1 with
#: :data:`CALIBRATED_BRIDGE`, against the particle patch's 20.55 ± 0.23 and 15.45 ± 0.23
#: (16 seeds that the calibration did not use, at a θ that is not one of its points).
MATCHED_SETUP = ContinuumSetup()

#: The earlier default aggregate: the paper's quasi-static drag (no substrate spring) and
#: constant Ẽ, α̃ (also in the empty background, a phantom medium that the band drags),
#: a soft 10 µm tanh edge on 128 cells, the kymograph's threshold width, the assumed
#: single-chain bridge and constant "auto" steps bounded by the stress diffusion. It
#: reproduces the results in the docs that name it; against the particle patch it is
#: 8.5 and 3 times too slow (2.41 and 5.07 against 20.55 and 15.45 µm/h).
PAPER_BAND_SETUP = ContinuumSetup(
    n_cells=128,
    edge_um=10.0,
    observable="threshold",
    bridge=(1.0, 1.0, 1.0, 1.0),
    k0=None,
    coefficients="uniform",
    dt_max=0.25,
)

#: :data:`MEASURED_BRIDGE` times the leave-one-point-out calibration of the 9-point
#: cross-validation with :data:`MATCHED_SETUP` (σ* × 1.534, α̃ × 1.244, C̃ × 0.788;
#: ``benchmarks/fit_route_crossval.py --phase fit``): a continuum fit with these factors
#: returns the calibrated values directly. Its own 95 % intervals are far too narrow
#: (the fits' χ² is 28–1,715 on 5 degrees of freedom); the honest ones are the
#: calibration's prediction intervals, about ×/÷ 2.5 on F* and α and ×/÷ 1.5 on C, which
#: covered 24 of the 27 held-out truths.
CALIBRATED_BRIDGE = (0.988, 0.871 * 0.788, 0.977 * 1.244, 1.045 * 1.534)

#: The scatter behind :data:`CALIBRATED_BRIDGE`: the standard deviation (ddof 1) of
#: log(true/fitted) over the 9 cross-validation points, per parameter
#: (``docs/results/fit_route_crossval_density_fit.json``, "offset_sd"), and the number of
#: points. A continuum fit with :data:`CALIBRATED_BRIDGE` reports, besides its own
#: Laplace intervals, the prediction intervals these imply for a new point
#: (``FitResult.ci95_calibrated``).
CALIBRATION_SPREAD = {"F_star": 0.33817, "alpha": 0.34371, "C": 0.16025}
CALIBRATION_POINTS = 9

#: The fields that define the aggregate and its observable: the calibration holds only
#: where they are those of the cross-validation (the default aggregate).
_AGGREGATE_FIELDS = (
    "n_cells",
    "width_um",
    "domain_um",
    "min_margin_um",
    "edge_um",
    "rho_band",
    "rho_background",
    "rho_sat",
    "t0_h",
    "t1_h",
    "n_frames",
    "observable",
    "k0",
    "coefficients",
    "density_floor",
)


def calibration_applies(setup: ContinuumSetup) -> bool:
    """Whether a continuum fit with ``setup`` may report the calibrated intervals.

    True when the bridge is :data:`CALIBRATED_BRIDGE` and the aggregate and observable are
    the default's, on which the calibration was measured; the numerical settings (solver,
    steps, tolerances) may differ. Per-condition overrides (a row's own width or window)
    are the user's to keep close to the cross-validation's 60 µm and 0–0.5 h, 0.5–2 h.
    """
    default = ContinuumSetup()
    return tuple(setup.bridge) == CALIBRATED_BRIDGE and all(
        getattr(setup, f) == getattr(default, f) for f in _AGGREGATE_FIELDS
    )
