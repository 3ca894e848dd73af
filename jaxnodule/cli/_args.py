"""``NAME=VALUE`` options of the command line (``--set``, ``--init``, ``--fix``): one parser."""

from __future__ import annotations

import difflib
import math


def parse_assignments(
    items,
    *,
    option: str = "--set",
    names=None,
    positive: bool = False,
    commas: bool = False,
    error: type[Exception] = ValueError,
) -> dict[str, float]:
    """Parse ``NAME=VALUE`` strings into a dict of floats.

    Args:
        items: the option's values, e.g. ``["F_star=2", "alpha=0.1"]``.
        option: the option's name, for the messages.
        names: the valid names (``None``: any; the caller checks them).
        positive: values must be > 0 (fit parameters are fitted in log space).
        commas: an item may hold several assignments, ``"F_star=2,alpha=0.1"``.
        error: the exception class to raise (``FitError`` for ``jaxnodule fit``).

    Raises:
        error: for a malformed assignment, an unknown name, or a value that is not a
            finite number (or not > 0 with ``positive``), naming the option and the fix.
    """
    out: dict[str, float] = {}
    for item in items:
        for part in item.split(",") if commas else [item]:
            part = part.strip()
            if not part and commas:
                continue
            if "=" not in part:
                form = "NAME=VALUE[,NAME=VALUE]" if commas else "NAME=VALUE"
                raise error(f"{option} expects {form}, got {part!r}")
            name, _, text = part.partition("=")
            name = name.strip()
            if names is not None and name not in names:
                close = difflib.get_close_matches(name, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise error(
                    f"unknown parameter {name!r} in {option}; valid names are "
                    f"{', '.join(names)}{hint}"
                )
            try:
                value = float(text)
            except ValueError:
                raise error(f"{option} {name}: value {text!r} is not a number") from None
            if not math.isfinite(value):
                raise error(f"{option} {name}: value {text!r} must be finite")
            if positive and not value > 0:
                raise error(f"{option} {name}={text}: the value must be a finite number > 0")
            out[name] = value
    return out
