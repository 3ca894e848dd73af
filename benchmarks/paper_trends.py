"""Patterning speed against F*/F0 and α over seeds (paper Fig. param), reduced size.

For each parameter set and seed, runs the full model and records S(t). Reports the mean
and standard error over seeds of S at the end and of the time at which S first reaches a
threshold. One compilation serves every run: F* and α are array leaves.

Run:  python benchmarks/paper_trends.py [--n 100 --box 10 --hours 10 --seeds 4 --out F.json]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402


def first_crossing(t, s, level):
    above = np.flatnonzero(s >= level)
    return float(t[above[0]]) if above.size else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--box", type=float, default=10.0)
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--level", type=float, default=1.5, help="S threshold")
    ap.add_argument("--out", default="paper_trends.json")
    args = ap.parse_args(argv)
    sets = [("F_star", v, {"F_star": v}) for v in (0.5, 1.0, 2.0, 4.0)]
    sets += [("alpha", v, {"alpha": v}) for v in (0.01, 0.03, 0.3)]
    cfg = jn.SimConfig(box=args.box, save_every=3.0)
    rows = []
    for name, value, over in sets:
        p = jn.Params()._replace(**over)
        s_end, t_hit, walls = [], [], []
        for seed in range(args.seeds):
            t0 = time.time()
            st = jn.init_state(seed, n=args.n, box=args.box, params=p)
            tr = jn.simulate(p, st, t_end_h=args.hours, config=cfg)
            walls.append(time.time() - t0)
            f = tr.frames
            s_end.append(float(f.S[-1]))
            t_hit.append(first_crossing(f.t / jn.PER_HOUR, f.S, args.level))
        row = dict(
            parameter=name,
            value=value,
            S_end_mean=float(np.mean(s_end)),
            S_end_sem=float(np.std(s_end, ddof=1) / np.sqrt(len(s_end))),
            t_hit_mean_h=float(np.nanmean(t_hit)),
            t_hit_n=int(np.sum(np.isfinite(t_hit))),
            wall_s=float(np.mean(walls)),
            S_end=s_end,
            t_hit_h=t_hit,
        )
        rows.append(row)
        print(
            f"{name:7s}={value:<5} S({args.hours:g} h) = {row['S_end_mean']:.3f} ± "
            f"{row['S_end_sem']:.3f}   t(S>={args.level}) = {row['t_hit_mean_h']:.2f} h "
            f"({row['t_hit_n']}/{args.seeds})   {row['wall_s']:.0f} s/run",
            flush=True,
        )
    with open(args.out, "w") as fh:
        json.dump(dict(args=vars(args), rows=rows), fh, indent=1)


if __name__ == "__main__":
    main()
