"""Time-lapse movies to kymographs, the way Fiji's KymographBuilder users expect.

:func:`read_movie` reads a multi-page TIFF, an ImageJ hyperstack or an OME-TIFF with
`tifffile <https://github.com/cgohlke/tifffile>`_ (Pillow reads neither hyperstack axes
nor OME metadata), and takes the physical pixel size and frame interval from the OME
``Pixels`` element (``PhysicalSizeX``, ``TimeIncrement`` or the planes' ``DeltaT``) or
from the ImageJ metadata (``unit``, ``finterval``, the X resolution tag). A plain TIFF
has no trustworthy physical units (its resolution tag is usually a 72-dpi default), so
then both must be given.

:func:`movie_kymograph` samples the movie along a line or polyline, the way
KymographBuilder and Plot Profile do: points every 1 pixel of arc length (uniform across
the corners of a polyline), bilinear interpolation, and ``width`` samples 1 pixel apart
across the line at each point, reduced by their maximum (KymographBuilder's default, for
fluorescence) or mean. Row i of the kymograph is frame i.

Coordinates are Fiji's: ``x`` is the column and ``y`` the row, in pixels, with the
centre of pixel (0, 0) at (0, 0).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._errors import KymographError
from .._observables import Kymograph
from .._observables._rate import _check_size
from ._image import _normalise, _positive

__all__ = ["Movie", "movie_kymograph", "parse_line", "read_movie"]

_LENGTH_UM = {
    "um": 1.0, "µm": 1.0, "μm": 1.0, "micron": 1.0, "microns": 1.0, "micrometer": 1.0,
    "nm": 1e-3, "nanometer": 1e-3, "mm": 1e3, "millimeter": 1e3, "cm": 1e4, "m": 1e6,
}  # fmt: skip
_TIME_MIN = {
    "s": 1 / 60, "sec": 1 / 60, "second": 1 / 60, "seconds": 1 / 60, "ms": 1 / 60000,
    "min": 1.0, "minute": 1.0, "minutes": 1.0, "h": 60.0, "hr": 60.0, "hour": 60.0,
    "hours": 60.0,
}  # fmt: skip


class Movie(NamedTuple):
    """A time-lapse movie: ``data[t, c, y, x]``, raw intensities as float64.

    Attributes:
        data: (T, C, Y, X) intensities.
        pixel_size_um: physical pixel size, µm, or ``None`` if the file carries none.
        frame_interval_min: time between frames, minutes, or ``None``.
        axes: the file's axes as tifffile reads them (e.g. ``"TCYX"``).
        source: the file name.
    """

    data: np.ndarray
    pixel_size_um: float | None
    frame_interval_min: float | None
    axes: str
    source: str


def _unit(table: dict, unit, default: float, what: str, path: str) -> float:
    if unit is None or unit == "":
        return default
    key = str(unit).strip().replace("\\u00B5", "µ").lower()
    if key not in table:
        raise KymographError(
            f"{path}: unknown {what} unit {unit!r} in the metadata; pass the value in the "
            f"expected units explicitly (known: {', '.join(sorted(table))})"
        )
    return table[key]


def _ome_metadata(xml: str, path: str) -> tuple[float | None, float | None]:
    root = ET.fromstring(xml)
    pixels = next((el for el in root.iter() if el.tag.endswith("}Pixels")), None)
    if pixels is None:
        return None, None
    px = pixels.get("PhysicalSizeX")
    px_um = None
    if px is not None:
        px_um = float(px) * _unit(_LENGTH_UM, pixels.get("PhysicalSizeXUnit"), 1.0, "length", path)
    dt = pixels.get("TimeIncrement")
    dt_min = None
    if dt is not None and float(dt) > 0:
        dt_min = float(dt) * _unit(_TIME_MIN, pixels.get("TimeIncrementUnit"), 1 / 60, "time", path)
    else:  # the planes' DeltaT at C = Z = 0, evenly spaced
        times = sorted(
            (int(p.get("TheT", 0)), float(p.get("DeltaT")), p.get("DeltaTUnit"))
            for p in pixels
            if p.tag.endswith("}Plane")
            and p.get("DeltaT") is not None
            and int(p.get("TheC", 0)) == 0
            and int(p.get("TheZ", 0)) == 0
        )
        if len(times) >= 2:
            scale = _unit(_TIME_MIN, times[0][2], 1 / 60, "time", path)
            dts = np.diff([t for _, t, _ in times]) * scale
            if dts.min() > 0:
                dt_min = float(np.mean(dts))
    return px_um, dt_min


def _imagej_metadata(tf, path: str) -> tuple[float | None, float | None]:
    ij = tf.imagej_metadata or {}
    px_um = None
    tag = tf.pages[0].tags.get("XResolution")
    unit = ij.get("unit")
    if tag is not None and unit not in (None, "", "pixel", "pixels", "inch"):
        num, den = tag.value
        if num > 0:
            px_um = den / num * _unit(_LENGTH_UM, unit, 1.0, "length", path)
    dt_min = None
    fint = ij.get("finterval")
    if fint:
        dt_min = float(fint) * _unit(_TIME_MIN, ij.get("tunit"), 1 / 60, "time", path)
    return px_um, dt_min


def read_movie(
    path,
    *,
    pixel_size_um: float | None = None,
    frame_interval_min: float | None = None,
    z_project: str | None = None,
) -> Movie:
    """Read a time-lapse TIFF / ImageJ hyperstack / OME-TIFF into a :class:`Movie`.

    Args:
        path: the movie file (``.tif``, ``.tiff``, ``.ome.tif``).
        pixel_size_um: pixel size, µm; overrides the metadata (CLI ``--pixel-size``).
        frame_interval_min: time between frames, minutes; overrides the metadata (CLI
            ``--frame-interval``).
        z_project: ``"max"`` or ``"mean"`` to project a Z axis when the movie has both T
            and Z (CLI ``--z-project``). A stack with only Z (Fiji's default for a
            sequence) is read as a time series.

    Returns:
        :class:`Movie` with axes (T, C, Y, X).

    Raises:
        KymographError: missing or unreadable file, RGB or other unsupported axes,
            T and Z without ``z_project``, fewer than 3 frames.
    """
    try:
        import tifffile
    except ImportError:  # pragma: no cover - a core dependency
        raise KymographError("reading movies needs tifffile: pip install tifffile") from None
    p = Path(path)
    if not p.is_file():
        raise KymographError(f"path: movie file {str(p)!r} does not exist; check the MOVIE path.")
    try:
        with tifffile.TiffFile(p) as tf:
            series = tf.series[0]
            axes = series.axes.upper()
            data = np.asarray(series.asarray(), dtype=np.float64)
            if tf.is_ome and tf.ome_metadata:
                px_meta, dt_meta = _ome_metadata(tf.ome_metadata, p.name)
            elif tf.is_imagej:
                px_meta, dt_meta = _imagej_metadata(tf, p.name)
            else:
                px_meta = dt_meta = None
    except KymographError:
        raise
    except Exception as exc:  # tifffile raises many types on corrupt data
        raise KymographError(
            f"path: {str(p)!r} is not a TIFF movie tifffile can read ({type(exc).__name__}: "
            f"{exc}); save it from Fiji as TIFF or OME-TIFF"
        ) from None
    if axes in ("YX", "XY"):
        raise KymographError(
            f"{p.name} is a single 2D image, not a movie: a kymograph image is measured "
            "with `jaxnodule rate IMAGE` (no --line); a movie must hold its frames as one "
            "multi-page TIFF (Fiji: Image > Stacks > Images to Stack, then Save As > Tiff)"
        )
    if "S" in axes:
        raise KymographError(
            f"{p.name} is RGB (axes {axes}), or a 3- or 4-frame stack saved without axes "
            "metadata; kymographs need one intensity per pixel: split the channels in Fiji "
            "(Image > Color > Split Channels) and save one, or save the stack with its axes"
        )
    unknown = set(axes) - set("TCZYXIQ")
    if unknown or "Y" not in axes or "X" not in axes:
        raise KymographError(f"{p.name}: unsupported axes {axes!r} (expected e.g. TCYX or TZCYX)")
    # generic stack axes (I, Q) are Z; a stack with Z and no T is a time series (Fiji
    # saves a sequence as slices); then order as T, Z, C, Y, X and fold Z
    ax = axes
    generic = [a for a in ax if a in "IQ"]
    if len(generic) + ("Z" in ax) > 1:
        raise KymographError(
            f"{p.name}: cannot tell the time and channel axes among {axes!r} (the file has "
            "no axes metadata); save it as an ImageJ hyperstack or OME-TIFF, or as T x Y x X"
        )
    for a in generic:
        ax = ax.replace(a, "Z")
    if "T" not in ax:
        ax = ax.replace("Z", "T")
    data = np.transpose(data, [ax.index(a) for a in "TZCYX" if a in ax])
    present = "".join(a for a in "TZCYX" if a in ax)
    if "Z" in present:
        zi, nz = present.index("Z"), data.shape[present.index("Z")]
        if z_project not in (None, "max", "mean"):
            raise KymographError(f"z_project={z_project!r}: use 'max' or 'mean'")
        if nz > 1 and z_project is None:
            raise KymographError(
                f"{p.name} has {data.shape[0]} time points and {nz} Z slices; project Z "
                "first: z_project='max' or 'mean' (CLI --z-project max), or Fiji's Image > "
                "Stacks > Z Project"
            )
        data = data.max(axis=zi) if z_project == "max" else data.mean(axis=zi)
        present = present.replace("Z", "")
    if "T" not in present:
        data, present = data[None], "T" + present
    if "C" not in present:
        data = data[:, None]
    px = pixel_size_um if pixel_size_um is not None else px_meta
    dt = frame_interval_min if frame_interval_min is not None else dt_meta
    if px is not None:
        px = _positive("pixel_size_um", px, "pixel size in µm", "--pixel-size")
    if dt is not None:
        dt = _positive("frame_interval_min", dt, "frame interval in minutes", "--frame-interval")
    if data.shape[0] < 3:
        raise KymographError(
            f"{p.name} has {data.shape[0]} frame(s); a contraction rate needs at least 3"
        )
    return Movie(data, px, dt, series.axes, p.name)


def parse_line(text: str) -> np.ndarray:
    """``"x0,y0,x1,y1[,x2,y2,...]"`` (pixels) → (K, 2) points of a line or polyline."""
    try:
        vals = [float(v) for v in re.split(r"[,\s]+", text.strip()) if v]
    except ValueError:
        raise KymographError(f"--line {text!r}: give numbers x0,y0,x1,y1[,x2,y2...]") from None
    if len(vals) < 4 or len(vals) % 2:
        raise KymographError(
            f"--line {text!r}: give an even number (>= 4) of pixel coordinates "
            "x0,y0,x1,y1[,x2,y2...] (Fiji: x = column, y = row)"
        )
    return np.asarray(vals).reshape(-1, 2)


def _sample_points(points: np.ndarray, width: int):
    """Sample positions (P, W, 2) as (x, y): every 1 px of arc length, W across."""
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    if np.any(lengths == 0):
        raise KymographError("line: two consecutive points coincide; remove the duplicate")
    total = float(lengths.sum())
    s = np.arange(0.0, total + 1e-9, 1.0)  # arc length of each kymograph column
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lengths) - 1)
    frac = (s - cum[k]) / lengths[k]
    centre = points[k] + frac[:, None] * seg[k]
    # the normal of each sample's segment; offsets −(W−1)/2 … (W−1)/2, 1 px apart
    normal = np.stack([-seg[k, 1], seg[k, 0]], axis=1) / lengths[k, None]
    offsets = np.arange(width) - (width - 1) / 2.0
    return centre[:, None, :] + offsets[None, :, None] * normal[:, None, :], s


def _bilinear(frames: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``frames`` (T, Y, X) at the points ``xy`` (..., 2) as (x, y); edge pixels extend."""
    _, ny, nx = frames.shape
    x = np.clip(xy[..., 0], 0, nx - 1)
    y = np.clip(xy[..., 1], 0, ny - 1)
    x0 = np.clip(np.floor(x).astype(int), 0, nx - 2) if nx > 1 else np.zeros_like(x, int)
    y0 = np.clip(np.floor(y).astype(int), 0, ny - 2) if ny > 1 else np.zeros_like(y, int)
    fx, fy = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, nx - 1), np.minimum(y0 + 1, ny - 1)
    return (
        frames[:, y0, x0] * (1 - fx) * (1 - fy)
        + frames[:, y0, x1] * fx * (1 - fy)
        + frames[:, y1, x0] * (1 - fx) * fy
        + frames[:, y1, x1] * fx * fy
    )


