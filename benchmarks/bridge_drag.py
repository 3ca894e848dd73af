"""The substrate drag α̃ of the paper's random layer, and where the quasi-static picture fails.

For each density ρ and seed: the paper's random layer (N cells, L = (N/ρ)^(1/2)), its
modulus Ẽ = C11 measured by ``elastic_modulus``, then ``drag_relaxation``: the free cells'
anchors displaced by longitudinal modes m = 1, 2, 3, 5 (u⁰_x ∝ sin(mπ(x − x_a)/(x_b − x_a))),
and the model run with only the substrate's anchor drift (docs/bridge.md). Printed per
(ρ, m), mean ± s.e. over independent seeds:

* the decay rate s(q) measured and predicted, γ K/(k0 + K) with K = Ẽ q²/ρ, at the event
  loop's split step; their ratio;
* K from the cells' lag behind their anchors, u/u⁰ = k0/(k0 + K), against Ẽ q²/ρ: the
  layer's softening at the cell scale;
* α̃_eff = Ẽ q²/s, what a continuum fit of the rate would call the drag, and the
  quasi-static α̃ = α̃_eff/(1 + Ẽq²/(ρk0)), beside the docs' F0 ρ/(α d0).

``--dt-caps`` repeats ρ = 1 at other split steps (the knob's cost and effect).

Run:  python benchmarks/bridge_drag.py [--n 400 --densities 0.8,1.0 --seeds 8
      --dt-cap 0.05 --dt-caps 0.25] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    drag_predicted_rate,
    drag_relaxation,
    elastic_modulus,
    summarise,
)

MODES = (1, 2, 3, 5)


def measure(n, density, params, seeds, dt_cap):
    box = math.sqrt(n / density)
    rows = {m: [] for m in MODES}
    t0 = time.perf_counter()
    for seed in seeds:
        state = jn.init_state(seed=seed, n=n, box=box, params=params)
        c11 = elastic_modulus(state, params, box=box).modulus
        for r in drag_relaxation(state, params, box=box, modes=MODES, dt_cap=dt_cap):
            kq = c11 * r.q**2 / r.density
            lag = r.cell_amplitude[0] / r.amplitude[0]
            a_eff = c11 * r.q**2 / r.rate
            rows[r.mode].append(
                {
                    "seed": int(seed),
                    "q": r.q,
                    "rate": r.rate,
                    "predicted": drag_predicted_rate(r.q, c11, r.density, params, dt=dt_cap),
                    "ratio": r.rate / drag_predicted_rate(r.q, c11, r.density, params, dt=dt_cap),
                    "k_lag": float(params.k0) * (1.0 / lag - 1.0),
                    "k_modulus": kq,
                    "alpha_eff": a_eff,
                    "alpha_qs": a_eff / (1.0 + kq / float(params.k0)),
                    "assumed": float(params.F0) * r.density / float(params.alpha),
                    "misfit": r.misfit,
                    "c11": c11,
                }
            )
    wall = time.perf_counter() - t0
    out = []
    for m in MODES:
        row = summarise(rows[m])
        row.update(density=density, mode=m, dt_cap=dt_cap, seeds=len(seeds), per_seed=rows[m])
        out.append(row)
    return out, wall


def _print(rows, wall):
    for row in rows:
        print(
            f"{row['density']:4.2f} {row['dt_cap']:5.2f} {row['mode']:2d} {row['q'][0]:6.3f} "
            f"{row['rate'][0]:7.4f} ± {row['rate'][1]:6.4f} {row['predicted'][0]:7.4f} "
            f"{row['ratio'][0]:6.3f} ± {row['ratio'][1]:5.3f} "
            f"{row['k_lag'][0]:6.3f} {row['k_modulus'][0]:6.3f} "
            f"{row['alpha_eff'][0]:6.2f} {row['alpha_qs'][0]:6.2f} ± {row['alpha_qs'][1]:4.2f} "
            f"{row['assumed'][0]:6.2f} {row['misfit'][0]:7.1e}",
            flush=True,
        )
    print(f"   ({wall:.0f} s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--densities", default="0.8,1.0")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--dt-cap", type=float, default=0.05)
    ap.add_argument("--dt-caps", default="0.25", help="other split steps at rho = 1")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    print(
        f"N={args.n}, seeds={args.seeds}, alpha={params.alpha}, k0={params.k0}, "
        f"gamma = alpha k0 d0/F0 = {params.alpha * params.k0 / params.F0:g} per unit"
    )
    head = (
        f"{'rho':>4s} {'dt':>5s} {'m':>2s} {'q':>6s} {'s (meas)':>16s} {'pred':>7s} "
        f"{'ratio':>13s} {'K lag':>6s} {'Eq2/r':>6s} {'a_eff':>6s} {'alpha~ (qs)':>13s} "
        f"{'F0r/a':>6s} {'misfit':>7s}"
    )
    print(head)
    print("-" * len(head))
    all_rows, dt_rows = [], []
    seeds = range(args.seeds)
    for rho in (float(x) for x in args.densities.split(",")):
        rows, wall = measure(args.n, rho, params, seeds, args.dt_cap)
        all_rows += rows
        _print(rows, wall)
    for dt in (float(x) for x in args.dt_caps.split(",") if x):
        rows, wall = measure(args.n, 1.0, params, seeds, dt)
        dt_rows += rows
        _print(rows, wall)
    if args.json:
        meta = {
            "n": args.n,
            "seeds": args.seeds,
            "dt_cap": args.dt_cap,
            "params": params._asdict(),
            "device": str(jax.devices()[0]),
        }
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": all_rows, "dt_rows": dt_rows}, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
