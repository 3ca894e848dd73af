"""Files: run files (.npz), kymograph images (PNG/TIFF, Pillow), time-lapse movies (TIFF,
ImageJ hyperstacks, OME-TIFF: tifffile) and kymographs sampled from them; movies rendered
from model frames (a fluorescence microscope's forward model, :mod:`._render`)."""

from ._image import META_KEY as META_KEY
from ._image import read_kymograph_image as read_kymograph_image
from ._image import write_kymograph_image as write_kymograph_image
from ._movie import Movie as Movie
from ._movie import movie_kymograph as movie_kymograph
from ._movie import parse_line as parse_line
from ._movie import read_movie as read_movie
from ._output import read_run as read_run
from ._output import write_run as write_run
from ._render import Microscope as Microscope
from ._render import expected_movie as expected_movie
from ._render import particle_extent as particle_extent
from ._render import positions_um as positions_um
from ._render import render_movie as render_movie
from ._render import write_movie as write_movie
