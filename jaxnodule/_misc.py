"""Small helpers shared by every layer (the bottom layer, beside :mod:`._errors`)."""

from __future__ import annotations

import warnings

import jax


def is_concrete(x) -> bool:
    """True for a value that can be checked on the host (not a jit/grad tracer).

    Input checks run only on concrete values: inside ``jit`` or ``grad`` a tracer has no
    value to check, and the same call was already checked when it was traced.
    """
    return not isinstance(x, jax.core.Tracer)


def renamed(where: str, old: str, old_value, new: str, new_value, convert=None):
    """Resolve a renamed keyword: the new one, or the old one with a ``DeprecationWarning``.

    Args:
        where: the function, named in the messages.
        old, new: keyword names.
        old_value, new_value: what the caller passed (``None`` = not passed).
        convert: maps an old value to the new keyword's meaning (e.g. model time units to
            hours); identity if ``None``.

    Returns:
        The value in the new keyword's meaning, or ``None`` if neither was passed.
    """
    if old_value is None:
        return new_value
    if new_value is not None:
        raise TypeError(f"{where}: pass {new}= only ({old}= is its deprecated old name)")
    warnings.warn(
        f"{where}: {old}= is deprecated; use {new}=",
        DeprecationWarning,
        stacklevel=3,
    )
    return old_value if convert is None else convert(old_value)
