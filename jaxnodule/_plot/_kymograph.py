"""Kymograph figures (matplotlib) and :func:`save_kymograph`, which writes images or figures.

:func:`save_kymograph` writes either a raw grayscale image, by
:func:`jaxnodule._io.write_kymograph_image` (meant to be measured: read it back with
:func:`jaxnodule._io.read_kymograph_image`), or, with ``axes=True``, a matplotlib figure
with axes, a colour bar and a colormap (meant to be looked at: no metadata). matplotlib is
imported only when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import write_kymograph_image
from .._io._image import _check_raw_suffix, _checked_data
from .._observables import Kymograph


def save_kymograph(
    kymo: Kymograph,
    path,
    *,
    cmap: str = "gray",
    invert: bool = False,
    axes: bool = False,
    bit_depth: int = 16,
) -> Path:
    """Writes a kymograph as a raw grayscale image or as a figure with axes.

    Raw (``axes=False``, ``.png`` / ``.tif`` / ``.tiff``): one pixel per bin per frame,
    earliest frame in the top row, grayscale with ``bit_depth`` 16 (default) or 8 bits,
    linearly scaled from min(data) → 0 to max(data) → full scale (``invert=True``: the
    reverse, a dark aggregate on a bright background as in bright-field images). Pixel
    size, frame interval, offsets and polarity are embedded as JSON (TIFF description,
    PNG text chunk ``jaxnodule_kymograph``), so ``read_kymograph_image(path)`` restores
    ``t_h`` and ``x_um`` and the data up to the linear scaling, normalised to [0, 1].

    Figure (``axes=True``, any matplotlib format): time (h) down, position (µm) across,
    colour bar in ``kymo.units``; ``cmap`` is a matplotlib colormap name (reversed if
    ``invert``). Figures carry no metadata and are not meant to be measured.

    Args:
        kymo: (T, X) kymograph; for raw images ``t_h`` and ``x_um`` must be uniformly
            spaced.
        path: output file.
        cmap: colormap of figures; raw images are always grayscale (``cmap="gray"``).
        invert: dark aggregate on bright background.
        axes: write a figure with axes instead of a raw image.
        bit_depth: 8 or 16, raw images only.

    Returns:
        The path written.

    Raises:
        ValueError: non-finite or non-2D data, unsupported suffix or bit depth, a colormap
            other than gray for a raw image, non-uniform spacing.
    """
    path = Path(path)
    data = _checked_data(kymo)
    if axes:
        return _save_figure(kymo, data, path, cmap, invert)
    _check_raw_suffix(path)
    if cmap != "gray":
        raise ValueError(
            f"save_kymograph: cmap={cmap!r} applies to figures only; raw kymograph images are "
            "grayscale so that they can be measured. Pass axes=True or cmap='gray'."
        )
    return write_kymograph_image(kymo, path, invert=invert, bit_depth=bit_depth)


def _save_figure(kymo, data, path, cmap, invert):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = np.asarray(kymo.t_h, dtype=float)
    x = np.asarray(kymo.x_um, dtype=float)
    dx = (x[-1] - x[0]) / (x.size - 1) if x.size > 1 else 1.0
    dt = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 1.0
    fig = Figure(figsize=(5.0, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    import matplotlib

    cm = matplotlib.colormaps[cmap]
    im = ax.imshow(
        data,
        aspect="auto",
        origin="upper",
        cmap=cm.reversed() if invert else cm,
        extent=(x[0] - dx / 2, x[-1] + dx / 2, t[-1] + dt / 2, t[0] - dt / 2),
        interpolation="nearest",
    )
    ax.set_xlabel("position along line (µm)")
    ax.set_ylabel("time (h)")
    if kymo.line:
        ax.set_title(str(kymo.line), fontsize=6)
    fig.colorbar(im, ax=ax, label=str(kymo.units) or "value")
    fig.tight_layout()
    fig.savefig(path)
    return path
