"""Particle scene files: the tables of a parsed TOML document checked into a :class:`Scene`.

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
The value checks themselves are shared with continuum scenes (:mod:`._toml`); this module
holds the particle rules: parameter ranges, the size, the frame grid, schedule and scan
consistency, and the packing limit, checked at every scan point and schedule step.
"""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

from .._core import (
    PARAM_RANGES,
    RSA_JAMMING_COVERAGE,
    Mechanisms,
    Params,
    validate_params,
)
from .._errors import SceneError
from ._particle import (
    DEFAULT_TOL,
    FLOAT32_MIN_TOL,
    INIT_ONLY,
    SIM_DEFAULTS,
    SOLVERS,
    SUMMARIES,
    KymographLine,
    Numerics,
    Output,
    Scan,
    Scene,
    ScheduleStep,
)
from ._scan import scan_points
from ._toml import (
    as_float,
    as_int,
    check_keys,
    float_in,
    get_bool,
    get_choice,
    get_float,
    get_int,
    get_list,
    get_str,
    scene_name,
    show,
    split_tables,
    suggest,
    type_name,
)

__all__ = ["particle_scene_from_dict"]

_N_LIMIT = 10_000_000
_FRAME_LIMIT = 1_000_000
_SEED_LIMIT = 2**31 - 1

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


# --------------------------------------------------------------------------- value rules


def _param_value(where: str, name: str, v: Any, key: str | None = None) -> float:
    """One value of Params field ``name`` (shown as ``key``) checked against its range."""
    key = name if key is None else key
    lo, inclusive, what = PARAM_RANGES.get(name, (None, True, ""))
    return float_in(v, f"{where} {key}", lo=lo, lo_incl=inclusive, units=f"units: {what}")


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
    check_keys(data, where, ("name", "description", "seeds", "model"))
    model = data.get("model", "particle")
    if model != "particle":
        raise SceneError(
            f"{where} model = {show(model)}: use 'particle' (the 2D cell model, default) or "
            "'continuum' (the 1D Maxwell-fluid dispersion check)"
        )
    name = scene_name(data, where, default_name)
    description = get_str(data, where, "description", "")
    raw = get_list(data, where, "seeds", "seeds = [0, 1, 2, 3]")
    if raw is None:
        seeds = (0,)
    else:
        if not raw:
            raise SceneError(f"{where} seeds = []: give at least one seed, e.g. seeds = [0]")
        seeds = tuple(as_int(s, f"{where} seeds", lo=0, hi=_SEED_LIMIT) for s in raw)
        if len(set(seeds)) != len(seeds):
            dup = sorted({s for s in seeds if seeds.count(s) > 1})
            raise SceneError(f"{where} seeds = {show(raw)}: seed(s) {dup} repeated")
    return name, description, seeds


def _parse_size(data: dict) -> tuple[int | None, float | None, float | None]:
    where = "[size]"
    check_keys(data, where, ("n", "box", "density"))
    if not data:
        return Scene().n, Scene().box, None
    given = [k for k in ("n", "box", "density") if k in data]
    if len(given) != 2:
        raise SceneError(
            f"{where} gives {', '.join(given) or 'nothing'}: give exactly two of n (cells), "
            "box (d0) and density (cells per d0^2), e.g. n = 400 and box = 20.0"
        )
    n = get_int(data, where, "n", lo=3, hi=_N_LIMIT) if "n" in data else None
    box = (
        get_float(data, where, "box", lo=0.0, lo_incl=False, units="d0") if "box" in data else None
    )
    density = None
    if "density" in data:
        density = get_float(data, where, "density", lo=0.0, lo_incl=False, units="cells per d0^2")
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
    check_keys(data, where, Mechanisms._fields)
    defaults = Mechanisms()
    return Mechanisms(**{k: get_bool(data, where, k, getattr(defaults, k)) for k in data})


def _parse_parameters(data: dict) -> Params:
    where = "[parameters]"
    check_keys(data, where, Params._fields)
    values = {k: _param_value(where, k, v) for k, v in data.items()}
    params = Params(**{k: float(v) for k, v in Params()._asdict().items()})._replace(**values)
    return _validated(params, where)


