"""Measured contraction rates, the data of the fit layer.

:class:`RateData` holds one rate (µm/h) with its standard error per condition and the
condition's overrides (a ``Params`` field, ``<field>_factor`` or a setup column). Built and
validated by :func:`rate_data`, read from a rates CSV (:func:`read_rates_csv`,
:func:`parse_rates_csv`), measured from kymograph images (:func:`rates_from_images`) and
joined by :func:`concat_rate_data`. The parameter-name constants shared by the fit layer
live here too.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._core import Params
from .._errors import FitError

__all__ = [
    "RateData",
    "read_rates_csv",
    "parse_rates_csv",
    "rate_data",
    "rates_from_images",
    "concat_rate_data",
    "MODEL_NAMES",
    "DEFAULT_FIT",
    "SETUP_COLUMNS",
    "Aggregate",
    "DEFAULT_AGGREGATE",
]

#: Particle-model parameters that enter the continuum bridge (fit or fix any of them).
MODEL_NAMES = ("F_star", "alpha", "C", "k")
#: Default fitted parameters.
DEFAULT_FIT = ("F_star", "alpha", "C")
#: Per-condition columns that change the experiment rather than a parameter.
SETUP_COLUMNS = ("width_um", "t0_h", "t1_h")


class Aggregate(NamedTuple):
    """What a data row's empty setup columns mean, on either fit route.

    The same CSV row must describe the same experiment whichever route fits it: the
    continuum route's band (:class:`ContinuumSetup`) and the particle route's patch
    (:class:`PatchSetup`) both take their defaults from :data:`DEFAULT_AGGREGATE`.
    Before 2026-12-24 they did not: an empty row meant a 100 µm band over 0–4 h on the
    continuum route and a 60 µm patch over 0.5–2 h on the particle route.

    Why 60 µm over 0.5–2 h: the particle route's patch of 36 cells at the paper's density
    (a 100 µm patch has 100 cells and costs about three times as much per simulation),
    and the window its identifiability design was measured on (docs/fitting.md). The
    window starts 0.5 h after the aggregate formed, when the links have built up their
    tension (the continuum's stress reaches σ* within 1/C̃ ≈ 12 min at the defaults).

    Attributes:
        width_um: initial width of the aggregate along the kymograph line, µm.
        t0_h: start of the rate window, hours after the aggregate formed.
        t1_h: end of the rate window, hours.
    """

    width_um: float = 60.0
    t0_h: float = 0.5
    t1_h: float = 2.0


#: The aggregate and window of a row with empty ``width_um``, ``t0_h``, ``t1_h``.
DEFAULT_AGGREGATE = Aggregate()
_REQUIRED = ("condition", "rate", "error")
_FACTOR = "_factor"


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
    from .._errors import KymographError
    from .._io import read_kymograph_image
    from .._observables import contraction_rate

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
