"""``jaxnodule rate``: contraction rate (µm/h) of the aggregate(s) in a kymograph image."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from ._kymograph import add_movie_args, kymograph_from_args


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule rate",
        description="Measure the contraction rate of cell aggregates from a kymograph image "
        "(time down the rows, first frame on top; position across the columns). The "
        "aggregate's extent is segmented in every frame (Otsu threshold, sub-pixel edges) "
        "and fitted by least squares against time; positive rates mean shrinking.",
    )
    ap.add_argument(
        "image",
        metavar="IMAGE",
        help="kymograph image (grayscale PNG or TIFF), or a time-lapse movie with --line",
    )
    ap.add_argument(
        "--pixel-size",
        type=float,
        metavar="UM",
        help="pixel size along x in µm (default: embedded by jaxnodule's save_kymograph)",
    )
    ap.add_argument(
        "--frame-interval",
        type=float,
        metavar="MIN",
        help="time between rows in minutes (default: embedded by save_kymograph)",
    )
    ap.add_argument(
        "--dark",
        action="store_true",
        default=None,
        help="the aggregate is darker than the background (bright field / phase contrast)",
    )
    ap.add_argument("--json", action="store_true", help="print a JSON object")
    ap.add_argument(
        "--window",
        nargs=2,
        type=float,
        metavar=("T0", "T1"),
        help="fit only frames with T0 <= t <= T1 (hours from the first row)",
    )
    ap.add_argument(
        "--threshold",
        type=float,
        metavar="X",
        help="foreground threshold as a fraction 0-1 of the intensity range (default: Otsu)",
    )
    ap.add_argument(
        "--min-frames", type=int, default=3, help="fewest frames per fitted aggregate (>= 3)"
    )
    ap.add_argument(
        "--bleach-correction",
        action="store_true",
        help="correct each frame for photobleaching first (Fiji's simple ratio: the "
        "signal along the line is taken as conserved); off by default",
    )
    add_movie_args(ap, required=False)
    return ap


def _num(v: float):
    return v if math.isfinite(v) else None


def main(argv: list[str] | None = None) -> int:
    """Runs ``jaxnodule rate``; returns the exit status.

    Raises:
        KymographError: (a ``ValueError``) for unreadable images and bad options; the
            ``jaxnodule`` dispatcher prints it as ``jaxnodule rate: error: ...``.
    """
    args = build_parser().parse_args(argv)
    from .._io import read_kymograph_image
    from .._observables import contraction_rate

    if args.line is not None:  # a movie: make the kymograph first, in one step
        kymo = kymograph_from_args(args, args.image)
    else:
        kymo = read_kymograph_image(
            args.image,
            pixel_size_um=args.pixel_size,
            frame_interval_min=args.frame_interval,
            dark=args.dark,
        )
    res = contraction_rate(
        kymo,
        threshold=args.threshold,
        window=None if args.window is None else tuple(args.window),
        min_frames=args.min_frames,
        bleach_correction=args.bleach_correction,
    )
    if args.json:
        out = {
            "rate_um_per_h": res.rate_um_per_h,
            "stderr_um_per_h": _num(res.stderr_um_per_h),
            "window_h": list(res.t_window_h),
            "n_frames": res.n_frames,
            "n_aggregates": res.n_aggregates,
            "threshold": res.threshold,
            "aggregates": [
                {
                    "track": a + 1,
                    "centre_um": _num(float(np.nanmean(0.5 * (res.left_um[a] + res.right_um[a])))),
                    "rate_um_per_h": float(r),
                    "stderr_um_per_h": _num(float(s)),
                    "n_frames": int(u.sum()),
                    "window_h": [float(res.t_h[u][0]), float(res.t_h[u][-1])],
                }
                for a, (r, s, u) in enumerate(
                    zip(res.rates_um_per_h, res.stderrs_um_per_h, res.used, strict=True)
                )
            ],
        }
        print(json.dumps(out, indent=2))
        return 0
    t0, t1 = res.t_window_h
    print(
        f"contraction rate: {res.rate_um_per_h:.4g} ± {res.stderr_um_per_h:.2g} µm/h "
        "(positive = shrinking)"
    )
    print(
        f"window: {t0:.4g}-{t1:.4g} h, {res.n_frames} frames, {res.n_aggregates} "
        f"aggregate{'s' if res.n_aggregates != 1 else ''}, threshold {res.threshold:.3g}"
    )
    if res.n_aggregates > 1:
        for a, (r, s, u) in enumerate(
            zip(res.rates_um_per_h, res.stderrs_um_per_h, res.used, strict=True)
        ):
            x = float(np.nanmean(0.5 * (res.left_um[a] + res.right_um[a])))
            print(
                f"  aggregate {a + 1} (centre ~{x:.4g} µm): {r:.4g} ± {s:.2g} µm/h, "
                f"{int(u.sum())} frames"
            )
    return 0
