"""Semi-public internals of the continuum model for tests and tools (may change)."""

from ._discretise import Grid as Grid
from ._discretise import rhs as rhs
