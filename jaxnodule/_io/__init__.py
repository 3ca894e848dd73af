"""Files: run files (.npz), kymograph images (PNG/TIFF, Pillow), time-lapse movies (TIFF,
ImageJ hyperstacks, OME-TIFF: tifffile) and kymographs sampled from them."""

from ._image import META_KEY as META_KEY
from ._image import read_kymograph_image as read_kymograph_image
from ._image import write_kymograph_image as write_kymograph_image
from ._movie import Movie as Movie
from ._movie import movie_kymograph as movie_kymograph
from ._movie import parse_line as parse_line
from ._movie import read_movie as read_movie
from ._output import read_run as read_run
from ._output import write_run as write_run
