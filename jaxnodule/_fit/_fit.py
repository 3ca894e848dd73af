"""Fitting particle-model parameters (F*, α, C) to measured contraction rates.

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

Fitting (:func:`fit`) minimises the negative log-likelihood chi²/2 (independent Gaussian
errors, no ridge or prior) in log-parameters with optax (L-BFGS with a zoom line search,
or Adam); uncertainties come from the Laplace approximation (inverse Hessian of chi²/2 in
log-parameters, exact second derivatives through diffrax), and the Hessian's
eigenvectors name the parameter combinations the data identify.
"""

from __future__ import annotations

import csv
import difflib
import functools
import io
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import D0_UM, PER_HOUR, Params
from .._errors import FitError

__all__ = [
    "FitError",
    "RateData",
    "ContinuumSetup",
    "FitResult",
    "Identifiability",
    "read_rates_csv",
    "parse_rates_csv",
    "rate_data",
    "rates_from_images",
    "concat_rate_data",
    "continuum_rate",
    "continuum_rates",
    "simulate_condition",
    "model_kymograph",
    "fit",
    "fit_kymograph",
    "identifiability",
    "kymograph_identifiability",
    "MODEL_NAMES",
    "SETUP_COLUMNS",
]

#: Particle-model parameters that enter the continuum bridge (fit or fix any of them).
MODEL_NAMES = ("F_star", "alpha", "C", "k")
#: Default fitted parameters.
DEFAULT_FIT = ("F_star", "alpha", "C")
#: Per-condition columns that change the experiment rather than a parameter.
SETUP_COLUMNS = ("width_um", "t0_h", "t1_h")
_REQUIRED = ("condition", "rate", "error")
_FACTOR = "_factor"


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------


class RateData(NamedTuple):
    """Measured contraction rates, one entry per condition.

    Attributes:
        condition: (M,) condition names, unique.
        rate: (M,) contraction rates, µm/h (positive = shrinking).
        error: (M,) standard errors of the rates, µm/h, > 0.
        overrides: (M,) dicts of per-condition overrides. Keys: a ``Params`` field
            (absolute value in that condition, e.g. ``"k": 5.0``), ``"<field>_factor"``
            (multiplies the fitted/fixed value: an inhibitor that lowers F* 4-fold is
            ``"F_star_factor": 0.25``), or a setup column ``width_um`` (initial aggregate
            width, µm), ``t0_h`` / ``t1_h`` (time window of the rate fit, hours after the
            aggregate formed).
        source: where the data came from (file names), for messages.
    """

    condition: tuple
    rate: np.ndarray
    error: np.ndarray
    overrides: tuple
    source: str = ""

    @property
    def n(self) -> int:
        """Number of conditions."""
        return len(self.condition)


def _override_columns() -> tuple[str, ...]:
    return tuple(Params._fields) + tuple(f + _FACTOR for f in Params._fields) + SETUP_COLUMNS


def _check_override(name: str, value: float, where: str) -> None:
    """Range check of one override value (name already known to be valid)."""
    fix = "use a finite number"
    if not math.isfinite(value):
        raise FitError(f"{where}: {name}={value!r} is not finite; {fix}.")
    if name.endswith(_FACTOR):
        if not value > 0:
            raise FitError(
                f"{where}: {name}={value!r} must be > 0 (a multiplicative factor on the fitted "
                f"value; e.g. 0.25 for a 4-fold reduction)."
            )
    elif name in ("width_um",):
        if not value > 0:
            raise FitError(
                f"{where}: width_um={value!r} must be > 0 (initial aggregate width, µm)."
            )
    elif name in ("t0_h", "t1_h"):
        if not value >= 0:
            raise FitError(f"{where}: {name}={value!r} must be >= 0 (hours after formation).")
    elif name in MODEL_NAMES:
        if not value > 0:
            raise FitError(
                f"{where}: {name}={value!r} must be > 0 (parameters are fitted in log space)."
            )
    elif value < 0:
        raise FitError(f"{where}: {name}={value!r} must be >= 0.")


