"""Time-lapse movies rendered from model frames: a test bench for rates measured on images.

A microscopist's movie of a contracting layer is not a clean kymograph. It is a
fluorescence image of cells through a point-spread function, with shot and camera noise,
photobleaching, uneven illumination and a stage that drifts. :func:`render_movie` draws
exactly that from the particle positions of a run, so that the image route (movie →
kymograph → :func:`jaxnodule.contraction_rate`) can be held against the truth, which the
particle positions give (:func:`particle_extent`).

Image formation, frame by frame (each step is one named argument of :class:`Microscope`):

1. **Stage drift.** Positions in µm, r · d0, shifted by ``drift_um_per_h`` · t: the
   sample moves under a fixed field of view.
2. **Cells.** Each cell carries one unit of fluorophore, spread evenly over its
   footprint: its Voronoi region, capped at ``reach_um`` from its centre (a cell at the
   edge of an aggregate spreads that far into the free substrate). The layer is
   confluent, with no dark gaps between cells, and a compacted region (smaller
   footprints) is brighter: the image is the local density, as in a movie of a
   cytoplasmic dye. Summed over the field the cells' signal is the number of cells in
   view, one per cell.
3. **Optics.** A Gaussian point-spread function of standard deviation ``psf_sigma_um``.
4. **Photobleaching.** The cells' signal decays as exp(−k t), with k chosen so that a
   fraction ``bleach`` of it is lost by the last frame. The medium's background
   fluorescence (``background``, relative to a 1 cell/d0² layer) does not bleach (fresh
   fluorophore diffuses in).
5. **Illumination.** Signal and background are multiplied by 1 − ``gradient`` · x / W:
   the field is dimmer towards its right edge (x = 0 at the left, W the field width).
6. **Camera.** Poisson shot noise on ``photons`` expected photo-electrons per pixel at
   unit intensity (density 1 cell/d0², no bleaching, full illumination), read noise of
   ``read_noise`` electrons, a constant ``offset`` (ADU, gain 1), clipped to uint16.

The field of view is the run's box (``box`` d0 wide), at ``pixel_size_um`` per pixel;
pixel (row j, column i) is centred at (x, y) = (i + ½, j + ½) · pixel size.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._core import D0_UM, PER_HOUR
from .._errors import KymographError

REACH_UM = 0.75 * D0_UM  # how far a cell's footprint reaches from its centre, by default


class Microscope(NamedTuple):
    """The imaging model of :func:`render_movie` (see the module docstring for each step).

    Attributes:
        pixel_size_um: µm per pixel (both axes).
        reach_um: how far a cell's footprint reaches from its centre, µm (default
            0.75 d0; inside a layer at density 1/d0² the Voronoi regions are smaller).
        psf_sigma_um: standard deviation of the Gaussian PSF, µm.
        photons: expected photo-electrons per pixel where the density is 1 cell/d0²
            (the paper's layer), before bleaching, at full illumination.
        background: medium fluorescence, in units of a 1 cell/d0² layer's (does not
            bleach).
        bleach: fraction of the cells' signal lost by the last frame, in [0, 1).
        gradient: illumination falls linearly by this fraction across the field, [0, 1).
        drift_um_per_h: (vx, vy) stage drift, µm/h.
        read_noise: camera read noise, electrons (Gaussian).
        offset: camera offset, ADU.
    """

    pixel_size_um: float = 1.0
    reach_um: float = REACH_UM
    psf_sigma_um: float = 2.0
    photons: float = 300.0
    background: float = 0.15
    bleach: float = 0.3
    gradient: float = 0.3
    drift_um_per_h: tuple[float, float] = (2.0, 1.0)
    read_noise: float = 4.0
    offset: float = 100.0

    def validate(self) -> Microscope:
        """Raises KymographError naming a value outside its range, and the fix."""
        checks = [
            ("pixel_size_um", self.pixel_size_um, lambda v: v > 0, "> 0"),
            ("reach_um", self.reach_um, lambda v: v > 0, "> 0"),
            ("psf_sigma_um", self.psf_sigma_um, lambda v: v >= 0, ">= 0 (0 = no blur)"),
            ("photons", self.photons, lambda v: v > 0, "> 0"),
            ("background", self.background, lambda v: v >= 0, ">= 0"),
            ("bleach", self.bleach, lambda v: 0 <= v < 1, "in [0, 1)"),
            ("gradient", self.gradient, lambda v: 0 <= v < 1, "in [0, 1)"),
            ("read_noise", self.read_noise, lambda v: v >= 0, ">= 0"),
            ("offset", self.offset, lambda v: 0 <= v < 65535, "in [0, 65535)"),
        ]
        for name, v, ok, want in checks:
            try:
                good = math.isfinite(float(v)) and ok(float(v))
            except (TypeError, ValueError):
                good = False
            if not good:
                raise KymographError(f"Microscope.{name}={v!r} must be a finite number {want}.")
        d = self.drift_um_per_h
        if len(d) != 2 or not all(math.isfinite(float(v)) for v in d):
            raise KymographError(
                f"Microscope.drift_um_per_h={d!r} must be two finite numbers (vx, vy), µm/h."
            )
        return self


def positions_um(r, t, microscope: Microscope = Microscope()) -> np.ndarray:
    """Cell positions in the image, µm: r · d0 plus the stage drift at time t.

    Args:
        r: (T, N, 2) positions, d0.
        t: (T,) frame times, model time units.

    Returns:
        (T, N, 2) positions in µm, the image's coordinates (x = column, y = row).
    """
    r = np.asarray(r, float)
    t_h = np.asarray(t, float) / PER_HOUR
    drift = np.asarray(microscope.drift_um_per_h, float)
    return r * D0_UM + (t_h - t_h[0])[:, None, None] * drift


def _cells_image(p_um: np.ndarray, shape, px: float, reach: float, sub: int = 2) -> np.ndarray:
    """Each cell's footprint (its Voronoi region, capped at ``reach`` from its centre)
    filled with one unit of fluorophore spread evenly: intensity 1 / footprint area per
    µm². ``sub`` × ``sub`` supersampled. The image integrates to the number of cells."""
    from scipy.spatial import cKDTree

    Y, X = shape
    h = px / sub
    xs = (np.arange(X * sub) + 0.5) * h
    ys = (np.arange(Y * sub) + 0.5) * h
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    d, owner = cKDTree(p_um).query(grid, distance_upper_bound=reach)
    inside = np.isfinite(d)
    owner = np.where(inside, owner, 0)
    area = np.bincount(owner[inside], minlength=len(p_um)) * h * h  # µm² per cell
    val = np.where(inside, 1.0 / np.where(area > 0, area, 1.0)[owner], 0.0)
    # the mean over each pixel's sub-pixels is the pixel's density; times px² its count
    return val.reshape(Y, sub, X, sub).mean(axis=(1, 3)) * px * px


def expected_movie(r, t, box: float, microscope: Microscope = Microscope()) -> np.ndarray:
    """The noise-free image the camera would record on average, photo-electrons per
    pixel (steps 1-5 of the module docstring), (T, Y, X) float64.

    Args:
        r: (T, N, 2) positions, d0 (e.g. ``trajectory.frames.r`` or a run file's frames).
        t: (T,) frame times, model time units (10 min).
        box: side of the field of view, d0 (the run's box).
        microscope: the imaging model.

    Raises:
        KymographError: invalid imaging parameters or positions.
    """
    from scipy.ndimage import gaussian_filter

    m = microscope.validate()
    r = np.asarray(r, float)
    t = np.asarray(t, float)
    if r.ndim != 3 or r.shape[-1] != 2 or t.shape != (r.shape[0],):
        raise KymographError(
            f"render_movie: r must be (T, N, 2) and t (T,), got {r.shape} and {t.shape}."
        )
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
        raise KymographError("render_movie: positions and times must be finite.")
    if not (math.isfinite(float(box)) and box > 0):
        raise KymographError(f"render_movie: box={box!r} must be a finite number > 0 (d0).")
    px = float(m.pixel_size_um)
    n_px = int(math.ceil(box * D0_UM / px))
    p = positions_um(r, t, m)
    t_h = (t - t[0]) / PER_HOUR
    span = float(t_h[-1])
    k = -math.log(1.0 - m.bleach) / span if span > 0 else 0.0
    x = (np.arange(n_px) + 0.5) * px
    illum = 1.0 - m.gradient * x / (n_px * px)
    out = np.empty((r.shape[0], n_px, n_px))
    sigma = m.psf_sigma_um / px
    for f in range(r.shape[0]):
        # cells per pixel -> density in cells/d0² (1 in the paper's layer)
        cells = _cells_image(p[f], (n_px, n_px), px, m.reach_um) * (D0_UM / px) ** 2
        if sigma > 0:
            cells = gaussian_filter(cells, sigma, mode="constant")
        out[f] = m.photons * (cells * math.exp(-k * t_h[f]) + m.background) * illum[None, :]
    return out


def render_movie(
    r, t, box: float, microscope: Microscope = Microscope(), *, seed: int = 0
) -> np.ndarray:
    """A fluorescence time-lapse movie of the cells, as a camera records it.

    :func:`expected_movie` with shot noise (Poisson), read noise (Gaussian, electrons)
    and the camera offset added, rounded and clipped to uint16 (gain 1 ADU per electron).

    Args:
        r: (T, N, 2) positions, d0 (e.g. ``trajectory.frames.r`` or a run file's frames).
        t: (T,) frame times, model time units (10 min).
        box: side of the field of view, d0 (the run's box).
        microscope: the imaging model.
        seed: seed of the shot and read noise.

    Returns:
        (T, Y, X) uint16 movie, Y = X = ceil(box · d0 / pixel size).

    Raises:
        KymographError: invalid imaging parameters or positions, or a movie that
            saturates the camera (fewer photons, a smaller offset).
    """
    m = microscope
    mean = expected_movie(r, t, box, m)  # validates m
    if float(mean.max()) + m.offset > 0.9 * 65535:
        raise KymographError(
            f"render_movie: the brightest pixel expects {float(mean.max()):.0f} electrons "
            f"over the offset {m.offset:g}, near the uint16 limit 65535; lower "
            "Microscope.photons."
        )
    rng = np.random.default_rng(seed)
    electrons = rng.poisson(mean) + m.read_noise * rng.standard_normal(mean.shape)
    return np.clip(np.rint(m.offset + electrons), 0, 65535).astype(np.uint16)


def particle_extent(p_um, line, width_um: float, reach_um: float = REACH_UM):
    """The truth a kymograph along a straight line measures: the aggregate's extent.

    The cells whose centre lies within ``width_um / 2 + reach_um`` of the line (a
    footprint reaching into the line's band) are projected onto it; the extent is the
    span of the projections plus twice the reach (the outermost cells' footprints reach
    that far into the free substrate), µm. One aggregate on the line is assumed.

    Args:
        p_um: (T, N, 2) positions in image µm (:func:`positions_um`).
        line: ((x0, y0), (x1, y1)), µm. A kymograph line in pixel coordinates, as
            :func:`jaxnodule.movie_kymograph` takes it (pixel centres at integers), is
            (line + ½) · pixel size here.
        width_um: width of the kymograph's band, µm.
        reach_um: footprint reach, µm (:attr:`Microscope.reach_um`).

    Returns:
        (T,) extents, µm; NaN for a frame with no cell in the band.
    """
    p = np.asarray(p_um, float)
    a, b = (np.asarray(v, float) for v in line)
    length = float(np.hypot(*(b - a)))
    if length == 0:
        raise KymographError("particle_extent: the line has zero length.")
    u = (b - a) / length
    s = (p - a) @ u
    d = np.abs((p - a) @ np.array([-u[1], u[0]]))
    band = (d <= 0.5 * width_um + reach_um) & (s >= 0) & (s <= length)
    lo = np.where(band, s, np.inf).min(axis=1)
    hi = np.where(band, s, -np.inf).max(axis=1)
    ext = hi - lo + 2 * reach_um
    return np.where(band.any(axis=1), ext, np.nan)


def write_movie(path, movie: np.ndarray, pixel_size_um: float, frame_interval_min: float):
    """Writes a (T, Y, X) movie as OME-TIFF with its pixel size and frame interval, which
    :func:`jaxnodule.read_movie` (and Fiji) read back."""
    import tifffile

    tifffile.imwrite(
        path,
        np.asarray(movie),
        ome=True,
        metadata={
            "axes": "TYX",
            "PhysicalSizeX": float(pixel_size_um),
            "PhysicalSizeXUnit": "µm",
            "PhysicalSizeY": float(pixel_size_um),
            "PhysicalSizeYUnit": "µm",
            "TimeIncrement": float(frame_interval_min) * 60.0,
            "TimeIncrementUnit": "s",
        },
    )
