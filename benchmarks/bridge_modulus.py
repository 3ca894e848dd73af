"""The layer's elastic modulus Ẽ(ρ) = λ + 2μ on the paper's random layer, over densities.

For each density ρ (cells per d0²) and seed: the paper's stress-free random layer
(``init_state``, N cells in L = (N/ρ)^(1/2), d_min, d_max = 2, fixed band 1 d0), a uniaxial
step strain ε_xx = ±1e-3, 2e-3 through the fixed band, relaxation with every event,
adaptation and the substrate off, and the virial stress over the window inset d_max from
the band (``elastic_modulus``; docs/bridge.md). N is the same at every density (one
compilation); ρ changes L.

Printed per density (moduli in F0/d0, force per unit length; the 1D continuum's Ẽ, a
force, is this per d0 of width):

* C11 = λ + 2μ and C12 = λ, mean ± s.e. over seeds;
* ``affine``: the affine bound of the same layers (rotations relaxed), and C11/affine;
* ``lattice``: the triangular-lattice closed form at ρ, 3√3 k/4 + 3 g ρ/4;
* ``links``: the link-density estimate (3/8) k n_l⟨ℓ²⟩ (single chain k d0 times the areal
  factor (3/8) n_l⟨ℓ²⟩ d0 of isotropic affine springs), with n_l⟨ℓ²⟩ of the layer;
* ``chain``: the docs' single-chain Ẽ = k d0 (n_⊥ = 1), and its n_⊥ ∝ ρ reading k d0 ρ;
* the largest linearity error over seeds.

``--similar`` scales d_min, d_max and the band with the spacing ρ^(-1/2) instead, so the
layers differ only by a dilation: the spring part of C11 is then the same at every ρ and
only the bending part (∝ g ρ) changes.

The (density, seed) layers are independent tasks (``modulus_ensemble``): ``--executor dask``
measures them on a local Dask cluster (``--workers``) or an existing one (``--scheduler``),
with the same numbers as in process (docs/distributed.md).

Run:  python benchmarks/bridge_modulus.py [--n 400 --densities 0.6,0.7,0.8,0.9,1.0 --seeds 16]
      [--similar] [--json out.json] [--executor dask [--workers 2 | --scheduler ADDR]]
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
from jaxnodule.internal import (  # noqa: E402
    make_executor,
    modulus_ensemble,
    triangular_lattice_moduli,
)


def measure(n, density, seeds, params, margin=None, strain=1e-3, similar=False, executor=None):
    """Per-seed results at one density; returns a JSON-ready dict.

    With ``similar`` the lengths d_min, d_max and the fixed band (and ``margin``) scale with
    the spacing, ρ^(-1/2), so that layers at all densities are the same up to a dilation.
    """
    box = math.sqrt(n / density)
    if similar:
        s = density**-0.5
        params = params._replace(
            d_min=params.d_min * s, d_max=params.d_max * s, fixed_band=params.fixed_band * s
        )
        margin = None if margin is None else margin * s
    t0 = time.perf_counter()
    results = modulus_ensemble(
        params,
        n=n,
        densities=[density],
        seeds=range(seeds),
        executor=executor,
        margin=margin,
        strain=strain,
    )[0]
    per_seed = [
        {
            "seed": seed,
            "c11": r.modulus,
            "c12": r.c12,
            "hooke_c11": r.hooke.c11,
            "bending_c11": r.bending.c11,
            "affine_c11": r.affine.total.c11,
            "chain_factor": r.affine.chain_factor,
            "link_density": r.affine.link_density,
            "linearity_error": r.linearity_error,
            "asymmetry": r.asymmetry,
            "n_cells": r.n_cells,
        }
        for seed, r in enumerate(results)
    ]
    wall = time.perf_counter() - t0

    def stat(key):
        v = np.array([row[key] for row in per_seed])
        return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0

    k = float(params.k)
    return {
        "density": density,
        "box": box,
        "d_min": float(params.d_min),
        "d_max": float(params.d_max),
        "seeds": seeds,
        "c11": stat("c11"),
        "c12": stat("c12"),
        "hooke_c11": stat("hooke_c11"),
        "bending_c11": stat("bending_c11"),
        "affine_c11": stat("affine_c11"),
        "ratio_affine": float(np.mean([row["c11"] / row["affine_c11"] for row in per_seed])),
        "chain_factor": stat("chain_factor"),
        "lattice_c11": triangular_lattice_moduli(params, density).c11,
        "link_estimate": 0.375 * k * stat("chain_factor")[0],
        "single_chain": k,
        "single_chain_rho": k * density,
        "linearity_error_max": max(row["linearity_error"] for row in per_seed),
        "n_cells": stat("n_cells")[0],
        "wall_s": wall,
        "per_seed": per_seed,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--densities", default="0.6,0.7,0.8,0.9,1.0")
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--d-min", type=float, default=None, help="default: Params().d_min")
    ap.add_argument("--margin", type=float, default=None, help="window inset, default d_max")
    ap.add_argument("--strain", type=float, default=1e-3)
    ap.add_argument(
        "--similar",
        action="store_true",
        help="scale d_min, d_max, fixed band and margin with the spacing rho^-1/2",
    )
    ap.add_argument("--json", default=None)
    ap.add_argument("--executor", choices=("inprocess", "dask"), default=None)
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address")
    ap.add_argument("--workers", type=int, default=None, help="local Dask workers")
    args = ap.parse_args(argv)
    executor = make_executor(args.executor, scheduler=args.scheduler, workers=args.workers)
    params = jn.Params() if args.d_min is None else jn.Params(d_min=args.d_min)
    densities = [float(x) for x in args.densities.split(",")]
    print(
        f"N={args.n}, seeds={args.seeds}, d_min={params.d_min}, d_max={params.d_max}, "
        f"k={params.k}, g={params.g}, strain={args.strain}"
        f"{' (lengths scaled by rho^-1/2)' if args.similar else ''}; moduli in F0/d0"
    )
    head = (
        f"{'rho':>5s} {'L':>6s} {'cells':>5s} {'C11 (meas)':>14s} {'C12 (meas)':>13s} "
        f"{'affine':>7s} {'C11/aff':>7s} {'lattice':>7s} {'links':>6s} {'nl<l2>':>6s} "
        f"{'k d0':>5s} {'k d0 rho':>8s} {'lin err':>8s} {'wall s':>6s}"
    )
    print(head)
    print("-" * len(head))
    rows = []
    with executor:
        for rho in densities:
            row = measure(
                args.n, rho, args.seeds, params, args.margin, args.strain, args.similar, executor
            )
            rows.append(row)
            c11, c12 = row["c11"], row["c12"]
            print(
                f"{rho:5.2f} {row['box']:6.2f} {row['n_cells']:5.0f} "
                f"{c11[0]:7.2f} ± {c11[1]:4.2f} {c12[0]:6.2f} ± {c12[1]:4.2f} "
                f"{row['affine_c11'][0]:7.2f} {row['ratio_affine']:7.3f} {row['lattice_c11']:7.2f} "
                f"{row['link_estimate']:6.2f} {row['chain_factor'][0]:6.3f} "
                f"{row['single_chain']:5.1f} {row['single_chain_rho']:8.1f} "
                f"{row['linearity_error_max']:8.1e} {row['wall_s']:6.1f}",
                flush=True,
            )
    if args.json:
        meta = {
            "n": args.n,
            "seeds": args.seeds,
            "strain": args.strain,
            "margin": args.margin,
            "similar": args.similar,
            "params": params._asdict(),
            "device": str(jax.devices()[0]),
        }
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
