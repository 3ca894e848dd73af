"""Small helpers shared by the continuum modules."""

from __future__ import annotations

import jax


def is_concrete(x) -> bool:
    """True for a value that can be checked on the host (not a jit/grad tracer).

    Input checks run only on concrete values: inside ``jit`` or ``grad`` a tracer has no
    value to check, and the same call was already checked when it was traced.
    """
    return not isinstance(x, jax.core.Tracer)
