"""TOML reading, writing and value checks shared by both scene kinds (particle, continuum).

Everything here knows TOML and :class:`SceneError`, nothing about what a scene holds:

* reading: :func:`read_toml` (TOML text to a dict, every failure a :class:`SceneError`);
* checks: :func:`split_tables`, :func:`check_keys` and the ``get_*`` / ``as_*`` value
  checks. Booleans must be booleans (not 0/1), integers must be integers, floats accept
  integers, NaN and infinities are refused, and every message names the table, the key,
  the bad value (as it would be written in TOML, see :func:`show`) and the fix;
* names: :data:`NAME_RE` and :func:`scene_name`, the rule for ``[scene] name``;
* writing: :func:`toml_string`, :func:`toml_key`, :func:`toml_value`.

The ``get_*`` checks read ``data[key]`` (``default`` when absent; :data:`MISSING` makes
the key required); the ``as_*`` checks take the value itself and a ``what`` that prefixes
the message, e.g. ``"[output] q"``.
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    try:
        import tomli as tomllib  # type: ignore[no-redef]
    except ModuleNotFoundError:
        tomllib = None  # type: ignore[assignment]

from .._errors import SceneError

__all__ = [
    "MISSING",
    "NAME_RE",
    "as_float",
    "as_int",
    "check_keys",
    "float_in",
    "get_bool",
    "get_choice",
    "get_float",
    "get_int",
    "get_list",
    "get_str",
    "get_table",
    "read_toml",
    "scene_name",
    "show",
    "split_tables",
    "suggest",
    "toml_key",
    "toml_string",
    "toml_value",
    "type_name",
]

#: The rule for scene names: 1-100 letters, digits, ``_``, ``.``, ``-``; starts alnum.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,99}$")

#: Default of the ``get_*`` checks that makes a key required.
MISSING = object()


# --------------------------------------------------------------------------- reading


def read_toml(text: str, prefix: str = "") -> dict:
    """Parse TOML ``text``; ``prefix`` (e.g. ``"file.toml: "``) starts every message.

    Raises:
        SceneError: for a non-str ``text``, invalid TOML, or no TOML reader available.
    """
    if tomllib is None:  # pragma: no cover - Python 3.10 without tomli
        raise SceneError("reading scene files needs Python >= 3.11 or the 'tomli' package")
    if not isinstance(text, str):
        raise SceneError(f"{prefix}scene text must be a str, got {type(text).__name__}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{prefix}invalid TOML: {exc}") from None
    except RecursionError:
        raise SceneError(f"{prefix}invalid TOML: nested too deeply") from None


# --------------------------------------------------------------------------- messages


def type_name(v: Any) -> str:
    """The TOML type name of a parsed value (``"boolean"``, ``"integer"``, ...)."""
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


def show(v: Any) -> str:
    """A value as it would be written in TOML, shortened for messages."""
    if isinstance(v, bool):
        text = "true" if v else "false"
    elif isinstance(v, float):
        text = "nan" if math.isnan(v) else ("inf" if v == math.inf else repr(v))
        text = "-inf" if v == -math.inf else text
    elif isinstance(v, str):
        text = toml_string(v)
    elif isinstance(v, int):
        text = str(v) if abs(v) < 10**30 else f"{str(v)[:12]}...({len(str(abs(v)))} digits)"
    else:
        text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def suggest(key: Any, known) -> str:
    """``"; did you mean 'X'?"`` for the closest known name (case-insensitive), or ``""``."""
    lower = {str(k).lower(): str(k) for k in known}
    close = difflib.get_close_matches(str(key).lower(), list(lower), n=1, cutoff=0.6)
    return f"; did you mean '{lower[close[0]]}'?" if close else ""


# --------------------------------------------------------------------------- tables, keys


def split_tables(data: dict, known, holder: str) -> dict[str, dict]:
    """The tables ``known`` of a parsed document (``{}`` where absent), checked.

    Every top-level key must be one of ``known`` and hold a table; ``holder`` names what
    holds only those tables in the message (e.g. ``"scene files"``).
    """
    for key, value in data.items():
        if key not in known:
            kind = "table" if isinstance(value, dict) else "top-level key"
            shown = f"[{key}]" if isinstance(value, dict) else f"'{key}'"
            raise SceneError(
                f"unknown {kind} {shown}{suggest(key, known)}; {holder} hold only the "
                f"tables {', '.join(f'[{t}]' for t in known)}"
            )
    return {t: get_table(data, t, f"[{t}]") for t in known}


def check_keys(data: dict, where: str, known) -> None:
    """Refuse any key of ``data`` that is not in ``known`` (suggesting the closest)."""
    for key in data:
        if key not in known:
            raise SceneError(
                f"unknown key '{key}' in {where}{suggest(key, known)} "
                f"(known keys: {', '.join(known)})"
            )


def get_table(data: dict, key: str, where: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise SceneError(
            f"{where} must be a table, got {type_name(value)} {show(value)}; "
            f"write it as a [{key}] section"
        )
    return value


# --------------------------------------------------------------------------- values


def get_bool(data: dict, where: str, key: str, default: Any = MISSING) -> bool:
    v = data.get(key, default)
    if v is MISSING:
        raise SceneError(f"{where} {key} is missing: give true or false")
    if not isinstance(v, bool):
        raise SceneError(
            f"{where} {key} = {show(v)}: must be a boolean (true or false), got {type_name(v)}"
        )
    return v


def as_int(v: Any, what: str, lo: int = 0, hi: int = 2**62) -> int:
    """``v`` as an integer in ``[lo, hi]`` (bools refused); ``what`` prefixes errors."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise SceneError(f"{what} = {show(v)}: must be an integer, got {type_name(v)}")
    if not lo <= v <= hi:
        raise SceneError(f"{what} = {show(v)}: must be an integer in [{lo}, {hi}]")
    return v


