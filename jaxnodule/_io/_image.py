"""Kymograph images: reading PNG / TIFF into a Kymograph, writing raw grayscale images.

Raw kymograph images (:func:`write_kymograph_image`, i.e. :func:`jaxnodule.save_kymograph`
with ``axes=False``) hold one pixel per bin per frame, earliest frame on top, as 8- or
16-bit grayscale PNG or TIFF; the pixel size, frame interval and offsets are embedded as
JSON (TIFF ImageDescription tag or a PNG text chunk, key ``jaxnodule_kymograph``) so
:func:`read_kymograph_image` reads them back without being told.

Errors about the input of :func:`read_kymograph_image` are :class:`KymographError` (a
``ValueError``) naming the parameter at fault and the fix. Pillow is imported only when
an image is read or written.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np

from .._errors import KymographError
from .._observables import Kymograph
from .._observables._rate import _check_size

#: Key of the embedded metadata (PNG text chunk; JSON object in the TIFF description).
META_KEY = "jaxnodule_kymograph"
#: Suffixes written as raw grayscale images.
RAW_SUFFIXES = (".png", ".tif", ".tiff")


_FIX_FORMAT = (
    "export the kymograph as a single 8- or 16-bit grayscale PNG or TIFF (time down the "
    "rows, position across the columns), e.g. with Fiji's Save As > Tiff"
)


def _positive(name: str, value, what: str, cli: str) -> float:
    label = f"{name}={value!r} (CLI {cli})"
    if isinstance(value, bool):
        raise KymographError(f"{label} must be a number > 0: the {what}.")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise KymographError(f"{label} is not a number; pass the {what} (> 0).") from None
    if not (math.isfinite(v) and v > 0):
        raise KymographError(f"{label} must be a finite number > 0: the {what}.")
    return v


def _embedded_metadata(img) -> dict:
    raw = None
    info = getattr(img, "info", {}) or {}
    if META_KEY in info:
        raw = info[META_KEY]
    else:
        tags = getattr(img, "tag_v2", None)
        desc = tags.get(270) if tags is not None else None
        if isinstance(desc, bytes):
            desc = desc.decode("utf-8", "replace")
        if isinstance(desc, str) and META_KEY in desc:
            try:
                raw = json.loads(desc).get(META_KEY)
            except (ValueError, AttributeError):
                raw = None
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except ValueError:
            raw = None
    return raw if isinstance(raw, dict) else {}


def _to_gray(img) -> np.ndarray:
    mode = img.mode
    if mode in ("L", "I", "F", "1") or mode.startswith("I;16"):
        return np.asarray(img, dtype=np.float64)
    if mode == "LA":
        return np.asarray(img.getchannel("L"), dtype=np.float64)
    if mode != "RGB":
        img = img.convert("RGB")
    rgb = np.asarray(img, dtype=np.float64)
    if rgb.ndim == 3 and rgb.shape[2] >= 3:
        if not (
            np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2])
        ):
            warnings.warn(
                f"read_kymograph_image: a colour ({mode}) image was converted to gray by "
                "luminance 0.299 R + 0.587 G + 0.114 B. If it uses a false-colour map, "
                "luminance is not monotonic in intensity: export the grayscale kymograph.",
                UserWarning,
                stacklevel=3,
            )
        return rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114
    return rgb


def read_kymograph_image(
    path,
    *,
    pixel_size_um=None,
    frame_interval_min=None,
    dark: bool | None = None,
) -> Kymograph:
    """Reads a kymograph image: time down the rows (row 0 = first frame), position across.

    8/16/32-bit grayscale PNG or TIFF (anything Pillow opens). Colour images are accepted
    and converted to gray by luminance (0.299 R + 0.587 G + 0.114 B) with a
    ``UserWarning``, since a false-colour map would make luminance non-monotonic; an
    alpha channel is ignored. Multi-page TIFF stacks are refused (a kymograph is one
    image).

    Args:
        path: image file.
        pixel_size_um: pixel size along x, µm (CLI ``--pixel-size``). Default: the value
            embedded by :func:`jaxnodule.save_kymograph`; otherwise required.
        frame_interval_min: time between rows, minutes (CLI ``--frame-interval``).
            Default: the embedded value; otherwise required.
        dark: ``True`` if the aggregate is darker than the background (bright-field /
            phase contrast); the image is inverted. ``None``: the embedded polarity,
            else bright (fluorescence).

    Returns:
        :class:`Kymograph` with ``data`` (T, X) float64 in [0, 1] (min → 0, max → 1,
        aggregate bright), ``t_h`` = t0 + i · frame_interval (t0 = 0 unless embedded) and
        ``x_um`` = x0 + j · pixel_size (x0 = 0 unless embedded).

    Raises:
        KymographError: missing or unreadable file, multi-page stack, empty or constant
            image, non-finite pixels, missing / non-positive / NaN pixel size or frame
            interval, fewer than 3 frames (rows) or 3 pixels (columns).
    """
    try:
        p = Path(path)
        exists = p.exists()
    except (TypeError, ValueError, OSError):
        raise KymographError(f"path={path!r} is not a usable file path.") from None
    if not exists:
        raise KymographError(f"path: image file {str(p)!r} does not exist; check the IMAGE path.")
    if not p.is_file():
        raise KymographError(f"path: {str(p)!r} is not a file; pass the kymograph image file.")
    from PIL import Image

    try:
        with Image.open(p) as img:
            n_pages = int(getattr(img, "n_frames", 1) or 1)
            if n_pages > 1:
                raise KymographError(
                    f"path: {str(p)!r} holds {n_pages} images (a stack or animation); a "
                    "kymograph is one 2D image (time down, position across). Make the "
                    "kymograph first (e.g. Fiji's Reslice / KymographBuilder) and save that."
                )
            img.load()
            meta = _embedded_metadata(img)
            gray = _to_gray(img)
    except KymographError:
        raise
    except Exception as exc:  # Pillow raises many types on corrupt data
        raise KymographError(
            f"path: {str(p)!r} is not an image Pillow can read ({type(exc).__name__}: "
            f"{exc}); {_FIX_FORMAT}."
        ) from None
    if gray.ndim != 2:
        raise KymographError(
            f"path: {str(p)!r} is not a 2D image (shape {gray.shape}); {_FIX_FORMAT}."
        )
    if gray.size == 0:
        raise KymographError(f"path: {str(p)!r} is an empty image (shape {gray.shape}).")

    def _pick(name, value, key, what, cli):
        if value is None:
            value = meta.get(key)
            if value is None:
                raise KymographError(
                    f"{name} is required: {str(p)!r} carries no {what}; pass {name}= (CLI {cli})."
                )
        return _positive(name, value, what, cli)

    px = _pick("pixel_size_um", pixel_size_um, "pixel_size_um", "pixel size in µm", "--pixel-size")
    fi = _pick(
        "frame_interval_min",
        frame_interval_min,
        "frame_interval_min",
        "frame interval in minutes",
        "--frame-interval",
    )
    if dark is None:
        dark = bool(meta.get("dark", False))
    t0 = meta.get("t0_h", 0.0)
    x0 = meta.get("x0_um", 0.0)
    t0 = float(t0) if isinstance(t0, (int, float)) and math.isfinite(t0) else 0.0
    x0 = float(x0) if isinstance(x0, (int, float)) and math.isfinite(x0) else 0.0
    T, X = gray.shape
    _check_size(T, X, f"image {str(p)!r}")
    data = _normalise(gray, f"image {str(p)!r}", dark)
    kymo = Kymograph(
        data=data,
        t_h=t0 + np.arange(T) * (fi / 60.0),
        x_um=x0 + np.arange(X) * px,
        kind="image",
        line=str(meta.get("line", p.name)),
        units="normalised intensity (aggregate bright)",
    )
    return kymo


def _normalise(gray: np.ndarray, what: str, dark: bool) -> np.ndarray:
    bad = ~np.isfinite(gray)
    if bad.any():
        raise KymographError(
            f"{what} has {int(bad.sum())} non-finite pixel(s) (NaN/inf); replace them "
            "(e.g. by interpolation) before measuring."
        )
    lo, hi = float(gray.min()), float(gray.max())
    if not hi > lo:
        raise KymographError(
            f"{what} has no contrast: every pixel equals {lo:g}. Check the exposure, the "
            "crop and the export (a blank or saturated image cannot be segmented)."
        )
    data = (gray - lo) / (hi - lo)
    return 1.0 - data if dark else data


def _uniform_step(name: str, v: np.ndarray) -> float | None:
    if v.size < 2:
        return None
    d = np.diff(v)
    step = float((v[-1] - v[0]) / (v.size - 1))
    if not step > 0 or np.max(np.abs(d - step)) > 1e-6 * abs(step):
        raise ValueError(
            f"save_kymograph: {name} is not uniformly spaced and increasing; a raw image has "
            "one pixel per bin and frame, so resample it or save a figure with axes=True."
        )
    return step


def kymograph_metadata(kymo: Kymograph, *, dark: bool = False) -> dict:
    """JSON-able metadata written into raw kymograph images (see module docstring)."""
    t = np.asarray(kymo.t_h, dtype=float)
    x = np.asarray(kymo.x_um, dtype=float)
    dt = _uniform_step("t_h", t)
    dx = _uniform_step("x_um", x)
    return {
        "version": 1,
        "pixel_size_um": dx,
        "frame_interval_min": None if dt is None else dt * 60.0,
        "t0_h": float(t[0]) if t.size else 0.0,
        "x0_um": float(x[0]) if x.size else 0.0,
        "dark": bool(dark),
        "kind": str(kymo.kind),
        "line": str(kymo.line),
        "units": str(kymo.units),
        "time_axis": "rows (row 0 = earliest)",
    }


def _checked_data(kymo) -> np.ndarray:
    """(T, X) float64 data of a kymograph to save; raises on a bad shape or NaN/inf."""
    data = np.asarray(kymo.data, dtype=float)
    if data.ndim != 2 or data.size == 0:
        raise ValueError(
            f"save_kymograph: data must be a non-empty (T, X) array, got {data.shape}."
        )
    if not np.all(np.isfinite(data)):
        raise ValueError("save_kymograph: data contains NaN/inf; replace them before saving.")
    return data


def _check_raw_suffix(path: Path) -> None:
    """Raises unless ``path`` ends in one of :data:`RAW_SUFFIXES` (any case)."""
    if path.suffix.lower() not in RAW_SUFFIXES:
        raise ValueError(
            f"save_kymograph: raw images are written as .png, .tif or .tiff, not "
            f"{path.suffix!r}; pass axes=True for a figure in another format."
        )


def write_kymograph_image(
    kymo: Kymograph, path, *, invert: bool = False, bit_depth: int = 16
) -> Path:
    """Writes a kymograph as a raw grayscale PNG or TIFF (``save_kymograph(axes=False)``).

    One pixel per bin per frame, earliest frame in the top row, grayscale with
    ``bit_depth`` 16 (default) or 8 bits, linearly scaled from min(data) → 0 to max(data)
    → full scale (``invert=True``: the reverse, a dark aggregate on a bright background as
    in bright-field images). Pixel size, frame interval, offsets and polarity are embedded
    as JSON (TIFF description, PNG text chunk ``jaxnodule_kymograph``), so
    ``read_kymograph_image(path)`` restores ``t_h`` and ``x_um`` and the data up to the
    linear scaling, normalised to [0, 1].

    Args:
        kymo: (T, X) kymograph; ``t_h`` and ``x_um`` must be uniformly spaced.
        path: output file, ``.png``, ``.tif`` or ``.tiff``.
        invert: dark aggregate on bright background.
        bit_depth: 8 or 16.

    Returns:
        The path written.

    Raises:
        ValueError: non-finite or non-2D data, unsupported suffix or bit depth,
            non-uniform spacing.
    """
    path = Path(path)
    data = _checked_data(kymo)
    _check_raw_suffix(path)
    if bit_depth not in (8, 16):
        raise ValueError(f"save_kymograph: bit_depth={bit_depth!r} must be 8 or 16.")
    from PIL import Image, PngImagePlugin

    meta = kymograph_metadata(kymo, dark=invert)
    lo, hi = float(data.min()), float(data.max())
    norm = (data - lo) / (hi - lo) if hi > lo else np.zeros_like(data)
    if invert:
        norm = 1.0 - norm
    full = 2**bit_depth - 1
    pix = np.rint(norm * full).astype(np.uint16 if bit_depth == 16 else np.uint8)
    img = Image.fromarray(pix)
    text = json.dumps(meta)
    if path.suffix.lower() == ".png":
        info = PngImagePlugin.PngInfo()
        info.add_text(META_KEY, text)
        img.save(path, pnginfo=info)
    else:
        img.save(path, tiffinfo={270: json.dumps({META_KEY: meta})})
    return path
