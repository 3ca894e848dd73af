"""Do nodules spread when contractility is released? Soft cores compared at equal S.

An exploration for the Y27632 observation of Fig. dev_ROCK ("nodules flatten and extend
laterally while the inhibitor is present"). In the 2D model a pile of cells shows up as
a patch of density above 1 per d0²; with F* low the links only relax, and the one
outward force is the soft core (d_core, k_rep). An earlier comparison
(``rock_soft_core.py``) released the layers at a fixed time, so a larger core also meant
less patterning before the release. Here every layer contracts at F* = 2 F0 until its
density contrast first reaches ``--s-ref``, so that all layers start the release from
the same S. Then F* = 0.1 F0 for ``--low-h`` hours, and then F* = 2 again for
``--after-h`` hours.

Measured at the release and after it:

* S, the density contrast;
* hole fraction: the cell-free area fraction (``jaxnodule.hole_fraction``). Lateral
  spreading into the cell-free space lowers it;
* rho90: the 90th percentile of the local density (cells per d0², R = 1.5). Piles that
  flatten lower it;
* clusters at a fixed threshold (1.5x the mean density): count, mean area (d0²) and
  mean radius of gyration (d0).

Run:  python benchmarks/rock_equal_s.py [--n 400 --box 20 --seeds 0 1 2]
      [--variants 0.5:50 0.65:50 0.8:50] [--s-ref 2.5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402


def measure(r, s, box, thr):
    cs = jn.clusters(r, box, density_threshold=thr)
    rho = jn.local_density(r, box)
    return dict(
        S=float(s),
        hole_fraction=jn.hole_fraction(r, box),
        rho90=float(np.percentile(rho, 90)),
        clusters=int(cs.count),
        mean_area=float(cs.mean_area) if cs.count else float("nan"),
        mean_rg=float(cs.mean_rg) if cs.count else float("nan"),
    )


def run_one(p, seed, args, cfg, thr):
    """Contract until S >= s_ref (checked every hour), then release and restore."""
    hour = jn.PER_HOUR
    per_h = int(round(hour / cfg.save_every))
    tr = jn.simulate(p, seed=seed, n=args.n, t_end_h=hour / jn.PER_HOUR, config=cfg)
    carry, frames = tr.final, int(round(hour / cfg.save_every))
    t_h = 1
    while float(tr.frames.S[-1]) < args.s_ref and t_h < args.max_h:
        t_h += 1
        tr = jn.simulate(
            p, t_end_h=(t_h * hour) / jn.PER_HOUR, config=cfg, resume=(carry, frames + 1)
        )
        carry, frames = tr.final, frames + per_h
    if float(tr.frames.S[-1]) < args.s_ref:
        return None
    first = measure(tr.frames.r[-1], tr.frames.S[-1], args.box, thr)
    rows = [dict(phase="release", t_h=t_h, **first)]
    low = p._replace(F_star=args.f_low)
    for phase, params, hours in (("low", low, args.low_h), ("after", p, args.after_h)):
        tr = jn.simulate(
            params,
            t_end_h=((t_h + hours) * hour) / jn.PER_HOUR,
            config=cfg,
            resume=(carry, frames + 1),
        )
        for k in range(per_h * args.every_h - 1, hours * per_h, per_h * args.every_h):
            rows.append(
                dict(
                    phase=phase,
                    t_h=t_h + (k + 1) // per_h,
                    **measure(tr.frames.r[k], tr.frames.S[k], args.box, thr),
                )
            )
        carry, frames, t_h = tr.final, frames + hours * per_h, t_h + hours
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--box", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="+", default=["0.5:50", "0.65:50", "0.8:50"],
                    help="d_core:k_rep pairs")  # fmt: skip
    ap.add_argument("--s-ref", type=float, default=2.5)
    ap.add_argument("--max-h", type=int, default=48)
    ap.add_argument("--f-low", type=float, default=0.1)
    ap.add_argument("--low-h", type=int, default=12)
    ap.add_argument("--after-h", type=int, default=8)
    ap.add_argument("--every-h", type=int, default=4)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cfg = jn.SimConfig(box=args.box, leap_tau=args.leap_tau, save_every=1.0)
    thr = 1.5 * args.n / args.box**2
    out = []
    print("| d_core | k_rep | seed | phase | t (h) | S | hole frac | rho90 | clusters | "
          "mean area | mean Rg |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for v in args.variants:
        dcore, krep = (float(x) for x in v.split(":"))
        p = jn.Params(F_star=2.0, d_core=dcore, k_rep=krep)
        for seed in args.seeds:
            rows = run_one(p, seed, args, cfg, thr)
            if rows is None:
                print(f"| {dcore:g} | {krep:g} | {seed} | S < {args.s_ref} by {args.max_h} h |")
                continue
            for row in rows:
                print(
                    f"| {dcore:g} | {krep:g} | {seed} | {row['phase']} | {row['t_h']} | "
                    f"{row['S']:.2f} | {row['hole_fraction']:.3f} | {row['rho90']:.2f} | "
                    f"{row['clusters']} | {row['mean_area']:.1f} | {row['mean_rg']:.2f} |",
                    flush=True,
                )
                out.append(dict(d_core=dcore, k_rep=krep, seed=seed, **row))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(args=vars(args), rows=out), f, indent=1)


if __name__ == "__main__":
    main()