def movie_kymograph(
    movie: Movie,
    line,
    *,
    width: int = 1,
    projection: str = "max",
    channel: int | None = None,
    dark: bool = False,
    normalise: bool = True,
) -> Kymograph:
    """The kymograph of ``movie`` along a line or polyline (Fiji's KymographBuilder).

    Args:
        movie: a :class:`Movie` (:func:`read_movie`).
        line: (K ≥ 2, 2) points (x = column, y = row, pixels), or the string
            ``"x0,y0,x1,y1[,...]"``.
        width: samples across the line, 1 px apart (CLI ``--width``), ≥ 1.
        projection: ``"max"`` (default, as KymographBuilder) or ``"mean"`` across the width.
        channel: the channel of a multi-channel movie (CLI ``--channel``); required when
            there are several.
        dark: the aggregate is darker than the background (bright field): invert.
        normalise: scale to [0, 1] with the aggregate bright, as
            :func:`jaxnodule.read_kymograph_image` does (``False``: raw intensities).

    Returns:
        :class:`jaxnodule.Kymograph`: row i is frame i (``t_h`` = i · frame interval),
        column j is arc length j pixels along the line (``x_um`` = j · pixel size).

    Raises:
        KymographError: bad line, width, projection or channel; no pixel size or frame
            interval (in the file or given); a line shorter than 3 pixels.
    """
    points = parse_line(line) if isinstance(line, str) else np.asarray(line, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 2:
        raise KymographError(f"line: need (K >= 2, 2) points (x, y), got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise KymographError("line: coordinates must be finite")
    if isinstance(width, bool) or int(width) != width or width < 1:
        raise KymographError(f"width={width!r} must be an integer >= 1 (pixels across the line)")
    if projection not in ("max", "mean"):
        raise KymographError(f"projection={projection!r}: use 'max' or 'mean'")
    n_t, n_c, ny, nx = movie.data.shape
    if channel is None:
        if n_c > 1:
            raise KymographError(
                f"{movie.source} has {n_c} channels; choose one with channel= (CLI --channel "
                f"0..{n_c - 1})"
            )
        channel = 0
    if not (isinstance(channel, (int, np.integer)) and 0 <= channel < n_c):
        raise KymographError(f"channel={channel!r} must be an integer in 0..{n_c - 1}")
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    if lo[0] < -0.5 or lo[1] < -0.5 or hi[0] > nx - 0.5 or hi[1] > ny - 0.5:
        raise KymographError(
            f"line: points {points.tolist()} leave the {nx} x {ny} px frame (x in "
            f"[0, {nx - 1}], y in [0, {ny - 1}])"
        )
    for name, value, cli in (
        ("pixel_size_um", movie.pixel_size_um, "--pixel-size"),
        ("frame_interval_min", movie.frame_interval_min, "--frame-interval"),
    ):
        if value is None:
            raise KymographError(
                f"{name} is required: {movie.source} carries no {name.split('_')[0]} "
                f"{'size' if 'pixel' in name else 'interval'} metadata; pass it to read_movie "
                f"(CLI {cli})"
            )
    xy, s = _sample_points(points, int(width))
    samples = _bilinear(movie.data[:, channel], xy)  # (T, P, W)
    data = samples.max(axis=-1) if projection == "max" else samples.mean(axis=-1)
    _check_size(n_t, data.shape[1], f"kymograph of {movie.source}")
    if normalise:
        data = _normalise(data, f"kymograph of {movie.source}", dark)
    desc = ",".join(f"{v:g}" for v in points.ravel())
    return Kymograph(
        data=data,
        t_h=np.arange(n_t) * (movie.frame_interval_min / 60.0),
        x_um=s * movie.pixel_size_um,
        kind="image",
        line=f"{movie.source} line {desc} width {int(width)} {projection}",
        units="normalised intensity (aggregate bright)" if normalise else "intensity",
    )
