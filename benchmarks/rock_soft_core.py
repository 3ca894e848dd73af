"""Does releasing contractility spread nodules? The ROCK-inhibitor step at two soft cores.

An exploration for the Y27632 claim of Fig. dev_ROCK ("nodules flatten and spread
laterally while F* is low"). The layer contracts at F* = 2 F0 for 8 h, then F* drops to
0.1 F0 (the rock_inhibitor scene's value) for 12 h. With F* low the links only relax;
the one outward force in the model is the soft core. So this script compares the core
diameter d_core = 0.5 d0 (default) with a larger one. Clusters use a fixed density
threshold (1.5x the mean density), so that they are comparable over time. A cluster
count that falls to 0 means that the dense nodules have spread below the threshold.

Run:  python benchmarks/rock_soft_core.py [--n 100 --box 10 --seeds 0 1 --d-core 0.5 0.8]
"""

from __future__ import annotations

import argparse

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--box", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--d-core", type=float, nargs="+", default=[0.5, 0.8])
    ap.add_argument("--leap-tau", type=float, default=0.5)
    args = ap.parse_args(argv)
    cfg = jn.SimConfig(box=args.box, leap_tau=args.leap_tau, save_every=3.0)
    thr = 1.5 * args.n / args.box**2
    print("| d_core | seed | t (h) | S | clusters | mean Rg (d0) | mean area (d0²) |")
    print("|---|---|---|---|---|---|---|")
    for dcore in args.d_core:
        p = jn.Params(F_star=2.0, d_core=dcore)
        low = p._replace(F_star=0.1)
        for seed in args.seeds:
            tr = jn.simulate(
                p,
                seed=seed,
                n=args.n,
                t_end_h=20,
                config=cfg,
                schedule_h=[(8, low)],
            )
            for th in (8, 12, 20):
                k = int(round(th * jn.PER_HOUR / cfg.save_every))
                r = np.asarray(tr.frames.r[k])
                cs = jn.clusters(r, args.box, density_threshold=thr)
                print(
                    f"| {dcore:g} | {seed} | {th} | {float(tr.frames.S[k]):.2f} | {cs.count} | "
                    f"{cs.mean_rg:.2f} | {cs.mean_area:.1f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
