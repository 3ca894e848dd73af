"""The steady tension σ*(ρ) of the remodelling layer, and its slope σ*'(ρ0)ρ0.

For each density ρ and seed: the paper's random layer (N cells in L = (N/ρ)^(1/2)) runs the
whole rule set except the anchor drift (``steady_tension``; docs/bridge.md): links turn
over and adapt, the layer cannot flow. The isotropic virial stress of links and soft core
over the interior window is averaged over frames after ``--t-burn``.

Printed per density, mean ± s.e. over independent seeds (one number per seed, so the
frames' autocorrelation does not enter the error):

* σ* measured, and over the late half of the averaged frames only (a drift between the
  two says the layer is not yet steady); its Hooke, bending and soft-core parts;
* the tension-network estimate (1/2A) Σ w F* d of the same links, and the mean tension;
* links per area; removals and insertions after the burn-in (steady state: equal within
  their Poisson error);
* the docs' assumed σ* = F* ρ d0.

Then the slope σ*'ρ0 at ρ0 = 1 from a weighted straight line through the densities, with
its standard error, beside the docs' F* (the instability needs σ*' > 0).

Run:  python benchmarks/bridge_steady_tension.py [--n 144 --densities 0.7,0.85,1.0
      --seeds 4 --hours 8 --leap-tau 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import steady_tension, summarise  # noqa: E402


def measure(n, density, params, seeds, t_end, t_burn, leap_tau):
    per_seed = []
    t0 = time.perf_counter()
    for seed in seeds:
        r = steady_tension(
            params, n=n, density=density, seed=seed, t_end=t_end, t_burn=t_burn, leap_tau=leap_tau
        )
        keep = r.t >= t_burn
        late = r.t >= 0.5 * (t_burn + t_end)
        per_seed.append(
            {
                "seed": int(seed),
                "sigma": r.sigma,
                "sigma_late": float(r.stress[late].mean()),
                "hooke": float(r.hooke[keep].mean()),
                "bending": float(r.bending[keep].mean()),
                "repulsion": float(r.repulsion[keep].mean()),
                "tension_net": r.tension_net,
                "mean_tension": float(r.mean_tension[keep].mean()),
                "links_per_area": float(r.links_per_area[keep].mean()),
                "links_per_area_start": float(r.links_per_area[0]),
                "removals": r.removals,
                "insertions": r.insertions,
                "removals_after_burn": r.removals_after_burn,
                "insertions_after_burn": r.insertions_after_burn,
            }
        )
    wall = time.perf_counter() - t0
    out = summarise(per_seed)
    out.update(
        density=density,
        assumed_sigma=float(params.F_star * density),
        seeds=len(per_seed),
        wall_s=wall,
        per_seed=per_seed,
    )
    return out


def slope(rows, rho0=1.0, key="sigma"):
    """Weighted straight line σ*(ρ) = a + b (ρ − ρ0); returns (b ρ0, s.e.)."""
    x = np.array([r["density"] for r in rows]) - rho0
    y = np.array([r[key][0] for r in rows])
    se = np.array([max(r[key][1], 1e-12) for r in rows])
    w = 1.0 / se**2
    basis = np.stack([np.ones_like(x), x], axis=1)
    cov = np.linalg.inv(basis.T @ (basis * w[:, None]))
    coef = cov @ (basis.T @ (w * y))
    return float(coef[1] * rho0), float(math.sqrt(cov[1, 1]) * rho0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=144)
    ap.add_argument("--densities", default="0.7,0.85,1.0")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--hours", type=float, default=8.0)
    ap.add_argument("--burn-hours", type=float, default=3.0)
    ap.add_argument("--leap-tau", type=float, default=0.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    t_end, t_burn = 6.0 * args.hours, 6.0 * args.burn_hours
    print(
        f"N={args.n}, seeds={args.seeds}, {args.hours} h (averaged after {args.burn_hours} h), "
        f"{'exact mode' if args.leap_tau == 0 else f'leap tau={args.leap_tau}'}, "
        f"F*={params.F_star}, anchors fixed; stresses F0/d0"
    )
    head = (
        f"{'rho':>5s} {'sigma* (meas)':>15s} {'late half':>15s} {'hooke':>6s} {'bend':>6s} "
        f"{'core':>6s} {'F* net':>6s} {'<F>':>5s} {'links/A':>13s} {'start':>5s} {'rem':>6s} "
        f"{'ins':>6s} {'F*rho':>5s} {'wall s':>6s}"
    )
    print(head)
    print("-" * len(head))
    rows = []
    for rho in (float(x) for x in args.densities.split(",")):
        row = measure(args.n, rho, params, range(args.seeds), t_end, t_burn, args.leap_tau)
        rows.append(row)
        s, la = row["sigma"], row["links_per_area"]
        print(
            f"{rho:5.2f} {s[0]:6.3f} ± {s[1]:6.3f} "
            f"{row['sigma_late'][0]:6.3f} ± {row['sigma_late'][1]:6.3f} {row['hooke'][0]:6.3f} "
            f"{row['bending'][0]:6.3f} {row['repulsion'][0]:6.3f} {row['tension_net'][0]:6.3f} "
            f"{row['mean_tension'][0]:5.2f} {la[0]:6.3f} ± {la[1]:5.3f} "
            f"{row['links_per_area_start'][0]:5.2f} {row['removals_after_burn'][0]:6.0f} "
            f"{row['insertions_after_burn'][0]:6.0f} {row['assumed_sigma']:5.2f} "
            f"{row['wall_s']:6.1f}",
            flush=True,
        )
    b, b_se, bl, bl_se = (None, None, None, None)
    if len(rows) >= 2:
        b, b_se = slope(rows)
        bl, bl_se = slope(rows, key="sigma_late")
        print(
            f"\nsigma*'(rho0) rho0 at rho0 = 1: {b:.3f} ± {b_se:.3f} F0/d0 after the burn-in, "
            f"{bl:.3f} ± {bl_se:.3f} over the late half (docs' assumption F* = {params.F_star})"
        )
    if args.json:
        meta = {
            "n": args.n,
            "seeds": args.seeds,
            "hours": args.hours,
            "burn_hours": args.burn_hours,
            "leap_tau": args.leap_tau,
            "params": params._asdict(),
            "device": str(jax.devices()[0]),
        }
        out = {"meta": meta, "rows": rows, "slope": [b, b_se], "slope_late": [bl, bl_se]}
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
