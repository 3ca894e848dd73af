"""``jaxnodule kymograph``: a kymograph from a time-lapse movie along a line (Fiji style)."""

from __future__ import annotations

import argparse
import sys


def add_movie_args(ap: argparse.ArgumentParser, *, required: bool) -> None:
    """The movie → kymograph options shared by ``kymograph`` and ``rate``."""
    g = ap.add_argument_group(
        "movie",
        "sample a time-lapse movie (multi-page TIFF, ImageJ hyperstack, OME-TIFF) along a "
        "line, as Fiji's KymographBuilder does; pixel size and frame interval come from "
        "the OME/ImageJ metadata unless given",
    )
    g.add_argument(
        "--line",
        required=required,
        metavar="X0,Y0,X1,Y1[,...]",
        help="line or polyline in pixels (x = column, y = row, as in Fiji)",
    )
    g.add_argument("--width", type=int, default=1, help="line width in pixels (default 1)")
    g.add_argument(
        "--projection",
        choices=("max", "mean"),
        default="max",
        help="across the width: max (default, as KymographBuilder) or mean",
    )
    g.add_argument("--channel", type=int, default=None, help="channel of a multi-channel movie")
    g.add_argument(
        "--z-project",
        choices=("max", "mean"),
        default=None,
        help="project the Z slices of a T x Z movie",
    )


def kymograph_from_args(args, path: str):
    """Read ``path`` and sample it along ``--line`` (the options of :func:`add_movie_args`)."""
    from .._io import movie_kymograph, read_movie

    movie = read_movie(
        path,
        pixel_size_um=args.pixel_size,
        frame_interval_min=args.frame_interval,
        z_project=args.z_project,
    )
    return movie_kymograph(
        movie,
        args.line,
        width=args.width,
        projection=args.projection,
        channel=args.channel,
        dark=bool(args.dark),
    )


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule kymograph",
        description="Make a kymograph (time down the rows, position along the line across) "
        "from a time-lapse movie, and save it as a raw TIFF or PNG with the pixel size and "
        "frame interval embedded, ready for `jaxnodule rate K.tif` and `jaxnodule fit`.",
    )
    ap.add_argument("movie", metavar="MOVIE", help="time-lapse TIFF / OME-TIFF")
    add_movie_args(ap, required=True)
    ap.add_argument("--pixel-size", type=float, metavar="UM", help="pixel size, µm")
    ap.add_argument("--frame-interval", type=float, metavar="MIN", help="frame interval, min")
    ap.add_argument(
        "--dark",
        action="store_true",
        help="the aggregate is darker than the background (bright field): invert",
    )
    ap.add_argument("--out", default=None, help="output .tif or .png (default MOVIE_kymo.tif)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Runs ``jaxnodule kymograph``; returns the exit status.

    Raises:
        KymographError: (a ``ValueError``) unreadable movie, bad line or options.
    """
    import os

    args = build_parser().parse_args(argv)
    from .._io import write_kymograph_image

    kymo = kymograph_from_args(args, args.movie)
    out = args.out
    if out is None:
        stem = os.path.basename(args.movie)
        for suffix in (".ome.tiff", ".ome.tif", ".tiff", ".tif"):
            if stem.lower().endswith(suffix):
                stem = stem[: -len(suffix)]
                break
        out = os.path.join(os.path.dirname(args.movie), stem + "_kymo.tif")
    # the kymograph is normalised with the aggregate bright; a dark one is written back
    # dark (invert) so the file looks like the movie and reads back with its polarity
    path = write_kymograph_image(kymo, out, invert=bool(args.dark))
    t, x = kymo.data.shape
    print(
        f"wrote {path}: {t} frames x {x} px ({kymo.dx_um:.4g} µm/px, "
        f"{kymo.dt_h * 60:.4g} min/frame), {kymo.line}",
        file=sys.stderr,
    )
    return 0
