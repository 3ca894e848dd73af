"""TODO docstring."""

from ._image import META_KEY as META_KEY
from ._image import read_kymograph_image as read_kymograph_image
from ._image import write_kymograph_image as write_kymograph_image
from ._output import read_run as read_run
from ._output import write_run as write_run
