"""Morphology at equal density contrast S for F*/F0 = 4, 2, 1, 0.5 (Fig. Ftgt).

The paper compares morphologies at equal S, not at equal time: for F* < F0 the layer
patterns slowly (S = 1.1 at 16 h for F* = 0.5), so each F* runs until every seed has
passed the largest reference S or ``--t-max`` hours. At the first frame with
S ≥ S_ref, the script measures
* the edge contrast (:func:`jaxnodule.edge_contrast`: local density of the cells within
  1 d0 of a cell-free area over that of the cells farther than 2 d0 from it; the paper's
  claim "for F* < F0, dense clusters sit at the boundary of cell-free areas" means > 1
  and larger for F* < F0),
* the cell-free fraction, and
* :func:`jaxnodule.rim_stats`: rim enrichment (density of the cells next to a cell-free
  area over that of all cells), interior fraction (cells farther than 2 d0 from every
  cell-free area: "density remains low far from such boundaries") and the coefficient
  of variation of the local density ("for F* > F0 the density is more uniformly high").
It prints mean ± s.e.m. over the seeds that reached S_ref and writes a JSON.

Run:  python benchmarks/equal_s_morphology.py [--seeds 3 --s-ref 1.5 2.0 --t-max 96]
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--f-star", type=float, nargs="+", default=[4.0, 2.0, 1.0, 0.5])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--s-ref", type=float, nargs="+", default=[1.5, 2.0])
    ap.add_argument("--t-max", type=float, default=96.0, help="hours")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--box", type=float, default=20.0)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--positions", default=None, help="npz file for the configurations at each S_ref"
    )
    args = ap.parse_args(argv)
    saved = {}
    cfg = jn.SimConfig(box=args.box, leap_tau=args.leap_tau, save_every=3.0)
    s_max = max(args.s_ref)
    results = {}
    for fs in args.f_star:
        p = jn.Params(F_star=fs)
        rows = {s: [] for s in args.s_ref}
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            state = jn.init_state(seed, args.n, args.box, p)
            carry, frames_r, frames_s, frames_t = None, [], [], []

            def keep(frames, c, frames_r=frames_r, frames_s=frames_s, frames_t=frames_t):
                frames_r.extend(frames.r)
                frames_s.extend(frames.S)
                frames_t.extend(frames.t)

            # 16 h chunks until S passes s_max (a finished chunk is never recomputed)
            done_h = 0.0
            resume = None
            while done_h < args.t_max and (not frames_s or max(frames_s) < s_max):
                t_end = min(args.t_max, done_h + 16.0) * jn.PER_HOUR
                traj = jn.simulate(p, state, t_end_h=t_end / jn.PER_HOUR, config=cfg, resume=resume)
                keep(traj.frames, None)
                carry = traj.final
                resume = (carry, len(frames_s))
                done_h = t_end / jn.PER_HOUR
            s_arr = np.asarray(frames_s)
            for s_ref in args.s_ref:
                hit = np.flatnonzero(s_arr >= s_ref)
                if hit.size == 0:
                    continue
                k = int(hit[0])
                r = np.asarray(frames_r[k])
                saved[f"F{fs:g}_S{s_ref:g}_seed{seed}"] = r
                holes = jn.hole_mask(r, args.box)
                rim = jn.rim_stats(r, args.box, holes=holes)
                rows[s_ref].append(
                    {
                        "seed": seed,
                        "t_h": float(frames_t[k]) / jn.PER_HOUR,
                        "S": float(s_arr[k]),
                        "edge_contrast": float(jn.edge_contrast(r, args.box, holes=holes)),
                        "cell_free": float(holes.mean()),
                        "rim_enrichment": rim.rim_enrichment,
                        "interior_fraction": rim.interior_fraction,
                        "density_cv": rim.density_cv,
                    }
                )
            print(
                f"F*={fs:g} seed {seed}: ran {done_h:.0f} h, S_max {s_arr.max():.2f} "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        results[fs] = rows
    print(f"\nMorphology at equal S (N = {args.n}, L = {args.box:g}, leap {args.leap_tau}, ")
    print(f"{args.seeds} seeds, ≤ {args.t_max:g} h); mean ± s.e.m. over seeds that reached S\n")
    print(
        "| F*/F0 | S_ref | seeds | time (h) | edge contrast | cell-free fraction | "
        "rim enrichment | interior fraction | density CV |"
    )
    print("|---|---|---|---|---|---|---|---|---|")

    def ms(v):
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return "—"
        if v.size == 1:
            return f"{v[0]:.2f}"
        return f"{v.mean():.2f} ± {v.std(ddof=1) / np.sqrt(v.size):.2f}"

    for fs, rows in results.items():
        for s_ref, rr in rows.items():
            print(
                f"| {fs:g} | {s_ref:g} | {len(rr)} | {ms([x['t_h'] for x in rr])} | "
                f"{ms([x['edge_contrast'] for x in rr])} | {ms([x['cell_free'] for x in rr])} | "
                f"{ms([x['rim_enrichment'] for x in rr])} | "
                f"{ms([x['interior_fraction'] for x in rr])} | "
                f"{ms([x['density_cv'] for x in rr])} |"
            )
    if args.positions:
        np.savez_compressed(args.positions, **saved)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({str(k): {str(s): v for s, v in r.items()} for k, r in results.items()}, fh)


if __name__ == "__main__":
    main()
