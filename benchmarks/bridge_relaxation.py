"""The stress relaxation rate C̃ of the paper's random layer, against C k d0/F*.

For each (density ρ, F*, seed): the paper's random layer (``init_state``, N cells in
L = (N/ρ)^(1/2)), relaxed with everything off, then rest-length adaptation alone for
``--t-pre`` (the fixed-topology tension network forms), a step ε_xx = ±1e-3 through the
fixed band, and the model run with rest-length adaptation only (``stress_relaxation``;
docs/bridge.md). G(t) = Δσ_xx/Δε is fitted by G∞ + (G0 − G∞) e^{−C̃ t}.

Printed per (ρ, F*), mean ± s.e. over independent seeds:

* C̃ measured and the single-chain estimate C k d0/F* of docs/continuum.md, their ratio;
* the fit's relative RMS misfit (0 for one exponential);
* G0 (instantaneous modulus of the pre-stressed layer) and G∞ (what does not relax at fixed
  topology), with G∞'s Hooke part (its own fitted plateau) beside the affine
  tension-network estimate (F*/A) Σ d c_x² c_y², and its bending part at the last frame;
* σ_xx of the unstrained tension network (fixed topology), beside F* ρ d0 (the docs'
  assumed σ*(ρ)).

``--dt-caps`` repeats one (ρ, F*) at several splitting steps of the event loop (with no
events, the step between exact adaptation and equilibrium): the knob's cost and its effect.

Run:  python benchmarks/bridge_relaxation.py [--n 400 --densities 0.6,0.8,1.0
      --f-stars 1,2,4 --seeds 8 --dt-caps 0.05,0.25,1.0 --decays 7] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import fit_exponential, stress_relaxation, summarise  # noqa: E402


def measure(n, density, params, seeds, dt_cap, decays, t_pre):
    """``decays``: run length after the step in units of 1/λ, λ = C k d0/F*."""
    box = math.sqrt(n / density)
    t_end = decays * float(params.F_star / (params.C * params.k))
    per_seed = []
    t0 = time.perf_counter()
    for seed in seeds:
        state = jn.init_state(seed=seed, n=n, box=box, params=params)
        r = stress_relaxation(
            state, params, box=box, t_end=t_end, t_pre=t_pre, save_every=0.5, dt_cap=dt_cap
        )
        per_seed.append(
            {
                "seed": int(seed),
                "rate": r.rate,
                "g0": r.g0,
                "g_inf": r.g_inf,
                "misfit": r.misfit,
                # plateaus of the parts, fitted like G itself
                "hooke_inf": fit_exponential(r.t, r.hooke)[2],
                "bending_inf": float(r.bending[-1]),
                "prestress_estimate": r.prestress_estimate,
                "sigma_net": float(r.reference[0]),
                "residual": r.residual,
            }
        )
    wall = time.perf_counter() - t0
    out = summarise(per_seed)
    out.update(
        density=density,
        F_star=float(params.F_star),
        dt_cap=dt_cap,
        predicted_rate=float(params.C * params.k / params.F_star),
        assumed_sigma=float(params.F_star * density),
        seeds=len(per_seed),
        wall_s=wall,
        per_seed=per_seed,
    )
    return out


def _print_row(row):
    rate, pred = row["rate"], row["predicted_rate"]
    print(
        f"{row['density']:4.2f} {row['F_star']:4.1f} {row['dt_cap']:5.2f} "
        f"{rate[0]:6.4f} ± {rate[1]:6.4f} {pred:6.4f} {rate[0] / pred:6.3f} "
        f"{row['misfit'][0]:7.1e} {row['g0'][0]:6.2f} ± {row['g0'][1]:4.2f} "
        f"{row['g_inf'][0]:5.2f} ± {row['g_inf'][1]:4.2f} {row['hooke_inf'][0]:5.2f} "
        f"{row['prestress_estimate'][0]:5.2f} {row['bending_inf'][0]:5.2f} "
        f"{row['sigma_net'][0]:5.2f} ± {row['sigma_net'][1]:4.2f} {row['assumed_sigma']:5.2f} "
        f"{row['wall_s']:6.1f}",
        flush=True,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--densities", default="0.6,0.8,1.0")
    ap.add_argument("--f-stars", default="1,2,4")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--dt-cap", type=float, default=0.25)
    ap.add_argument("--dt-caps", default="0.05,0.25,1.0", help="splitting-step comparison")
    ap.add_argument(
        "--decays", type=float, default=7.0, help="run length after the step, units of 1/lambda"
    )
    ap.add_argument("--t-pre", type=float, default=24.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    base = jn.Params()
    seeds = range(args.seeds)
    print(
        f"N={args.n}, seeds={args.seeds}, C={base.C:.4f}, k={base.k}, g={base.g}, "
        f"t_pre={args.t_pre} (units of 1/B), {args.decays}/lambda after the step; F0/d0"
    )
    head = (
        f"{'rho':>4s} {'F*':>4s} {'dt':>5s} {'C~ (meas)':>15s} {'Ck/F*':>6s} {'ratio':>6s} "
        f"{'misfit':>7s} {'G0':>13s} {'G_inf':>12s} {'hooke':>5s} {'est':>5s} {'bend':>5s} "
        f"{'sigma_net':>12s} {'F*rho':>5s} {'wall s':>6s}"
    )
    print(head)
    print("-" * len(head))
    rows, dt_rows = [], []
    for rho in (float(x) for x in args.densities.split(",")):
        for fs in (float(x) for x in args.f_stars.split(",")):
            row = measure(
                args.n, rho, base._replace(F_star=fs), seeds, args.dt_cap, args.decays, args.t_pre
            )
            rows.append(row)
            _print_row(row)
    if args.dt_caps:
        print("\nsplitting step (rho = 1, F* = 2, same seeds):")
        print(head)
        for dt in (float(x) for x in args.dt_caps.split(",")):
            row = measure(args.n, 1.0, base, seeds, dt, args.decays, args.t_pre)
            dt_rows.append(row)
            _print_row(row)
    if args.json:
        meta = {
            "n": args.n,
            "seeds": args.seeds,
            "t_pre": args.t_pre,
            "decays": args.decays,
            "params": base._asdict(),
            "device": str(jax.devices()[0]),
        }
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows, "dt_rows": dt_rows}, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
