"""Declarative scene files: one TOML file describes a whole run (or a scan of runs).

A scene fixes everything a run needs: the size (N, L), the mechanism switches, the physical
parameters, the numerics, a schedule of piecewise-constant parameter changes (e.g. a drug
that lowers F* between day 3 and day 7), the output and the seeds. Built-in scenes live in
``jaxnodule/scenes/*.toml``; :func:`list_scenes` names them and :func:`load_scene` loads a
built-in by name or any file by path.

Units follow :mod:`jaxnodule._params`: length d0 = 10 µm, force F0, model time 1/B = 10 min.
Times a user compares with experiments are in wall-clock units: the schedule and the output
use hours (``*_h``) and minutes (``frame_interval_min``); numerics that mirror
:class:`jaxnodule.SimConfig` (``dt_cap``, ``leap_tau``) use model time units (1/B).

File layout (every table optional; unknown tables and keys are rejected)::

    [scene]        name, description, seeds
    [size]         exactly two of n, box (d0), density (cells per d0²)
    [mechanisms]   the booleans of jaxnodule.Mechanisms
    [parameters]   any jaxnodule.Params field (floats)
    [numerics]     dtype, solver, tol, max_iter, dt_cap, leap_tau, cell_capacity, ...
    [[schedule.step]]  start_h, end_h and parameter overrides, e.g. F_star = 0.5
    [output]       frame_interval_min, t_end_h, snapshots_h, summaries, s_bin
    [[output.kymograph_lines]]  origin, direction, length, band_width, bin_width
    [scan]         PARAM = [values, ...] (zipped if several), tied = ["OTHER", ...]

Validation is strict: booleans must be booleans (not 0/1), integers must be integers,
floats accept integers, NaN and infinities are refused, and every error is a
:class:`SceneError` whose message names the table, the key, the bad value and the fix.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from importlib import resources
from itertools import pairwise
from typing import Any, NamedTuple

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    try:
        import tomli as tomllib  # type: ignore[no-redef]
    except ModuleNotFoundError:
        tomllib = None  # type: ignore[assignment]

from .._core import (
    _RANGES,
    FIRE,
    LBFGS,
    PER_HOUR,
    RSA_JAMMING_COVERAGE,
    TIME_UNIT_MIN,
    Mechanisms,
    NewtonCG,
    Params,
    SimConfig,
    validate_params,
)
from .._errors import SceneError

__all__ = [
    "SUMMARIES",
    "SOLVERS",
    "KymographLine",
    "Numerics",
    "Output",
    "Scan",
    "Scene",
    "SceneError",
    "ScheduleStep",
    "expand_scan",
    "list_scenes",
    "load_scene",
    "loads_scene",
    "params_at",
    "scene_to_toml",
    "schedule_breakpoints",
    "schedule_segments",
    "sim_config",
    "t_end_units",
    "validate_scene",
]

#: Summary observables a scene may request in ``[output] summaries``.
SUMMARIES = (
    "S",  # coarse-grained density standard deviation per frame
    "n_links",  # number of active links per frame
    "events",  # cumulative removals / insertions / refreshes per frame
    "residual",  # equilibrium residual per frame
    "clusters",  # connected components of the link graph (count, size distribution)
    "tension_histogram",  # histogram of link tensions F∥ per frame, F0
)

#: Solver names of ``[numerics] solver`` and their minimisers.
SOLVERS = {"newton": NewtonCG, "lbfgs": LBFGS, "fire": FIRE}

#: Parameters that only shape the initial condition; a schedule cannot change them.
INIT_ONLY = ("d_min", "fixed_band")

#: Default equilibrium tolerance (max |force|, |torque|; F0, F0·d0) per dtype. In float32
#: positions up to L = 20 d0 are quantised at ~2e-6 d0, which with k_rep = 50 F0/d0 and
#: several contacts gives a force floor of ~1e-4 F0: measured, NewtonCG at tol 1e-4 failed
#: to converge in some 16 h runs (benchmarks/speed_accuracy.py), so float32 uses 1e-3.
DEFAULT_TOL = {"float64": 1e-8, "float32": 1e-3}
#: Smallest tolerance accepted in float32 (see ``DEFAULT_TOL``).
FLOAT32_MIN_TOL = 1e-4

_N_LIMIT = 10_000_000
_FRAME_LIMIT = 1_000_000
_SEED_LIMIT = 2**31 - 1
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,99}$")

_TABLES = (
    "scene",
    "size",
    "mechanisms",
    "parameters",
    "numerics",
    "schedule",
    "output",
    "scan",
)
_SC = SimConfig()


class Numerics(NamedTuple):
    """Numerical settings of a run.

    Attributes:
        dtype: ``"float64"`` or ``"float32"``.
        solver: equilibrium minimiser: ``"newton"`` (NewtonCG), ``"lbfgs"`` or ``"fire"``.
        tol: equilibrium tolerance on max |force|, |torque| (F0, F0·d0).
        max_iter: iteration cap of the solver.
        dt_cap: cap on each waiting time Δt, model time units (1/B = 10 min); ``None`` =
            no cap (the paper's scheme). Written ``dt_cap = "none"`` or left out in files.
        leap_tau: leap size for approximate event leaping, model time units; 0 = exact
            event-by-event simulation. Kept on the scene only (not on ``SimConfig``).
        cell_capacity: particles per grid cell of the neighbour search.
        per_sector: witnesses per angular sector of the neighbour search.
        skin: witness-list rebuild distance, d0.
    """

    dtype: str = "float64"
    solver: str = "newton"
    tol: float = DEFAULT_TOL["float64"]
    max_iter: int = NewtonCG().max_iter
    dt_cap: float | None = None
    leap_tau: float = 0.0
    cell_capacity: int = _SC.cell_capacity
    per_sector: int = _SC.per_sector
    skin: float = _SC.skin


class KymographLine(NamedTuple):
    """A line along which particle density is recorded for a kymograph (all in d0).

    Attributes:
        origin: (x, y) start point, d0, inside the box.
        direction: (dx, dy) direction (any non-zero length; normalised when used).
        length: line length, d0; the end point must lie inside the box.
        band_width: full width of the band across the line whose particles count, d0.
        bin_width: bin width along the line, d0.

    The fields are the keyword arguments of :func:`jaxnodule._kymograph.line_density`
    and ``particle_kymograph``: ``particle_kymograph(frames, **line._asdict())``.
    """

    origin: tuple[float, float]
    direction: tuple[float, float]
    length: float
    band_width: float = 1.0
    bin_width: float = 1.0


class Output(NamedTuple):
    """What a run saves.

    Attributes:
        frame_interval_min: time between saved frames, minutes (10 = one time unit).
        t_end_h: end time, hours.
        snapshots_h: times (h) of figure snapshots; each must be a saved frame time.
        kymograph_lines: lines for kymographs (see :class:`KymographLine`).
        summaries: observables to summarise, names from :data:`SUMMARIES`.
        s_bin: bin size of the density S, d0.
    """

    frame_interval_min: float = 10.0
    t_end_h: float = 16.0
    snapshots_h: tuple[float, ...] = ()
    kymograph_lines: tuple[KymographLine, ...] = ()
    summaries: tuple[str, ...] = ("S", "n_links")
    s_bin: float = _SC.s_bin


class ScheduleStep(NamedTuple):
    """Parameters overridden on ``t_start_h <= t < t_end_h`` (hours), restored after.

    Attributes:
        t_start_h: start of the step, h.
        t_end_h: end of the step, h (may lie past the run's end).
        overrides: ``(name, value)`` pairs of :class:`jaxnodule.Params` fields, in field
            order.
    """

    t_start_h: float
    t_end_h: float
    overrides: tuple[tuple[str, float], ...]


class Scan(NamedTuple):
    """A one-dimensional scan: the i-th run uses the i-th value of every listed parameter.

    Attributes:
        values: ``(name, values)`` pairs; all value tuples have the same length (zipped,
            not a product).
        tied: parameters that take the value of the (single) scanned parameter, e.g.
            ``("beta",)`` so that β follows α.
    """

    values: tuple[tuple[str, tuple[float, ...]], ...]
    tied: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of runs (per seed) of the scan."""
        return len(self.values[0][1])


class Scene(NamedTuple):
    """An immutable, validated description of a run.

    Attributes:
        name: short identifier (letters, digits, ``_.-``).
        description: free text.
        n: number of particles N.
        box: side length L of the square, d0.
        mechanisms: switches (:class:`jaxnodule.Mechanisms`).
        params: base physical parameters (:class:`jaxnodule.Params`, Python floats).
        numerics: :class:`Numerics`.
        schedule: :class:`ScheduleStep` s, sorted by start, not overlapping.
        output: :class:`Output`.
        seeds: seeds of the independent runs.
        scan: optional :class:`Scan`; :func:`expand_scan` turns it into plain scenes.
    """

    name: str = "scene"
    description: str = ""
    n: int = 400
    box: float = 20.0
    mechanisms: Mechanisms = Mechanisms()
    params: Params = Params()
    numerics: Numerics = Numerics()
    schedule: tuple[ScheduleStep, ...] = ()
    output: Output = Output()
    seeds: tuple[int, ...] = (0,)
    scan: Scan | None = None


# --------------------------------------------------------------------------- type helpers

_MISSING = object()


def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return "date/time"


def _show(v: Any) -> str:
    """A value as it would be written in TOML, shortened for messages."""
    if isinstance(v, bool):
        text = "true" if v else "false"
    elif isinstance(v, float):
        text = "nan" if math.isnan(v) else ("inf" if v == math.inf else repr(v))
        text = "-inf" if v == -math.inf else text
    elif isinstance(v, str):
        text = _toml_string(v)
    elif isinstance(v, int):
        text = str(v) if abs(v) < 10**30 else f"{str(v)[:12]}...({len(str(abs(v)))} digits)"
    else:
        text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _suggest(key: Any, known) -> str:
    """``"; did you mean 'X'?"`` for the closest known name (case-insensitive), or ``""``."""
    lower = {str(k).lower(): str(k) for k in known}
    close = difflib.get_close_matches(str(key).lower(), list(lower), n=1, cutoff=0.6)
    return f"; did you mean '{lower[close[0]]}'?" if close else ""


def _check_keys(data: dict, where: str, known) -> None:
    for key in data:
        if key not in known:
            raise SceneError(
                f"unknown key '{key}' in {where}{_suggest(key, known)} "
                f"(known keys: {', '.join(known)})"
            )


def _table(data: dict, key: str, where: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise SceneError(
            f"{where} must be a table, got {_type_name(value)} {_show(value)}; "
            f"write it as a [{key}] section"
        )
    return value


def _bool(data: dict, where: str, key: str, default: Any = _MISSING) -> bool:
    v = data.get(key, default)
    if v is _MISSING:
        raise SceneError(f"{where} {key} is missing: give true or false")
    if not isinstance(v, bool):
        raise SceneError(
            f"{where} {key} = {_show(v)}: must be a boolean (true or false), got {_type_name(v)}"
        )
    return v


def _int(
    data: dict, where: str, key: str, default: Any = _MISSING, lo: int = 0, hi: int = 2**62
) -> int:
    v = data.get(key, default)
    if v is _MISSING:
        raise SceneError(f"{where} {key} is missing: give an integer in [{lo}, {hi}]")
    if isinstance(v, bool) or not isinstance(v, int):
        raise SceneError(f"{where} {key} = {_show(v)}: must be an integer, got {_type_name(v)}")
    if not lo <= v <= hi:
        raise SceneError(f"{where} {key} = {_show(v)}: must be an integer in [{lo}, {hi}]")
    return v


def _as_float(v: Any, what: str) -> float:
    """``v`` as a finite float (ints accepted, bools refused); ``what`` prefixes errors."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{what} = {_show(v)}: must be a number, got {_type_name(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise SceneError(f"{what} = {_show(v)}: is too large for a float") from None
    if not math.isfinite(x):
        raise SceneError(f"{what} = {_show(v)}: must be finite (NaN and inf are refused)")
    return x


def _float(
    data: dict,
    where: str,
    key: str,
    default: Any = _MISSING,
    *,
    lo: float | None = None,
    lo_incl: bool = True,
    units: str = "",
) -> float:
    v = data.get(key, default)
    if v is _MISSING:
        raise SceneError(f"{where} {key} is missing: give a number ({units})")
    x = _as_float(v, f"{where} {key}")
    if lo is not None and (x < lo if lo_incl else x <= lo):
        rel = ">=" if lo_incl else ">"
        raise SceneError(f"{where} {key} = {_show(v)}: must be {rel} {lo:g} ({units})")
    return x


def _str(data: dict, where: str, key: str, default: Any = _MISSING) -> str:
    v = data.get(key, default)
    if v is _MISSING:
        raise SceneError(f"{where} {key} is missing: give a string")
    if not isinstance(v, str):
        raise SceneError(f"{where} {key} = {_show(v)}: must be a string, got {_type_name(v)}")
    return v


def _choice(data: dict, where: str, key: str, choices, default: str) -> str:
    v = _str(data, where, key, default)
    if v not in choices:
        raise SceneError(
            f"{where} {key} = {_show(v)}: must be one of {', '.join(map(repr, choices))}"
            f"{_suggest(v, choices)}"
        )
    return v


def _list(data: dict, where: str, key: str, example: str) -> list | None:
    v = data.get(key, _MISSING)
    if v is _MISSING:
        return None
    if not isinstance(v, list):
        raise SceneError(
            f"{where} {key} = {_show(v)}: must be an array, got {_type_name(v)}; e.g. {example}"
        )
    return v


def _param_value(where: str, name: str, v: Any, key: str | None = None) -> float:
    """One value of Params field ``name`` (shown as ``key``) checked against its range."""
    key = name if key is None else key
    x = _as_float(v, f"{where} {key}")
    lo, inclusive, what = _RANGES.get(name, (None, True, ""))
    if lo is not None and (x < lo if inclusive else x <= lo):
        rel = ">=" if inclusive else ">"
        raise SceneError(f"{where} {key} = {_show(v)}: must be {rel} {lo:g} (units: {what})")
    return x


def _validated(params: Params, where: str) -> Params:
    try:
        return validate_params(params)
    except ValueError as exc:
        raise SceneError(f"{where}: {exc}") from None


def _on_grid(t_h: float, frame_min: float) -> bool:
    x = t_h * 60.0 / frame_min
    if not math.isfinite(x):
        return False
    return abs(x - round(x)) <= 1e-9 * max(1.0, abs(x))


# --------------------------------------------------------------------------- tables


def _parse_scene_table(data: dict, default_name: str):
    where = "[scene]"
    _check_keys(data, where, ("name", "description", "seeds", "model"))
    model = data.get("model", "particle")
    if model != "particle":
        raise SceneError(
            f"{where} model = {_show(model)}: use 'particle' (the 2D cell model, default) or "
            "'continuum' (the 1D Maxwell-fluid dispersion check)"
        )
    name = _str(data, where, "name", default_name)
    if not _NAME_RE.match(name):
        raise SceneError(
            f"{where} name = {_show(name)}: must be 1-100 characters of letters, digits, "
            "'_', '.' or '-', starting with a letter or digit"
        )
    description = _str(data, where, "description", "")
    raw = _list(data, where, "seeds", "seeds = [0, 1, 2, 3]")
    if raw is None:
        seeds = (0,)
    else:
        if not raw:
            raise SceneError(f"{where} seeds = []: give at least one seed, e.g. seeds = [0]")
        seeds = tuple(_int({"seeds": s}, where, "seeds", lo=0, hi=_SEED_LIMIT) for s in raw)
        if len(set(seeds)) != len(seeds):
            dup = sorted({s for s in seeds if seeds.count(s) > 1})
            raise SceneError(f"{where} seeds = {_show(raw)}: seed(s) {dup} repeated")
    return name, description, seeds


def _parse_size(data: dict) -> tuple[int | None, float | None, float | None]:
    where = "[size]"
    _check_keys(data, where, ("n", "box", "density"))
    if not data:
        return Scene().n, Scene().box, None
    given = [k for k in ("n", "box", "density") if k in data]
    if len(given) != 2:
        raise SceneError(
            f"{where} gives {', '.join(given) or 'nothing'}: give exactly two of n (cells), "
            "box (d0) and density (cells per d0^2), e.g. n = 400 and box = 20.0"
        )
    n = _int(data, where, "n", lo=3, hi=_N_LIMIT) if "n" in data else None
    box = _float(data, where, "box", lo=0.0, lo_incl=False, units="d0") if "box" in data else None
    density = None
    if "density" in data:
        density = _float(data, where, "density", lo=0.0, lo_incl=False, units="cells per d0^2")
    if n is None:
        n_float = density * box * box
        if not n_float <= _N_LIMIT:
            raise SceneError(
                f"{where} density = {density!r}, box = {box!r}: gives N = {n_float:.4g} "
                f"cells, more than the limit {_N_LIMIT}"
            )
        n = int(round(n_float))
        if n < 3:
            raise SceneError(
                f"{where} density = {density!r}, box = {box!r}: gives N = {n} cells; "
                "need N >= 3 (raise density or box)"
            )
    elif box is None:
        box = math.sqrt(n / density)
        if not (math.isfinite(box) and box > 0):
            raise SceneError(
                f"{where} n = {n}, density = {density!r}: gives box = {box!r} d0; "
                "use a density that gives a finite, positive box"
            )
    return n, box, density


def _parse_mechanisms(data: dict) -> Mechanisms:
    where = "[mechanisms]"
    _check_keys(data, where, Mechanisms._fields)
    defaults = Mechanisms()
    return Mechanisms(**{k: _bool(data, where, k, getattr(defaults, k)) for k in data})


def _parse_parameters(data: dict) -> Params:
    where = "[parameters]"
    _check_keys(data, where, Params._fields)
    values = {k: _param_value(where, k, v) for k, v in data.items()}
    params = Params(**{k: float(v) for k, v in Params()._asdict().items()})._replace(**values)
    return _validated(params, where)


def _parse_numerics(data: dict) -> Numerics:
    where = "[numerics]"
    _check_keys(data, where, Numerics._fields)
    dtype = _choice(data, where, "dtype", ("float64", "float32"), "float64")
    solver = _choice(data, where, "solver", tuple(SOLVERS), "newton")
    tol = _float(data, where, "tol", DEFAULT_TOL[dtype], lo=0.0, lo_incl=False, units="F0")
    if dtype == "float32" and tol < FLOAT32_MIN_TOL:
        raise SceneError(
            f"{where} tol = {_show(tol)}: too small for dtype = 'float32' (round-off in the "
            f"forces is ~1e-4 F0); use tol >= {FLOAT32_MIN_TOL:g}, e.g. "
            f"{DEFAULT_TOL['float32']:g}, or dtype = 'float64'"
        )
    max_iter = _int(data, where, "max_iter", SOLVERS[solver]().max_iter, lo=1, hi=10**7)
    raw_cap = data.get("dt_cap", "none")
    if raw_cap == "none" and isinstance(raw_cap, str):
        dt_cap = None
    elif isinstance(raw_cap, str):
        raise SceneError(
            f"{where} dt_cap = {_show(raw_cap)}: must be a number > 0 (time units of "
            '1/B = 10 min) or "none" for no cap'
        )
    else:
        dt_cap = _float(data, where, "dt_cap", lo=0.0, lo_incl=False, units="time units 1/B")
    leap_tau = _float(data, where, "leap_tau", 0.0, lo=0.0, units="time units 1/B; 0 = exact")
    return Numerics(
        dtype=dtype,
        solver=solver,
        tol=tol,
        max_iter=max_iter,
        dt_cap=dt_cap,
        leap_tau=leap_tau,
        cell_capacity=_int(data, where, "cell_capacity", _SC.cell_capacity, lo=1, hi=4096),
        per_sector=_int(data, where, "per_sector", _SC.per_sector, lo=1, hi=64),
        skin=_float(data, where, "skin", _SC.skin, lo=0.0, lo_incl=False, units="d0"),
    )


def _point(v: Any, what: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise SceneError(f"{what} = {_show(v)}: must be an array of two numbers [x, y] (d0)")
    return (_as_float(v[0], f"{what}[0]"), _as_float(v[1], f"{what}[1]"))


def _parse_kymograph(data: Any, i: int, box: float) -> KymographLine:
    where = f"[[output.kymograph_lines]] #{i + 1}"
    if not isinstance(data, dict):
        raise SceneError(
            f"{where}: must be a table with origin, direction, length, band_width, bin_width; "
            f"got {_type_name(data)} {_show(data)}"
        )
    _check_keys(data, where, KymographLine._fields)
    for key in ("origin", "direction", "length"):
        if key not in data:
            raise SceneError(f"{where} {key} is missing (known keys: origin, direction, ...)")
    origin = _point(data["origin"], f"{where} origin")
    direction = _point(data["direction"], f"{where} direction")
    length = _float(data, where, "length", lo=0.0, lo_incl=False, units="d0")
    band = _float(data, where, "band_width", 1.0, lo=0.0, lo_incl=False, units="d0")
    bin_width = _float(data, where, "bin_width", 1.0, lo=0.0, lo_incl=False, units="d0")
    if bin_width > length:
        raise SceneError(f"{where} bin_width = {bin_width!r}: must be <= length = {length!r} d0")
    norm = math.hypot(*direction)
    if not (norm > 0 and math.isfinite(norm)):
        raise SceneError(f"{where} direction = {list(direction)}: must be a non-zero vector")
    end = (origin[0] + length * direction[0] / norm, origin[1] + length * direction[1] / norm)
    slack = 1e-9 * box
    for label, p in (("origin", origin), ("end point", end)):
        if not all(-slack <= c <= box + slack for c in p):
            raise SceneError(
                f"{where}: the {label} ({p[0]:.4g}, {p[1]:.4g}) lies outside the box "
                f"[0, {box:g}]^2 d0; shorten length or move origin"
            )
    return KymographLine(origin, direction, length, band, bin_width)


def _parse_output(data: dict, box: float) -> Output:
    where = "[output]"
    _check_keys(data, where, Output._fields)
    frame = _float(data, where, "frame_interval_min", 10.0, lo=0.0, lo_incl=False, units="minutes")
    t_end = _float(data, where, "t_end_h", 16.0, lo=0.0, units="hours")
    if not t_end * 60.0 / frame <= _FRAME_LIMIT:
        raise SceneError(
            f"{where} t_end_h = {t_end!r}, frame_interval_min = {frame!r}: more than "
            f"{_FRAME_LIMIT} frames; raise frame_interval_min or lower t_end_h"
        )
    raw = _list(data, where, "snapshots_h", "snapshots_h = [2.5, 7.5, 13, 16]") or []
    snaps = tuple(_as_float(v, f"{where} snapshots_h[{i}]") for i, v in enumerate(raw))
    for i, t in enumerate(snaps):
        if not 0.0 <= t <= t_end:
            raise SceneError(
                f"{where} snapshots_h[{i}] = {t!r}: must lie in [0, t_end_h = {t_end!r}] hours"
            )
        if not _on_grid(t, frame):
            raise SceneError(
                f"{where} snapshots_h[{i}] = {t!r}: is not a saved frame time; it must be a "
                f"multiple of frame_interval_min = {frame!r} minutes"
            )
        if i and t <= snaps[i - 1]:
            raise SceneError(f"{where} snapshots_h = {_show(raw)}: must be strictly increasing")
    kymo_raw = _list(data, where, "kymograph_lines", "[[output.kymograph_lines]]") or []
    kymo = tuple(_parse_kymograph(k, i, box) for i, k in enumerate(kymo_raw))
    raw_s = _list(data, where, "summaries", 'summaries = ["S", "n_links"]')
    summaries = Output().summaries if raw_s is None else tuple(raw_s)
    for i, s in enumerate(summaries):
        if not isinstance(s, str) or s not in SUMMARIES:
            raise SceneError(
                f"{where} summaries[{i}] = {_show(s)}: must be one of "
                f"{', '.join(map(repr, SUMMARIES))}{_suggest(s, SUMMARIES)}"
            )
    if len(set(summaries)) != len(summaries):
        raise SceneError(f"{where} summaries = {_show(raw_s)}: names must not repeat")
    s_bin = _float(data, where, "s_bin", _SC.s_bin, lo=0.0, lo_incl=False, units="d0")
    if s_bin > box:
        raise SceneError(f"{where} s_bin = {s_bin!r}: must be <= box = {box!r} d0")
    return Output(
        frame_interval_min=frame,
        t_end_h=t_end,
        snapshots_h=snaps,
        kymograph_lines=kymo,
        summaries=summaries,
        s_bin=s_bin,
    )


def _parse_schedule(data: dict, output: Output) -> tuple[ScheduleStep, ...]:
    _check_keys(data, "[schedule]", ("step",))
    raw = data.get("step", [])
    if not isinstance(raw, list):
        raise SceneError(
            f"[schedule] step = {_show(raw)}: must be an array of tables; write each step "
            "as a [[schedule.step]] section (double brackets)"
        )
    known = ("start_h", "end_h", *Params._fields)
    frame = output.frame_interval_min
    steps = []
    for i, st in enumerate(raw):
        where = f"[[schedule.step]] #{i + 1}"
        if not isinstance(st, dict):
            raise SceneError(f"{where}: must be a table, got {_type_name(st)} {_show(st)}")
        _check_keys(st, where, known)
        t0 = _float(st, where, "start_h", lo=0.0, units="hours")
        t1 = _float(st, where, "end_h", units="hours")
        if not t1 > t0:
            raise SceneError(
                f"{where} end_h = {t1!r}: must be > start_h = {t0!r} (a step lasts end_h - "
                "start_h hours)"
            )
        if t0 >= output.t_end_h:
            raise SceneError(
                f"{where} start_h = {t0!r}: is at or after [output] t_end_h = "
                f"{output.t_end_h!r}, so the step would never apply"
            )
        for key, t in (("start_h", t0), ("end_h", t1)):
            if not _on_grid(t, frame):
                raise SceneError(
                    f"{where} {key} = {t!r}: must be a multiple of [output] "
                    f"frame_interval_min = {frame!r} minutes, so that the run splits into "
                    "whole frames"
                )
        names = [k for k in Params._fields if k in st]
        if not names:
            raise SceneError(
                f"{where}: no parameter overrides; add e.g. F_star = 0.5 (any Params field)"
            )
        for name in names:
            if name in INIT_ONLY:
                raise SceneError(
                    f"{where} {name}: cannot be scheduled, it only shapes the initial "
                    "condition; set it in [parameters]"
                )
        overrides = tuple((k, _param_value(where, k, st[k])) for k in names)
        steps.append((t0, i, ScheduleStep(t0, t1, overrides)))
    steps.sort()
    for (_, ia, a), (_, ib, b) in pairwise(steps):
        if b.t_start_h < a.t_end_h:
            raise SceneError(
                f"[[schedule.step]] #{ia + 1} ({a.t_start_h!r}-{a.t_end_h!r} h) and "
                f"#{ib + 1} ({b.t_start_h!r}-{b.t_end_h!r} h) overlap; steps must not "
                "overlap (one may start where another ends)"
            )
    return tuple(s for _, _, s in steps)


def _parse_scan(data: dict) -> Scan | None:
    where = "[scan]"
    if not data:
        return None
    known = (*Params._fields, "tied")
    _check_keys(data, where, known)
    values = []
    for name in Params._fields:
        if name not in data:
            continue
        raw = data[name]
        if not isinstance(raw, list) or not raw:
            raise SceneError(
                f"{where} {name} = {_show(raw)}: must be a non-empty array of values, "
                f"e.g. {name} = [4, 2, 1, 0.5]"
            )
        vals = tuple(_param_value(where, name, v, f"{name}[{i}]") for i, v in enumerate(raw))
        if len(set(vals)) != len(vals):
            raise SceneError(f"{where} {name} = {_show(raw)}: values must not repeat")
        values.append((name, vals))
    if not values:
        raise SceneError(f"{where}: scans no parameter; add e.g. F_star = [4, 2, 1, 0.5]")
    lengths = {name: len(v) for name, v in values}
    if len(set(lengths.values())) != 1:
        raise SceneError(
            f"{where}: the value lists have different lengths {lengths}; several scanned "
            "parameters are zipped, so give them equal-length lists"
        )
    raw_tied = _list(data, where, "tied", 'tied = ["beta"]') or []
    tied = []
    scanned = [name for name, _ in values]
    for i, t in enumerate(raw_tied):
        if not isinstance(t, str) or t not in Params._fields:
            raise SceneError(
                f"{where} tied[{i}] = {_show(t)}: must be a Params field name"
                f"{_suggest(t, Params._fields)}"
            )
        if t in scanned or t in tied:
            raise SceneError(f"{where} tied[{i}] = {_show(t)}: is already scanned or tied")
        tied.append(t)
    if tied and len(values) != 1:
        raise SceneError(
            f"{where} tied = {_show(raw_tied)}: needs exactly one scanned parameter (tied "
            f"ones follow it), got {len(values)}; list the others as equal-length arrays"
        )
    return Scan(values=tuple(values), tied=tuple(tied))


def _scan_points(params: Params, scan: Scan | None) -> list[tuple[str, Params]]:
    if scan is None:
        return [("", params)]
    points = []
    for i in range(scan.size):
        sub = {name: vals[i] for name, vals in scan.values}
        for t in scan.tied:
            sub[t] = scan.values[0][1][i]
        label = ",".join(f"{k}={v:g}" for k, v in sub.items())
        points.append((label, params._replace(**sub)))
    return points


def _check_packing(n: int, box: float, params: Params, where: str) -> None:
    d_min = params.d_min
    coverage = n * math.pi * (d_min * d_min) / 4.0 / (box * box)
    if coverage > RSA_JAMMING_COVERAGE:
        n_max = int(RSA_JAMMING_COVERAGE * box * box / (math.pi * d_min * d_min / 4.0))
        fix = (
            f"use n <= {n_max}, a larger box or a smaller d_min"
            if n_max >= 3
            else "the box holds fewer than 3 cells; use a larger box or a smaller d_min"
        )
        raise SceneError(
            f"[size] n = {n}, box = {box!r} d0{where}: packing density "
            f"n*pi*d_min^2/4/box^2 = {coverage:.4g} with d_min = {d_min!r} d0 exceeds the "
            f"RSA jamming limit {RSA_JAMMING_COVERAGE}; N_max = {n_max} ({fix})"
        )
    if not box > 2.0 * params.fixed_band:
        raise SceneError(
            f"[size] box = {box!r} d0{where}: must exceed 2 * fixed_band = "
            f"{2.0 * params.fixed_band!r} d0, or every particle is fixed"
        )


def _from_dict(data: dict, default_name: str) -> Scene:
    for key, value in data.items():
        if key not in _TABLES:
            kind = "table" if isinstance(value, dict) else "top-level key"
            shown = f"[{key}]" if isinstance(value, dict) else f"'{key}'"
            raise SceneError(
                f"unknown {kind} {shown}{_suggest(key, _TABLES)}; scene files hold only the "
                f"tables {', '.join(f'[{t}]' for t in _TABLES)}"
            )
    tables = {t: _table(data, t, f"[{t}]") for t in _TABLES}
    name, description, seeds = _parse_scene_table(tables["scene"], default_name)
    n, box, _ = _parse_size(tables["size"])
    mechanisms = _parse_mechanisms(tables["mechanisms"])
    params = _parse_parameters(tables["parameters"])
    _check_packing(n, box, params, "")
    numerics = _parse_numerics(tables["numerics"])
    output = _parse_output(tables["output"], box)
    schedule = _parse_schedule(tables["schedule"], output)
    scan = _parse_scan(tables["scan"])
    scene = Scene(
        name=name,
        description=description,
        n=n,
        box=box,
        mechanisms=mechanisms,
        params=params,
        numerics=numerics,
        schedule=schedule,
        output=output,
        seeds=seeds,
        scan=scan,
    )
    for label, p in _scan_points(params, scan):
        at = f" (at [scan] {label})" if label else ""
        _validated(p, f"[scan] {label}" if label else "[parameters]")
        _check_packing(n, box, p, at)
        for step_no, step in enumerate(schedule):
            _validated(
                p._replace(**dict(step.overrides)),
                f"[[schedule.step]] #{step_no + 1} ({step.t_start_h!r}-{step.t_end_h!r} h){at}",
            )
    return scene


# --------------------------------------------------------------------------- public API


def loads_scene(text: str, *, source: str | None = None, default_name: str = "scene") -> Scene:
    """Parse and validate a scene from TOML text.

    Args:
        text: the TOML document.
        source: shown before error messages (e.g. the file name); ``None`` shows nothing.
        default_name: the scene name when ``[scene] name`` is absent.

    Returns:
        The validated :class:`Scene`.

    Raises:
        SceneError: for invalid TOML or any invalid value (message names table and key).
    """
    prefix = f"{source}: " if source else ""
    if tomllib is None:  # pragma: no cover - Python 3.10 without tomli
        raise SceneError("reading scene files needs Python >= 3.11 or the 'tomli' package")
    if not isinstance(text, str):
        raise SceneError(f"{prefix}scene text must be a str, got {type(text).__name__}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{prefix}invalid TOML: {exc}") from None
    except RecursionError:
        raise SceneError(f"{prefix}invalid TOML: nested too deeply") from None
    try:
        model = (
            data.get("scene", {}).get("model", "particle")
            if isinstance(data.get("scene", {}), dict)
            else "particle"
        )
        if model == "continuum":
            from ._continuum_scene import continuum_scene_from_dict

            return continuum_scene_from_dict(data, default_name)
        return _from_dict(data, default_name)
    except SceneError as exc:
        if not prefix:
            raise
        raise SceneError(f"{prefix}{exc}") from None


def _scene_dir():
    return resources.files("jaxnodule").joinpath("scenes")


def _builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in _scene_dir().iterdir() if p.name.endswith(".toml"))


def load_scene(path_or_name: str | os.PathLike) -> Scene:
    """Load a scene from a ``.toml`` file or by the name of a built-in scene.

    Args:
        path_or_name: a path to an existing file (or any string ending in ``.toml``), or
            the name of a built-in scene in ``jaxnodule/scenes`` (see :func:`list_scenes`).

    Returns:
        The validated :class:`Scene`; its name defaults to the file's stem.

    Raises:
        SceneError: if the file or built-in does not exist or is invalid.
    """
    text_path = os.fspath(path_or_name)
    is_path = (
        isinstance(path_or_name, os.PathLike)
        or text_path.endswith(".toml")
        or os.sep in text_path
        or os.path.isfile(text_path)
    )
    if is_path:
        try:
            with open(text_path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            raise SceneError(f"scene file {text_path!r} does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"cannot read scene file {text_path!r}: {exc}") from None
        stem = os.path.splitext(os.path.basename(text_path))[0]
        default = stem if _NAME_RE.match(stem) else "scene"
        return loads_scene(text, source=text_path, default_name=default)
    names = _builtin_names()
    if text_path not in names:
        raise SceneError(
            f"no scene file or built-in scene named {text_path!r}{_suggest(text_path, names)} "
            f"(built-in scenes: {', '.join(names)}; a file path must end in .toml)"
        )
    text = _scene_dir().joinpath(f"{text_path}.toml").read_text(encoding="utf-8")
    return loads_scene(text, source=f"built-in scene {text_path!r}", default_name=text_path)


def list_scenes() -> list[tuple[str, str]]:
    """``(name, description)`` of every built-in scene, sorted by name."""
    out = []
    for name in _builtin_names():
        scene = load_scene(name)
        out.append((scene.name, scene.description))
    return out


def validate_scene(scene: Scene) -> Scene:
    """Validate a scene built in Python (e.g. with ``_replace``) by the file rules.

    Returns:
        The normalised scene (ints in float fields become floats, steps sorted).

    Raises:
        SceneError: naming the first invalid table and key.
    """
    return loads_scene(scene_to_toml(scene), default_name=scene.name)


def params_at(scene: Scene, t_h: float) -> Params:
    """The parameters in force at time ``t_h`` (hours) after applying the schedule.

    A step overrides its parameters on ``start_h <= t < end_h``; outside every step the base
    ``scene.params`` hold. A scan is not applied: call this on the scenes of
    :func:`expand_scan`.
    """
    for step in scene.schedule:
        if step.t_start_h <= t_h < step.t_end_h:
            return scene.params._replace(**dict(step.overrides))
    return scene.params


def schedule_breakpoints(scene: Scene) -> list[float]:
    """Sorted times (h) in (0, t_end_h) at which the parameters in force change.

    Steps that end where an identical one starts give no breakpoint. Together with 0 and
    ``t_end_h`` they split the run into constant-parameter segments
    (:func:`schedule_segments`). Every breakpoint is a multiple of the frame interval.
    """
    t_end = scene.output.t_end_h
    times = sorted({t for s in scene.schedule for t in (s.t_start_h, s.t_end_h)})
    out = []
    for t in times:
        if 0.0 < t < t_end and params_at(scene, t) != _params_before(scene, t):
            out.append(t)
    return out


def _params_before(scene: Scene, t_h: float) -> Params:
    for step in scene.schedule:
        if step.t_start_h < t_h <= step.t_end_h:
            return scene.params._replace(**dict(step.overrides))
    return scene.params


def schedule_segments(scene: Scene) -> list[tuple[float, float, Params]]:
    """``(t0_h, t1_h, params)`` segments covering [0, t_end_h] with constant parameters."""
    edges = [0.0, *schedule_breakpoints(scene), scene.output.t_end_h]
    return [(a, b, params_at(scene, a)) for a, b in pairwise(edges)]


def expand_scan(scene: Scene) -> list[tuple[str, Scene]]:
    """The runs of a scan as ``(label, scene)`` with the scanned values substituted.

    Labels are ``"F_star=4"`` (tied parameters included, e.g. ``"alpha=0.3,beta=0.3"``);
    the scenes have ``scan=None``. A scene without a scan gives ``[("", scene)]``.
    """
    return [
        (label, scene._replace(params=p, scan=None))
        for label, p in _scan_points(scene.params, scene.scan)
    ]


def sim_config(scene: Scene) -> SimConfig:
    """The :class:`jaxnodule.SimConfig` of a scene.

    ``save_every`` = frame_interval_min / 10 time units; the solver is built from
    ``numerics`` (tol, max_iter); ``grid_cell`` is the default 3 d0, raised to 1.5 d_max
    if any scanned or scheduled d_max needs it. ``numerics.leap_tau`` is not passed.
    """
    num = scene.numerics
    d_max = max(
        p._replace(**dict(s.overrides)).d_max if s is not None else p.d_max
        for _, p in _scan_points(scene.params, scene.scan)
        for s in (None, *scene.schedule)
    )
    return SimConfig(
        box=scene.box,
        mechanisms=scene.mechanisms,
        solver=SOLVERS[num.solver](tol=num.tol, max_iter=num.max_iter),
        dt_cap=num.dt_cap,
        save_every=scene.output.frame_interval_min / TIME_UNIT_MIN,
        cell_capacity=num.cell_capacity,
        per_sector=num.per_sector,
        s_bin=scene.output.s_bin,
        grid_cell=max(_SC.grid_cell, 1.5 * float(d_max)),
        skin=num.skin,
    )


def t_end_units(scene: Scene) -> float:
    """The run's end time in model time units (1/B = 10 min)."""
    return scene.output.t_end_h * PER_HOUR


# --------------------------------------------------------------------------- writer


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v: Any) -> str:
    """One TOML value (inline tables for dicts); floats round-trip exactly via repr."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_\-]+", k) else _toml_string(k)


def scene_to_toml(scene: Scene) -> str:
    """Write a scene as a complete TOML document (every value explicit).

    ``load_scene``/``loads_scene`` of the result gives back an equal scene. Every
    parameter and switch is written, so the file does not depend on future defaults.
    """
    from ._continuum_scene import ContinuumScene, continuum_scene_to_toml

    if isinstance(scene, ContinuumScene):
        return continuum_scene_to_toml(scene)
    lines = [f"# jaxnodule scene {scene.name!r}, written by jaxnodule.scene_to_toml", ""]

    def table(header: str, items: dict) -> None:
        lines.append(header)
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in items.items())
        lines.append("")

    table(
        "[scene]",
        {"name": scene.name, "description": scene.description, "seeds": list(scene.seeds)},
    )
    table("[size]", {"n": scene.n, "box": float(scene.box)})
    table("[mechanisms]", {k: bool(v) for k, v in scene.mechanisms._asdict().items()})
    table("[parameters]", {k: float(v) for k, v in scene.params._asdict().items()})
    num = scene.numerics._asdict()
    num["dt_cap"] = "none" if num["dt_cap"] is None else num["dt_cap"]
    table("[numerics]", num)
    out = scene.output
    table(
        "[output]",
        {
            "frame_interval_min": float(out.frame_interval_min),
            "t_end_h": float(out.t_end_h),
            "snapshots_h": [float(t) for t in out.snapshots_h],
            "summaries": list(out.summaries),
            "s_bin": float(out.s_bin),
        },
    )
    for k in out.kymograph_lines:
        table(
            "[[output.kymograph_lines]]",
            {
                "origin": [float(c) for c in k.origin],
                "direction": [float(c) for c in k.direction],
                "length": float(k.length),
                "band_width": float(k.band_width),
                "bin_width": float(k.bin_width),
            },
        )
    for s in scene.schedule:
        table(
            "[[schedule.step]]",
            {
                "start_h": float(s.t_start_h),
                "end_h": float(s.t_end_h),
                **{k: float(v) for k, v in s.overrides},
            },
        )
    if scene.scan is not None:
        items: dict[str, Any] = {k: [float(x) for x in v] for k, v in scene.scan.values}
        if scene.scan.tied:
            items["tied"] = list(scene.scan.tied)
        table("[scan]", items)
    return "\n".join(lines)
