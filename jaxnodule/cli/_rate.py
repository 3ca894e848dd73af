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
        type=_threshold,
        default="background",
        metavar="X",
        help="how aggregates are found: background (default: everything 5 noise widths "
        "above each frame's background), otsu (one Otsu threshold for all frames), frame "
        "(Otsu per frame), or a fraction 0-1 of the intensity range",
    )
    ap.add_argument(
        "--edge-window",
        type=int,
        default=8,
        metavar="PX",
        help="edges at half height between the background over the PX pixels outside "
        "each edge and the brightness of the aggregate's first PX pixels (default 8); "
        "0 = edges at the threshold",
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
    ap.add_argument(
        "--merge-gap",
        type=int,
        default=2,
        metavar="PX",
        help="gaps of at most PX pixels inside an aggregate are bridged (a noisy dip, not a "
        "fission; default 2, 0 = none)",
    )
    ap.add_argument(
        "--csv",
        metavar="FILE",
        help="write one row per aggregate: centre, rate, error, frames, time span, origin "
        "and fate (first frame, appeared, fusion, fission, ...)",
    )
    ap.add_argument(
        "--extents-csv",
        metavar="FILE",
        help="write one row per aggregate and frame: time, left and right edge, extent (µm) "
        "and whether the frame was fitted",
    )
    add_movie_args(ap, required=False)
    return ap


def write_csvs(res, aggregates_path=None, extents_path=None) -> None:
    """The per-aggregate table and the per-frame edges of a :class:`RateResult` as CSV."""
    import csv

    if aggregates_path is not None:
        rows = res.aggregates()
        with open(aggregates_path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows({k: ("" if v is None else v) for k, v in r.items()} for r in rows)
    if extents_path is not None:
        with open(extents_path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["aggregate", "t_h", "left_um", "right_um", "extent_um", "fitted"])
            for a in range(res.n_aggregates):
                for i in np.flatnonzero(np.isfinite(res.extent_um[a])):
                    w.writerow(
                        [
                            a + 1,
                            repr(float(res.t_h[i])),
                            repr(float(res.left_um[a, i])),
                            repr(float(res.right_um[a, i])),
                            repr(float(res.extent_um[a, i])),
                            int(res.used[a, i]),
                        ]
                    )


def _threshold(text: str):
    if text in ("background", "otsu", "frame"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: use background, otsu, frame or a number 0-1"
        ) from None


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
        merge_gap_px=args.merge_gap,
        edge_window_px=args.edge_window,
    )
    write_csvs(res, args.csv, args.extents_csv)
    events = [
        {
            "t_h": e.t_h,
            "kind": e.kind,
            "parents": [p + 1 if p >= 0 else None for p in e.parents],
            "children": [c + 1 if c >= 0 else None for c in e.children],
        }
        for e in res.events
    ]
    if args.json:
        out = {
            "rate_um_per_h": res.rate_um_per_h,
            "stderr_um_per_h": _num(res.stderr_um_per_h),
            "window_h": list(res.t_window_h),
            "n_frames": res.n_frames,
            "n_aggregates": res.n_aggregates,
            "threshold": np.asarray(res.threshold).tolist(),
            "aggregates": res.aggregates(),
            "events": events,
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
        f"aggregate{'s' if res.n_aggregates != 1 else ''}, "
        f"threshold {float(np.median(res.threshold)):.3g}"
    )
    if res.n_aggregates > 1:
        for r in res.aggregates():
            se = r["stderr_um_per_h"]
            print(
                f"  aggregate {r['aggregate']} (centre ~{r['centre_um']:.4g} µm): "
                f"{r['rate_um_per_h']:.4g} ± {'inf' if se is None else f'{se:.2g}'} µm/h, "
                f"{r['n_frames']} frames, {r['t0_h']:.3g}-{r['t1_h']:.3g} h "
                f"({r['origin']} to {r['fate']})"
            )

    def names(ids):  # "-" for a track too short to be fitted
        return ", ".join("-" if v is None else str(v) for v in ids)

    for e in events:
        print(f"  {e['kind']} at {e['t_h']:.3g} h: {names(e['parents'])} -> {names(e['children'])}")
    return 0
