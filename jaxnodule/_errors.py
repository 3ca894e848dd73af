"""Every exception and warning jaxnodule raises, in one module (exported from :mod:`jaxnodule`).

Each class keeps the built-in base it had before this module existed (``ValueError`` for bad
input, ``RuntimeError`` for a run that stopped), so ``except ValueError`` in user code still
works, and all share :class:`JaxnoduleError`, so ``except jn.JaxnoduleError`` catches any of
them. Messages name the cause and the fix; the status codes behind the run-time ones are
:class:`jaxnodule.RESULTS`.
"""

from __future__ import annotations


class JaxnoduleError(Exception):
    """Base of every jaxnodule error; the message names the cause and the fix."""


class PackingError(JaxnoduleError, ValueError):
    """The requested N, L and d_min cannot be packed at random."""


class SceneError(JaxnoduleError, ValueError):
    """A scene file is invalid; the message names the table, key, bad value and the fix."""


class FitError(JaxnoduleError, ValueError):
    """Bad fitting input (data file, overrides, options); the message names the cause and fix."""


class KymographError(JaxnoduleError, ValueError):
    """Bad kymograph input (file, image, parameters); the message names the cause and fix."""


class SimulationError(JaxnoduleError, RuntimeError):
    """A run stopped because a flag was raised; the message names the cause and the fix."""


class GeometryError(JaxnoduleError, RuntimeError):
    """A geometry kernel's flags were raised (capacity, grid, witnesses); names the fix."""


class GeometryWarning(UserWarning):
    """Some steps used an uncertified Voronoi-neighbour row (see Counters)."""