def get_int(
    data: dict, where: str, key: str, default: Any = MISSING, lo: int = 0, hi: int = 2**62
) -> int:
    v = data.get(key, default)
    if v is MISSING:
        raise SceneError(f"{where} {key} is missing: give an integer in [{lo}, {hi}]")
    return as_int(v, f"{where} {key}", lo, hi)


def as_float(v: Any, what: str) -> float:
    """``v`` as a finite float (ints accepted, bools refused); ``what`` prefixes errors."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SceneError(f"{what} = {show(v)}: must be a number, got {type_name(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise SceneError(f"{what} = {show(v)}: is too large for a float") from None
    if not math.isfinite(x):
        raise SceneError(f"{what} = {show(v)}: must be finite (NaN and inf are refused)")
    return x


def float_in(
    v: Any,
    what: str,
    *,
    lo: float | None = None,
    lo_incl: bool = True,
    hi: float | None = None,
    units: str = "",
) -> float:
    """:func:`as_float`, then ``lo <= x`` (``lo < x`` if not ``lo_incl``) and ``x <= hi``.

    ``units`` (e.g. ``"d0"``) is shown in parentheses after a range error.
    """
    x = as_float(v, what)
    unit = f" ({units})" if units else ""
    if lo is not None and (x < lo if lo_incl else x <= lo):
        rel = ">=" if lo_incl else ">"
        raise SceneError(f"{what} = {show(v)}: must be {rel} {lo:g}{unit}")
    if hi is not None and x > hi:
        raise SceneError(f"{what} = {show(v)}: must be <= {hi:g}{unit}")
    return x


def get_float(
    data: dict,
    where: str,
    key: str,
    default: Any = MISSING,
    *,
    lo: float | None = None,
    lo_incl: bool = True,
    hi: float | None = None,
    units: str = "",
) -> float:
    v = data.get(key, default)
    if v is MISSING:
        unit = f" ({units})" if units else ""
        raise SceneError(f"{where} {key} is missing: give a number{unit}")
    return float_in(v, f"{where} {key}", lo=lo, lo_incl=lo_incl, hi=hi, units=units)


def get_str(data: dict, where: str, key: str, default: Any = MISSING) -> str:
    v = data.get(key, default)
    if v is MISSING:
        raise SceneError(f"{where} {key} is missing: give a string")
    if not isinstance(v, str):
        raise SceneError(f"{where} {key} = {show(v)}: must be a string, got {type_name(v)}")
    return v


def get_choice(data: dict, where: str, key: str, choices, default: str) -> str:
    v = get_str(data, where, key, default)
    if v not in choices:
        raise SceneError(
            f"{where} {key} = {show(v)}: must be one of {', '.join(map(repr, choices))}"
            f"{suggest(v, choices)}"
        )
    return v


def get_list(data: dict, where: str, key: str, example: str) -> list | None:
    """``data[key]`` if it is an array, ``None`` if absent; ``example`` shows the fix."""
    v = data.get(key, MISSING)
    if v is MISSING:
        return None
    if not isinstance(v, list):
        raise SceneError(
            f"{where} {key} = {show(v)}: must be an array, got {type_name(v)}; e.g. {example}"
        )
    return v


def scene_name(data: dict, where: str, default_name: str) -> str:
    """``data["name"]`` (``default_name`` if absent), checked against :data:`NAME_RE`."""
    name = get_str(data, where, "name", default_name)
    if not NAME_RE.match(name):
        raise SceneError(
            f"{where} name = {show(name)}: must be 1-100 characters of letters, digits, "
            "'_', '.' or '-', starting with a letter or digit"
        )
    return name


# --------------------------------------------------------------------------- writing


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string (double quotes; control characters escaped)."""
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


def toml_value(v: Any) -> str:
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
        return toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def toml_key(k: str) -> str:
    """A bare key where TOML allows one, else a quoted key."""
    return k if re.fullmatch(r"[A-Za-z0-9_\-]+", k) else toml_string(k)