def _parse_numerics(data: dict) -> Numerics:
    where = "[numerics]"
    check_keys(data, where, Numerics._fields)
    dtype = get_choice(data, where, "dtype", ("float64", "float32"), "float64")
    solver = get_choice(data, where, "solver", tuple(SOLVERS), "newton")
    tol = get_float(data, where, "tol", DEFAULT_TOL[dtype], lo=0.0, lo_incl=False, units="F0")
    if dtype == "float32" and tol < FLOAT32_MIN_TOL:
        raise SceneError(
            f"{where} tol = {show(tol)}: too small for dtype = 'float32' (round-off in the "
            f"forces is ~1e-4 F0); use tol >= {FLOAT32_MIN_TOL:g}, e.g. "
            f"{DEFAULT_TOL['float32']:g}, or dtype = 'float64'"
        )
    max_iter = get_int(data, where, "max_iter", SOLVERS[solver]().max_iter, lo=1, hi=10**7)
    raw_cap = data.get("dt_cap", "none")
    if raw_cap == "none" and isinstance(raw_cap, str):
        dt_cap = None
    elif isinstance(raw_cap, str):
        raise SceneError(
            f"{where} dt_cap = {show(raw_cap)}: must be a number > 0 (time units of "
            '1/B = 10 min) or "none" for no cap'
        )
    else:
        dt_cap = get_float(data, where, "dt_cap", lo=0.0, lo_incl=False, units="time units 1/B")
    leap_tau = get_float(data, where, "leap_tau", 0.0, lo=0.0, units="time units 1/B; 0 = exact")
    precond = get_choice(data, where, "preconditioner", ("jacobi", "lu", "blocks"), "jacobi")
    if precond != "jacobi" and solver != "newton":
        raise SceneError(
            f'{where} preconditioner = "{precond}" needs solver = "newton" (it preconditions '
            f'NewtonCG\'s conjugate gradients); remove it or set solver = "newton"'
        )
    return Numerics(
        dtype=dtype,
        solver=solver,
        tol=tol,
        max_iter=max_iter,
        dt_cap=dt_cap,
        leap_tau=leap_tau,
        cell_capacity=get_int(
            data, where, "cell_capacity", SIM_DEFAULTS.cell_capacity, lo=1, hi=4096
        ),
        per_sector=get_int(data, where, "per_sector", SIM_DEFAULTS.per_sector, lo=1, hi=64),
        skin=get_float(data, where, "skin", SIM_DEFAULTS.skin, lo=0.0, lo_incl=False, units="d0"),
        preconditioner=precond,
        leap_substeps=get_int(data, where, "leap_substeps", 1, lo=1, hi=64),
    )


