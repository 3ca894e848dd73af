"""TODO docstring."""

from ._output import read_run as read_run
from ._output import write_run as write_run
