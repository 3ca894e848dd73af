"""Rates measured on rendered time-lapse movies against the particle truth (issue 17, pt 5).

Each movie is rendered from a particle run (``jaxnodule.render_movie``: cells as their
density through a PSF, shot and read noise, bleaching, an illumination gradient, stage
drift), written as OME-TIFF, read back with ``read_movie``, cut along a line through
the aggregate(s) with ``movie_kymograph`` and measured with ``contraction_rate``, as a
user's movie would be. The truth is the extent of the cells along the same line
(``jaxnodule.particle_extent``), fitted over the frames the image fit used.

Movies:

* ``patch-K``: a free square patch of 64 cells (8 d0 = 80 µm) contracting for 3 h,
  seeds and imaging settings varied (bleaching 20-50 %, gradient 20-40 %, photons
  150-600 per pixel, drift);
* ``ring-K``: fusion. A free ring of cells (``annulus_state``: radii 1.8 and 5 d0)
  contracting for 6 h. Its hoop tension closes the hole while the ring's width contracts,
  so a line along a diameter crosses two bands, the ring's two sides, that fuse. The
  truth of a side is the extent of the band's cells on that side of the ring's centroid;
  after the fusion, of all of them. Two free patches 1-3 d0 apart, with or without a
  bridge of cells, or a dumbbell cut off-centre, did not fuse: each lobe contracts
  towards its own centre and the gap widens.

Each movie is measured twice: with the default method (a detection threshold per frame
and half-height edges) and with the method before it (one Otsu threshold for all frames,
edges at the threshold), as the comparison.

Usage::

    python benchmarks/rendered_movies.py --json docs/results/rendered_movies.json
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    annulus_state,
    patch_state,
    positions_um,
)

PATCHES = [  # seed, microscope overrides
    (0, {}),
    (1, {"bleach": 0.5, "gradient": 0.4}),
    (2, {"bleach": 0.2, "gradient": 0.2, "photons": 150.0}),
    (3, {"photons": 600.0, "drift_um_per_h": (-3.0, 2.0)}),
    (4, {"bleach": 0.4, "psf_sigma_um": 3.0}),
    (5, {"gradient": 0.4, "background": 0.3}),
]
RING = (1.8, 5.0, 6.0)  # inner, outer radius (d0), hours
RINGS = [(0, {}), (1, {"reach_um": 5.0}), (2, {"bleach": 0.4, "gradient": 0.4})]
WIDTH_PX = 5
METHODS = {"default": {}, "before": {"threshold": "otsu", "edge_window_px": 0}}


def ring_truth(p_um, line_um, width_um, reach_um):
    """Extents (T,) of a ring's two sides and of the whole along the line, µm.

    A side is the band's cells on that side of the ring's centroid (projected on the
    line): before the hole closes the centroid lies in it, so each side is one of the two
    bands; the whole is their union, the band after the fusion."""
    p = np.asarray(p_um, float)
    a, b = (np.asarray(v, float) for v in line_um)
    u = (b - a) / np.hypot(*(b - a))
    s = (p - a) @ u
    d = np.abs((p - a) @ np.array([-u[1], u[0]]))
    band = d <= 0.5 * width_um + reach_um
    s_c = ((p.mean(axis=1) - a) @ u)[:, None]

    def ext(mask):
        lo = np.where(mask, s, np.inf).min(axis=1)
        hi = np.where(mask, s, -np.inf).max(axis=1)
        return np.where(mask.any(axis=1), hi - lo + 2 * reach_um, np.nan)

    return ext(band & (s < s_c)), ext(band & (s > s_c)), ext(band), s_c[:, 0]


def measure(movie_path, line, frames_r, t, microscope, ring=False):
    """Image rates (both methods) and the particle truth on the frames each used."""
    movie = jn.read_movie(movie_path)
    ky = jn.movie_kymograph(movie, line, width=WIDTH_PX)
    p = positions_um(frames_r, t, microscope)
    # pixel centres sit at integer coordinates: µm = (pixel + ½) · pixel size
    line_um = (np.asarray(line) + 0.5) * microscope.pixel_size_um
    th = np.asarray(t) / jn.PER_HOUR
    out = {}
    for name, kw in METHODS.items():
        res = jn.contraction_rate(ky, **kw)
        aggs = []
        for a in range(res.n_aggregates):
            u = res.used[a]
            if ring:
                left, right, whole, s_c = ring_truth(
                    p, line_um, float(WIDTH_PX), microscope.reach_um
                )
                centre = 0.5 * (res.left_um[a] + res.right_um[a])
                side = "left" if np.nanmean(centre[u] - s_c[u]) < 0 else "right"
                # a band that ends in a fusion is one side; any other is the whole ring
                piece = res.fate[a] == "fusion"
                ext = (left if side == "left" else right) if piece else whole
            else:
                ext = jn.particle_extent(p, line_um, float(WIDTH_PX), microscope.reach_um)
            truth = -float(np.polyfit(th[u], ext[u], 1)[0])
            aggs.append(
                {
                    "rate": float(res.rates_um_per_h[a]),
                    "se": float(res.stderrs_um_per_h[a]),
                    "truth": truth,
                    "n_frames": int(u.sum()),
                    "t0_h": float(th[u][0]),
                    "t1_h": float(th[u][-1]),
                    "origin": res.origin[a],
                    "fate": res.fate[a],
                }
            )
        out[name] = {
            "n_aggregates": res.n_aggregates,
            "events": [[e.t_h, e.kind] for e in res.events],
            "aggregates": aggs,
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--only", choices=("patch", "ring"), default=None)
    args = ap.parse_args(argv)
    rows = []
    tmp = Path(tempfile.mkdtemp())
    setup = jn.PatchSetup(n=64, patch=8.0, box=14.0, hours=3.0, leap_tau=args.leap_tau)
    for seed, over in PATCHES if args.only != "ring" else []:
        t0 = time.perf_counter()
        traj = jn.simulate(
            jn.Params(), patch_state(seed, setup), t_end_h=setup.hours, config=setup.config()
        )
        r, t = np.asarray(traj.frames.r), np.asarray(traj.frames.t)
        m = jn.Microscope()._replace(**over)
        path = tmp / f"patch{seed}.ome.tif"
        jn.write_movie(path, jn.render_movie(r, t, setup.box, m, seed=seed), m.pixel_size_um, 10)
        y = 0.5 * setup.box * jn.D0_UM
        line = np.array([[3.0, y], [setup.box * jn.D0_UM - 3.0, y]])
        res = measure(path, line, r, t, m)
        rows.append({"movie": f"patch-{seed}", "imaging": over, **res})
        print(f"patch-{seed} done in {time.perf_counter() - t0:.0f} s", flush=True)
    box = 2 * RING[1] + 4.0
    ring_cfg = jn.SimConfig(
        box=box,
        mechanisms=jn.Mechanisms(fixed_boundary=False),
        leap_tau=args.leap_tau,
        pair_capacity=8,
    )
    for seed, over in RINGS if args.only != "patch" else []:
        t0 = time.perf_counter()
        state = annulus_state(seed, RING[0], RING[1], box)
        traj = jn.simulate(jn.Params(), state, t_end_h=RING[2], config=ring_cfg)
        r, t = np.asarray(traj.frames.r), np.asarray(traj.frames.t)
        m = jn.Microscope()._replace(**over)
        path = tmp / f"ring{seed}.ome.tif"
        jn.write_movie(path, jn.render_movie(r, t, box, m, seed=seed), m.pixel_size_um, 10)
        y = 0.5 * box * jn.D0_UM - 0.5  # pixel centres at integers: the centre row
        line = np.array([[3.0, y], [box * jn.D0_UM - 3.0, y]])
        res = measure(path, line, r, t, m, ring=True)
        rows.append({"movie": f"ring-{seed}", "imaging": over, **res})
        print(f"ring-{seed} done in {time.perf_counter() - t0:.0f} s", flush=True)
    print(
        f"\n{'movie':10s} {'method':8s} {'agg':>3s} {'origin→fate':24s} "
        f"{'image':>14s} {'truth':>6s} {'ratio':>6s} {'z':>6s}"
    )
    ratios = {k: [] for k in METHODS}
    for row in rows:
        for name in METHODS:
            for a, g in enumerate(row[name]["aggregates"]):
                ratio = g["rate"] / g["truth"] if g["truth"] else math.nan
                z = (g["rate"] - g["truth"]) / g["se"] if g["se"] > 0 else math.nan
                if g["n_frames"] >= 6:
                    ratios[name].append(ratio)
                print(
                    f"{row['movie']:10s} {name:8s} {a + 1:3d} "
                    f"{g['origin'] + '→' + g['fate']:24s} {g['rate']:7.2f} ± {g['se']:4.2f} "
                    f"{g['truth']:6.2f} {ratio:6.3f} {z:6.2f}"
                )
    for name, rs in ratios.items():
        rs = np.asarray(rs)
        print(
            f"{name}: image/truth over {rs.size} aggregates (>= 6 frames): median "
            f"{np.median(rs):.3f}, mean {rs.mean():.3f} ± {rs.std(ddof=1) / math.sqrt(rs.size):.3f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