def _point(v: Any, what: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise SceneError(f"{what} = {show(v)}: must be an array of two numbers [x, y] (d0)")
    return (as_float(v[0], f"{what}[0]"), as_float(v[1], f"{what}[1]"))


def _parse_kymograph(data: Any, i: int, box: float) -> KymographLine:
    where = f"[[output.kymograph_lines]] #{i + 1}"
    if not isinstance(data, dict):
        raise SceneError(
            f"{where}: must be a table with origin, direction, length, band_width, bin_width; "
            f"got {type_name(data)} {show(data)}"
        )
    check_keys(data, where, KymographLine._fields)
    for key in ("origin", "direction", "length"):
        if key not in data:
            raise SceneError(f"{where} {key} is missing (known keys: origin, direction, ...)")
    origin = _point(data["origin"], f"{where} origin")
    direction = _point(data["direction"], f"{where} direction")
    length = get_float(data, where, "length", lo=0.0, lo_incl=False, units="d0")
    band = get_float(data, where, "band_width", 1.0, lo=0.0, lo_incl=False, units="d0")
    bin_width = get_float(data, where, "bin_width", 1.0, lo=0.0, lo_incl=False, units="d0")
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
    check_keys(data, where, Output._fields)
    frame = get_float(
        data, where, "frame_interval_min", 10.0, lo=0.0, lo_incl=False, units="minutes"
    )
    t_end = get_float(data, where, "t_end_h", 16.0, lo=0.0, units="hours")
    if not t_end * 60.0 / frame <= _FRAME_LIMIT:
        raise SceneError(
            f"{where} t_end_h = {t_end!r}, frame_interval_min = {frame!r}: more than "
            f"{_FRAME_LIMIT} frames; raise frame_interval_min or lower t_end_h"
        )
    raw = get_list(data, where, "snapshots_h", "snapshots_h = [2.5, 7.5, 13, 16]") or []
    snaps = tuple(as_float(v, f"{where} snapshots_h[{i}]") for i, v in enumerate(raw))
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
            raise SceneError(f"{where} snapshots_h = {show(raw)}: must be strictly increasing")
    kymo_raw = get_list(data, where, "kymograph_lines", "[[output.kymograph_lines]]") or []
    kymo = tuple(_parse_kymograph(k, i, box) for i, k in enumerate(kymo_raw))
    raw_s = get_list(data, where, "summaries", 'summaries = ["S", "n_links"]')
    summaries = Output().summaries if raw_s is None else tuple(raw_s)
    for i, s in enumerate(summaries):
        if not isinstance(s, str) or s not in SUMMARIES:
            raise SceneError(
                f"{where} summaries[{i}] = {show(s)}: must be one of "
                f"{', '.join(map(repr, SUMMARIES))}{suggest(s, SUMMARIES)}"
            )
    if len(set(summaries)) != len(summaries):
        raise SceneError(f"{where} summaries = {show(raw_s)}: names must not repeat")
    s_bin = get_float(data, where, "s_bin", SIM_DEFAULTS.s_bin, lo=0.0, lo_incl=False, units="d0")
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
    check_keys(data, "[schedule]", ("step",))
    raw = data.get("step", [])
    if not isinstance(raw, list):
        raise SceneError(
            f"[schedule] step = {show(raw)}: must be an array of tables; write each step "
            "as a [[schedule.step]] section (double brackets)"
        )
    known = ("start_h", "end_h", *Params._fields)
    frame = output.frame_interval_min
    steps = []
    for i, st in enumerate(raw):
        where = f"[[schedule.step]] #{i + 1}"
        if not isinstance(st, dict):
            raise SceneError(f"{where}: must be a table, got {type_name(st)} {show(st)}")
        check_keys(st, where, known)
        t0 = get_float(st, where, "start_h", lo=0.0, units="hours")
        t1 = get_float(st, where, "end_h", units="hours")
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
    check_keys(data, where, known)
    values = []
    for name in Params._fields:
        if name not in data:
            continue
        raw = data[name]
        if not isinstance(raw, list) or not raw:
            raise SceneError(
                f"{where} {name} = {show(raw)}: must be a non-empty array of values, "
                f"e.g. {name} = [4, 2, 1, 0.5]"
            )
        vals = tuple(_param_value(where, name, v, f"{name}[{i}]") for i, v in enumerate(raw))
        if len(set(vals)) != len(vals):
            raise SceneError(f"{where} {name} = {show(raw)}: values must not repeat")
        values.append((name, vals))
    if not values:
        raise SceneError(f"{where}: scans no parameter; add e.g. F_star = [4, 2, 1, 0.5]")
    lengths = {name: len(v) for name, v in values}
    if len(set(lengths.values())) != 1:
        raise SceneError(
            f"{where}: the value lists have different lengths {lengths}; several scanned "
            "parameters are zipped, so give them equal-length lists"
        )
    raw_tied = get_list(data, where, "tied", 'tied = ["beta"]') or []
    tied = []
    scanned = [name for name, _ in values]
    for i, t in enumerate(raw_tied):
        if not isinstance(t, str) or t not in Params._fields:
            raise SceneError(
                f"{where} tied[{i}] = {show(t)}: must be a Params field name"
                f"{suggest(t, Params._fields)}"
            )
        if t in scanned or t in tied:
            raise SceneError(f"{where} tied[{i}] = {show(t)}: is already scanned or tied")
        tied.append(t)
    if tied and len(values) != 1:
        raise SceneError(
            f"{where} tied = {show(raw_tied)}: needs exactly one scanned parameter (tied "
            f"ones follow it), got {len(values)}; list the others as equal-length arrays"
        )
    return Scan(values=tuple(values), tied=tuple(tied))


def _check_packing(n: int, box: float, params: Params, where: str) -> None:
    d_min = params.d_min
    # (d_min / box)² and not d_min² / box²: a subnormal box (the fuzz test's 5e-324) makes
    # box² underflow to 0, while the ratio overflows to inf, which the check rejects
    ratio = d_min / box
    coverage = n * math.pi / 4.0 * (ratio * ratio)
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


def particle_scene_from_dict(data: dict, default_name: str) -> Scene:
    """Build a :class:`Scene` from parsed TOML (``[scene] model`` absent or ``"particle"``).

    Raises:
        SceneError: naming the table, key, value and fix.
    """
    tables = split_tables(data, _TABLES, "scene files")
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
    for label, p in scan_points(params, scan):
        at = f" (at [scan] {label})" if label else ""
        _validated(p, f"[scan] {label}" if label else "[parameters]")
        _check_packing(n, box, p, at)
        for step_no, step in enumerate(schedule):
            _validated(
                p._replace(**dict(step.overrides)),
                f"[[schedule.step]] #{step_no + 1} ({step.t_start_h!r}-{step.t_end_h!r} h){at}",
            )
    return scene