def _check_window(ov: Mapping[str, float], where: str) -> None:
    if "t0_h" in ov and "t1_h" in ov and not ov["t1_h"] > ov["t0_h"]:
        raise FitError(
            f"{where}: t1_h={ov['t1_h']!r} must be larger than t0_h={ov['t0_h']!r} (the rate is "
            "fitted over t0_h <= t <= t1_h)."
        )


def _check_override_names(ov: Mapping[str, float], where: str) -> None:
    valid = _override_columns()
    for name in ov:
        if name not in valid:
            close = difflib.get_close_matches(name, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise FitError(
                f"{where}: unknown override {name!r}{hint}. Overrides are Params fields "
                f"(absolute values, e.g. 'k'), '<field>_factor' (relative to the fitted value, "
                f"e.g. 'F_star_factor') or one of {', '.join(SETUP_COLUMNS)}."
            )
        base = name[: -len(_FACTOR)] if name.endswith(_FACTOR) else None
        if base is not None and base in ov:
            raise FitError(
                f"{where}: both {base!r} and {name!r} are set; give either an absolute value or a "
                "factor for a parameter, not both."
            )


def rate_data(conditions, rates, errors, overrides=None, *, source: str = "") -> RateData:
    """Builds validated :class:`RateData` from Python sequences.

    Args:
        conditions: (M,) unique names.
        rates: (M,) rates, µm/h.
        errors: (M,) standard errors, µm/h, > 0.
        overrides: optional (M,) dicts (see :class:`RateData`).

    Raises:
        FitError: mismatched lengths, empty data, duplicate names, non-finite rates,
            errors <= 0, unknown or out-of-range overrides.
    """
    conds = tuple(str(c) for c in conditions)
    try:
        r = np.asarray(rates, dtype=float).reshape(-1)
        e = np.asarray(errors, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise FitError(f"rates and errors must be numbers: {exc}") from None
    ovs = tuple({} for _ in conds) if overrides is None else tuple(dict(o) for o in overrides)
    if not conds:
        raise FitError("no conditions: the data hold no rates; give at least one condition.")
    if not (len(conds) == r.size == e.size == len(ovs)):
        raise FitError(
            f"conditions ({len(conds)}), rates ({r.size}), errors ({e.size}) and overrides "
            f"({len(ovs)}) must have the same length."
        )
    seen: dict[str, int] = {}
    for i, c in enumerate(conds):
        where = f"condition {c!r}" + (f" ({source})" if source else "")
        if not c.strip():
            raise FitError(f"entry {i + 1}: empty condition name; name every condition.")
        if c in seen:
            raise FitError(
                f"{where}: duplicate condition (entries {seen[c] + 1} and {i + 1}); condition "
                "names must be unique (average replicates or rename them)."
            )
        seen[c] = i
        ri, ei = float(r[i]), float(e[i])
        if not math.isfinite(ri):
            raise FitError(f"{where}: rate={ri!r} is not finite; give the rate in µm/h.")
        if not (math.isfinite(ei) and ei > 0):
            raise FitError(
                f"{where}: error={ei!r} must be a finite number > 0 (the standard error of the "
                "rate in µm/h)."
            )
        _check_override_names(ovs[i], where)
        for k, v in ovs[i].items():
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise FitError(f"{where}: override {k}={v!r} is not a number.") from None
            _check_override(k, fv, where)
            ovs[i][k] = fv
        _check_window(ovs[i], where)
    return RateData(conds, r, e, ovs, source)


def _parse_number(text: str, where: str, column: str, fix: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FitError(f"{where}, column {column!r}: {text!r} is not a number; {fix}.") from None
    if math.isnan(v):
        raise FitError(f"{where}, column {column!r}: value is NaN; {fix}.")
    if not math.isfinite(v):
        raise FitError(f"{where}, column {column!r}: {text!r} is not finite; {fix}.")
    return v


def parse_rates_csv(text: str, *, source: str = "<text>") -> RateData:
    """Parses the text of a rates CSV (see :func:`read_rates_csv`)."""
    if not isinstance(text, str):
        raise FitError(f"{source}: expected text, got {type(text).__name__}.")
    if "\x00" in text:
        raise FitError(f"{source}: contains NUL bytes; this is not a text CSV file.")
    lines = [
        (i + 1, ln)
        for i, ln in enumerate(text.splitlines())
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise FitError(
            f"{source}: empty file; expected a header 'condition,rate,error' and one row per "
            "condition (rates and errors in µm/h)."
        )
    try:
        rows = list(csv.reader(io.StringIO("\n".join(ln for _, ln in lines))))
    except csv.Error as exc:
        raise FitError(f"{source}: not a readable CSV file ({exc}).") from None
    if len(rows) != len(lines):
        raise FitError(
            f"{source}: quoted fields spanning several lines are not supported; put each "
            "condition on one line."
        )
    header = [h.strip() for h in rows[0]]
    hline = lines[0][0]
    lower = [h.lower() for h in header]
    for req in _REQUIRED:
        if req not in lower:
            raise FitError(
                f"{source}, line {hline} (header): missing column {req!r}; the header must contain "
                f"'condition,rate,error' (rate and error in µm/h), got {','.join(header)!r}."
            )
    names = []
    for h, lo in zip(header, lower, strict=True):
        names.append(lo if lo in _REQUIRED else h)
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise FitError(f"{source}, line {hline} (header): column {dup[0]!r} appears twice.")
    valid = _override_columns()
    for n in names:
        if n in _REQUIRED:
            continue
        if n not in valid:
            close = difflib.get_close_matches(n, valid, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise FitError(
                f"{source}, line {hline} (header): unknown column {n!r}{hint}. Extra columns "
                f"override a parameter per condition: a Params field (absolute value), "
                f"'<field>_factor' (multiplies the fitted value, e.g. F_star_factor=0.25) or one "
                f"of {', '.join(SETUP_COLUMNS)}."
            )
    if len(rows) < 2:
        raise FitError(
            f"{source}: the file has a header but no data rows; add one row per condition."
        )
    conds, rates, errs, ovs = [], [], [], []
    seen: dict[str, int] = {}
    for (lineno, _), row in zip(lines[1:], rows[1:], strict=True):
        where = f"{source}, line {lineno}"
        if len(row) != len(names):
            raise FitError(
                f"{where}: {len(row)} fields but the header has {len(names)} "
                f"({','.join(names)}); fill every column (leave override cells empty, not missing)."
            )
        cells = {n: c.strip() for n, c in zip(names, row, strict=True)}
        cond = cells["condition"]
        if not cond:
            raise FitError(f"{where}, column 'condition': empty; name the condition.")
        if cond in seen:
            raise FitError(
                f"{where}, column 'condition': duplicate condition {cond!r} (first on line "
                f"{seen[cond]}); condition names must be unique."
            )
        seen[cond] = lineno
        rate = _parse_number(cells["rate"], where, "rate", "give the contraction rate in µm/h")
        err = _parse_number(cells["error"], where, "error", "give the standard error in µm/h (> 0)")
        if not err > 0:
            raise FitError(
                f"{where}, column 'error': {cells['error']!r} must be > 0 (the standard error of "
                "the rate in µm/h; a zero error would give the condition infinite weight)."
            )
        ov: dict[str, float] = {}
        for n in names:
            if n in _REQUIRED or cells[n] == "":
                continue
            v = _parse_number(cells[n], where, n, "leave the cell empty for no override")
            ov[n] = v
        wh = f"{where} (condition {cond!r})"
        _check_override_names(ov, wh)
        for n, v in ov.items():
            _check_override(n, v, wh)
        _check_window(ov, wh)
        conds.append(cond)
        rates.append(rate)
        errs.append(err)
        ovs.append(ov)
    return RateData(tuple(conds), np.asarray(rates), np.asarray(errs), tuple(ovs), source)


def read_rates_csv(path) -> RateData:
    """Reads measured contraction rates from a CSV file.

    Format: a header with the columns ``condition,rate,error`` (any order; rate and its
    standard error in µm/h, error > 0) and one row per condition. Optional extra columns
    override a parameter per condition (empty cells: no override):

    * a ``Params`` field, e.g. ``k``: the absolute value in that condition;
    * ``<field>_factor``, e.g. ``F_star_factor``: multiplies the fitted (or fixed) value,
      which is what an inhibitor does ("Y27632 lowers F* 4-fold": 0.25);
    * ``width_um`` (initial aggregate width, µm), ``t0_h``, ``t1_h`` (time window of the
      rate fit, hours after the aggregate formed).

    Blank lines and lines starting with ``#`` are ignored. Example::

        condition,rate,error,F_star_factor,width_um
        control,7.9,0.4,,100
        Y27632,2.1,0.3,0.25,100

    Raises:
        FitError: missing/unreadable/empty file, missing or unknown columns, non-numeric,
            NaN or infinite values, error <= 0, duplicate conditions, bad overrides; the
            message names the line, the column, the value and the fix.
    """
    try:
        p = Path(path)
        exists = p.is_file()
    except (TypeError, ValueError, OSError):
        raise FitError(f"path={path!r} is not a usable file path.") from None
    if not exists:
        raise FitError(f"{str(p)!r} does not exist or is not a file; check the DATA.csv path.")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise FitError(f"{str(p)!r} cannot be read ({exc}).") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FitError(
            f"{str(p)!r} is not UTF-8 text ({exc.reason} at byte {exc.start}); save it as a "
            "UTF-8 CSV."
        ) from None
    return parse_rates_csv(text, source=str(p))


def concat_rate_data(*datasets: RateData) -> RateData:
    """Concatenates datasets (condition names must stay unique)."""
    if not datasets:
        raise FitError("no data given.")
    conds = sum((tuple(d.condition) for d in datasets), ())
    return rate_data(
        conds,
        np.concatenate([d.rate for d in datasets]),
        np.concatenate([d.error for d in datasets]),
        sum((tuple(d.overrides) for d in datasets), ()),
        source=", ".join(d.source for d in datasets if d.source),
    )


def rates_from_images(
    paths,
    *,
    pixel_size_um=None,
    frame_interval_min=None,
    dark=None,
    conditions=None,
    overrides=None,
    error_floor: float = 0.02,
    **rate_kwargs,
) -> RateData:
    """Measures rates from kymograph images and returns them as :class:`RateData`.

    Each image is read with :func:`jaxnodule.read_kymograph_image` and measured with
    :func:`jaxnodule.contraction_rate`; it becomes one condition named after the file
    (stem) with rate ± standard error, and with ``width_um`` (the mean extent in the first
    fitted frame) and ``t0_h``/``t1_h`` (the fitted window, hours from the first row)
    overrides, so the continuum model starts from an aggregate of the measured size at the
    first row. The error is floored at ``error_floor`` × |rate| (and 1e-3 µm/h), since a
    least-squares standard error of a nearly perfect line can be ~0.

    Args:
        paths: image paths.
        pixel_size_um, frame_interval_min, dark: as in ``read_kymograph_image``.
        conditions: optional names (default: file stems).
        overrides: optional per-image dicts merged over the measured ones.
        error_floor: relative floor of the error.
        **rate_kwargs: passed to ``contraction_rate`` (``window``, ``threshold``, ...).

    Raises:
        FitError: for unreadable images, failed measurements or bad overrides.
    """
    from .._observables import KymographError, contraction_rate, read_kymograph_image

    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not paths:
        raise FitError("no images given.")
    if conditions is not None and len(conditions) != len(paths):
        raise FitError(f"{len(conditions)} condition names for {len(paths)} images.")
    if overrides is not None and len(overrides) != len(paths):
        raise FitError(f"{len(overrides)} override dicts for {len(paths)} images.")
    names, rates, errs, ovs = [], [], [], []
    for i, p in enumerate(paths):
        try:
            kymo = read_kymograph_image(
                p, pixel_size_um=pixel_size_um, frame_interval_min=frame_interval_min, dark=dark
            )
            res = contraction_rate(kymo, **rate_kwargs)
        except KymographError as exc:
            raise FitError(f"image {str(p)!r}: {exc}") from None
        t_first = float(np.asarray(kymo.t_h)[0])
        used = np.asarray(res.used)
        first = int(np.argmax(used.any(axis=0)))
        width = float(np.nanmean(np.where(used[:, first], res.extent_um[:, first], np.nan)))
        se = float(res.stderr_um_per_h)
        rate = float(res.rate_um_per_h)
        floor = max(float(error_floor) * abs(rate), 1e-3)
        err = se if (math.isfinite(se) and se > floor) else floor
        ov = {
            "width_um": width,
            "t0_h": float(res.t_window_h[0]) - t_first,
            "t1_h": float(res.t_window_h[1]) - t_first,
        }
        if overrides is not None:
            ov.update(overrides[i])
        name = conditions[i] if conditions is not None else Path(p).stem
        if name in names:
            name = str(p)
        names.append(name)
        rates.append(rate)
        errs.append(err)
        ovs.append(ov)
    return rate_data(names, rates, errs, ovs, source=", ".join(str(p) for p in paths))


# --------------------------------------------------------------------------------------
# Continuum forward model
# --------------------------------------------------------------------------------------


class ContinuumSetup(NamedTuple):
    """Static configuration of the continuum forward model (hashable: one compile each).

    Geometry and initial state: a band of width ``width_um`` (µm; per-condition override
    ``width_um``) with density ``rho_band`` cells/d0 and tanh edges of half-width
    ``edge_um`` on a background ``rho_background`` × rho_band, centred in a no-flux domain
    of length ``domain_um`` on ``n_cells`` cells (the same grid for every condition, so
    conditions differ only physically; a band must leave ``min_margin_um`` free on each
    side); stress σ = 0 (tension-free links, as in the particle model's initial state).

    Model: bridge Ẽ = k d0, C̃ = C k d0/F*, α̃ = F0 ρ0/(α d0) with ρ0 = ``rho_band``
    (F0 = 1, d0 = 1 in model units); stress law σ* = F*(1 + ρ0/ρ_sat) ρ/(1 + ρ/ρ_sat)
    (``rho_sat`` in cells/d0; ``None``: the paper's σ* = F*ρ, which collapses bands
    instead of shrinking them steadily).

    Observable: :func:`jaxnodule.soft_contraction_rate` of the kymograph ρ(x, t) at
    ``n_frames`` equispaced times in [``t0_h``, ``t1_h``] (hours; overrides ``t0_h``,
    ``t1_h``), linearly interpolated ``upsample``-fold along x, soft threshold
    ``threshold`` × rho_band with sharpness ``sharpness`` / rho_band.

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
    width_um: float = 100.0
    domain_um: float = 200.0
    min_margin_um: float = 20.0
    edge_um: float = 10.0
    rho_band: float = 1.0
    rho_background: float = 1e-3
    rho_sat: float | None = 1.0
    t0_h: float = 0.0
    t1_h: float = 4.0
    n_frames: int = 25
    threshold: float = 0.5
    sharpness: float = 8.0
    upsample: int = 4
    solver: str = "tsit5"
    dt: float | str | None = "auto"
    cfl: float = 1.0
    dt_max: float = 0.25
    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 200_000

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
        ]
        for name, ok, want in checks:
            if not ok:
                raise FitError(f"ContinuumSetup: {name}={getattr(self, name)!r} must be {want}.")
        return self


_DEFAULT_SETUP = ContinuumSetup()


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


def _maxwell(values, setup: ContinuumSetup):
    import continuum

    F_star, alpha, C, k = values[0], values[1], values[2], values[3]
    rho0 = setup.rho_band
    if setup.rho_sat is None:
        law, f_eff = continuum.LinearStress(), F_star
    else:
        law = continuum.SaturatingStress(float(setup.rho_sat))
        f_eff = F_star * (1.0 + rho0 / setup.rho_sat)
    return continuum.MaxwellParams(
        E=k * 1.0,  # Ẽ = k d0 (d0 = 1)
        C=C * k / F_star,  # C̃ = C k d0 / F*
        alpha=rho0 / alpha,  # α̃ = F0 ρ0 / (α d0) (F0 = 1)
        rho0=rho0,
        F_star=f_eff,
        stress_law=law,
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


def _rate_one(values, width_um, t0_h, t1_h, setup: ContinuumSetup, adjoint):
    from .._observables import soft_contraction_rate

    ts = _frame_times_units(t0_h, t1_h, setup)
    sol, x, _ = _solve_one(values, width_um, t1_h, ts, setup, adjoint)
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


def continuum_rates(theta=None, overrides=None, setup: ContinuumSetup | None = None, *, check=True):
    """Continuum contraction rates (µm/h) of several conditions at once (vectorised).

    Args:
        theta: dict with any of ``F_star``, ``alpha``, ``C``, ``k`` (particle-model units
            F0, 1/B, d0; missing ones take the ``Params`` defaults). Values may be JAX
            tracers (for ``jax.grad``).
        overrides: sequence of per-condition dicts (see :class:`RateData`); default one
            condition without overrides.
        setup: :class:`ContinuumSetup`.
        check: raise ``FitError`` if a solve stopped early (concrete values only).

    Returns:
        (M,) rates, µm/h.
    """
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
    if check and not isinstance(codes, jax.core.Tracer):
        _check_codes(np.asarray(codes), ovs)
    return rates


def _check_codes(codes: np.ndarray, ovs) -> None:
    bad = np.nonzero(codes != 0)[0]
    if bad.size:
        from continuum._solve import _REASONS

        i = int(bad[0])
        raise FitError(
            f"continuum solve of condition {i + 1} (overrides {ovs[i]}) stopped early: "
            f"{_REASONS[int(codes[i])]}. The parameters are probably far outside the model's "
            "range (e.g. a huge alpha makes the stress equation very stiff); raise "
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


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------
# Optimisation
# --------------------------------------------------------------------------------------


def _parse_names(fit, allowed=None) -> tuple[str, ...]:
    if isinstance(fit, str):
        fit = [s.strip() for s in fit.split(",") if s.strip()]
    names = tuple(fit)
    if not names:
        raise FitError("fit=(): name at least one parameter to fit, e.g. fit=('F_star',).")
    if len(set(names)) != len(names):
        raise FitError(f"fit={names!r} names a parameter twice.")
    if allowed is not None:
        for n in names:
            if n not in allowed:
                raise FitError(
                    f"fit: {n!r} cannot be fitted on this route; choose from {', '.join(allowed)}."
                )
    return names


def _positive_dict(name, d, allowed=None) -> dict[str, float]:
    out = {}
    for k, v in (d or {}).items():
        if allowed is not None and k not in allowed:
            raise FitError(f"{name}: unknown parameter {k!r}; use {', '.join(allowed)}.")
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise FitError(f"{name}: {k}={v!r} is not a number.") from None
        if not (math.isfinite(fv) and fv > 0):
            raise FitError(f"{name}: {k}={v!r} must be a finite number > 0 (log-space fit).")
        out[k] = fv
    return out


def _callback_loss(host_vg: Callable, dtype) -> Callable:
    """A JAX-traceable scalar function whose value and gradient come from ``host_vg``
    (an already compiled value-and-gradient, run on the host through ``pure_callback``).

    The optimiser's step (and optax's zoom line search, which differentiates its
    ``value_fn``) then compiles in about a second and never embeds the diffrax solve a
    second time; every line-search trial reuses the one compiled gradient.
    """

    def cb(z):
        shapes = (jax.ShapeDtypeStruct((), dtype), jax.ShapeDtypeStruct(z.shape, dtype))

        def host(zz):
            v, g = host_vg(np.asarray(zz))
            return np.asarray(v, dtype), np.asarray(g, dtype)

        return jax.pure_callback(host, shapes, z)

    @jax.custom_vjp
    def f(z):
        return cb(z)[0]

    def fwd(z):
        v, g = cb(z)
        return v, g

    def bwd(g, ct):
        return (ct * g,)

    f.defvjp(fwd, bwd)
    return f


def _run_optimizer(host_vg, z0, *, optimizer, steps, lr, gtol, progress, names, label):
    """Minimises a loss given by ``host_vg(z) -> (value, grad)`` from ``z0``.

    Returns (z, history, n_steps, message, converged). Stops when max |grad| < gtol, when
    the loss stalls (three steps without a decrease above 1e-12 relative) or after
    ``steps`` steps.
    """
    import optax

    dtype = np.asarray(z0).dtype
    if optimizer == "lbfgs":
        opt = optax.lbfgs(
            learning_rate=lr,
            linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=30),
        )
        f = _callback_loss(host_vg, dtype)
        value_and_grad = optax.value_and_grad_from_state(f)

        @jax.jit
        def step(z, state):
            value, grad = value_and_grad(z, state=state)
            updates, state = opt.update(grad, state, z, value=value, grad=grad, value_fn=f)
            return optax.apply_updates(z, updates), state, value, grad

    elif optimizer == "adam":
        opt = optax.adam(learning_rate=0.05 if lr is None else lr)
        update = jax.jit(opt.update)

        def step(z, state):
            value, grad = host_vg(np.asarray(z))
            grad = jnp.asarray(grad)
            updates, state = update(grad, state, z)
            return optax.apply_updates(z, updates), state, value, grad

    else:
        raise FitError(f"optimizer={optimizer!r} is unknown; use 'lbfgs' or 'adam'.")
    z = jnp.asarray(z0)
    state = opt.init(z)
    history: list[float] = []
    msg, converged = f"step limit ({steps}) reached", False
    t_start = time.perf_counter()
    stall = 0
    k = 0
    for k in range(1, int(steps) + 1):
        z_new, state, value, grad = step(z, state)
        value = float(value)
        gmax = float(np.max(np.abs(np.asarray(grad))))
        if progress and (k == 1 or k % 5 == 0):
            vals = ", ".join(f"{n}={math.exp(float(v)):.4g}" for n, v in zip(names, z, strict=True))
            print(
                f"{label} step {k:4d}: chi2/2 = {value:.6g}, |grad|max = {gmax:.2e}, {vals} "
                f"[{time.perf_counter() - t_start:.1f} s]",
                file=sys.stderr,
                flush=True,
            )
        if not math.isfinite(value):
            msg = "the loss is not finite (a solve failed); start closer or check the data"
            break
        history.append(value)
        if gmax < gtol:
            msg, converged = f"converged: |grad|max = {gmax:.1e} < gtol = {gtol:g}", True
            break
        if (
            optimizer == "lbfgs"
            and len(history) > 1
            and history[-2] - value <= 1e-12 * max(1.0, abs(value))
        ):
            stall += 1
            if stall >= 3:
                msg = f"stopped: no decrease in 3 steps (|grad|max = {gmax:.1e})"
                break
        else:
            stall = 0
        z = z_new
    return z, history, k, msg, converged


class _Counter:
    """Sum of compiled terms ``vg(z, *args) -> ((value, aux), grad)`` (one per data set):
    counts evaluations, returns NumPy values, keeps the last ``aux`` of each term."""

    def __init__(self, vg, *args, terms=None):
        self.terms = [(vg, args)] if terms is None else list(terms)
        self.n, self.aux, self.grad, self.values = 0, None, None, None

    def __call__(self, z):
        self.n += 1
        zz = jnp.asarray(z)
        vals, auxs, grads = [], [], []
        # pure_callback runs its host function under default_device(cpu); resetting it
        # keeps one tracing context, so the compiled gradient is reused (else: recompiled).
        with jax.default_device(None):
            for vg, args in self.terms:
                (v, aux), g = vg(zz, *args)
                vals.append(float(v))
                auxs.append(aux)
                grads.append(np.asarray(g))
        self.values = vals
        self.aux = auxs[0] if len(auxs) == 1 else auxs
        self.grad = np.sum(grads, axis=0)
        return float(np.sum(vals)), self.grad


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


def _table_arrays(table):
    return tuple(jnp.asarray(a) for a in table)


def _setup_names(route, model, fit_names, fixed, init):
    if model is None:
        if route != "continuum":
            raise FitError(f"route={route!r} is unknown; use 'continuum' or 'particle'.")
        names = _parse_names(fit_names, MODEL_NAMES)
        fixed_d = _positive_dict("fixed", fixed, MODEL_NAMES)
        init_d = _positive_dict("init", init, MODEL_NAMES)
    else:
        if not callable(model):
            raise FitError(f"model={model!r} must be callable(theta_dict, overrides) -> rate.")
        route = "custom"
        names = _parse_names(fit_names)
        fixed_d = _positive_dict("fixed", fixed)
        init_d = _positive_dict("init", init)
    for n in names:
        if n in fixed_d:
            raise FitError(f"{n!r} is both fitted and fixed; remove it from fit= or fixed=.")
    for n in init_d:
        if n not in names:
            raise FitError(f"init: {n!r} is not fitted (fit={names}); move it to fixed=.")
    return route, names, fixed_d, init_d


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
            :class:`~jaxnodule._particle_fit.ParticleFitResult`, see
            :func:`~jaxnodule._particle_fit.fit_particle`; ``setup`` is then a
            :class:`~jaxnodule._particle_grad.PatchSetup`, ``seed`` the first seed of the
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
            :func:`~jaxnodule._particle_fit.fit_particle`).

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
        from ._particle_fit import fit_particle
        from ._particle_grad import PatchSetup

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
        )
    if n_starts != 1:
        raise FitError(f"n_starts={n_starts}: multi-start is a particle-route option")
    del seed
    route, names, fixed_d, init_d = _setup_names(route, model, fit, fixed, init)
    if optimizer not in ("lbfgs", "adam"):
        raise FitError(f"optimizer={optimizer!r} is unknown; use 'lbfgs' or 'adam'.")
    steps = (100 if optimizer == "lbfgs" else 500) if steps is None else int(steps)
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
    return _result(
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


def _newton_check(H, g, converged, msg):
    """Newton decrement d = ½ gᵀH⁻¹g: the remaining decrease of chi²/2 predicted by the
    exact Hessian (the distance to the optimum is sqrt(2d) standard errors). A stop with
    d < 1e-4 is converged even if |grad| stayed above gtol (with adaptive steps the
    adjoint gradient is accurate to ~0.2 %, which bounds the reachable |grad| when the
    residuals are not zero)."""
    H = np.asarray(H, float)
    g = np.asarray(g, float)
    try:
        d = 0.5 * float(g @ np.linalg.pinv(0.5 * (H + H.T), rcond=1e-12) @ g)
    except np.linalg.LinAlgError:
        d = math.inf
    if not converged and math.isfinite(d) and 0 <= d < 1e-4 and np.all(np.linalg.eigvalsh(H) > 0):
        converged = True
        msg = f"{msg}; converged: Newton decrement {d:.1e} < 1e-4"
    return d, converged, msg


def _hessian_generic(loss, z):
    """jax.hessian, or central differences of jax.grad for models without forward mode
    (e.g. through diffrax's reverse-only RecursiveCheckpointAdjoint)."""
    try:
        return np.asarray(jax.hessian(loss)(z))
    except Exception:  # noqa: BLE001 - any model jax.hessian cannot handle
        g = jax.grad(loss)
        h = 1e-4
        cols = []
        for i in range(z.shape[0]):
            e = jnp.zeros_like(z).at[i].set(h)
            cols.append((np.asarray(g(z + e)) - np.asarray(g(z - e))) / (2 * h))
        H = np.stack(cols, axis=1)
        return 0.5 * (H + H.T)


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
    setup = (setup or _DEFAULT_SETUP).validate()
    names = _parse_names(fit, MODEL_NAMES)
    d = _defaults()
    full = {n: float((values or {}).get(n, d[n])) for n in MODEL_NAMES}
    idx = tuple(MODEL_NAMES.index(n) for n in names)
    _, hess = _continuum_fns(setup, idx)
    tab = _table_arrays(_cond_table(data.overrides, setup))
    u = jnp.log(jnp.asarray([full[n] for n in MODEL_NAMES]))
    z = u[np.asarray(idx)]
    H = np.asarray(hess(z, u, tab, jnp.asarray(data.rate), jnp.asarray(data.error)))
    return _eigen(names, H)


# --------------------------------------------------------------------------------------
# Kymograph data
# --------------------------------------------------------------------------------------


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
    if optimizer not in ("lbfgs", "adam"):
        raise FitError(f"optimizer={optimizer!r} is unknown; use 'lbfgs' or 'adam'.")
    steps = (100 if optimizer == "lbfgs" else 500) if steps is None else int(steps)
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
    setup = (setup or _DEFAULT_SETUP).validate()
    names = _parse_names(fit, MODEL_NAMES)
    d = _defaults()
    full = {n: float((values or {}).get(n, d[n])) for n in MODEL_NAMES}
    idx = tuple(MODEL_NAMES.index(n) for n in names)
    vg, hess = _kymo_fns(setup, idx)
    u = jnp.log(jnp.asarray([full[n] for n in MODEL_NAMES]))
    z = u[np.asarray(idx)]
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
