"""Exact mode with CG's Hessian-vector products formed two ways, interleaved in one process.

``NewtonCG(products="jvp")`` forms each product as a forward-mode derivative of the
gradient at x; ``products="linearize"`` linearises the gradient once per Newton step and
reuses the stored intermediates. The two give the same products to rounding, so the
same trajectory (the event counts must agree, the final positions to ~1e-14 d0).

Both loops are compiled in this one process (the solver is part of the loop's static
configuration, and the simulation keeps several compiled loops), and the timed runs
alternate between them, so that both see the same machine: on the shared 2-core machine
the speed drifts by up to 1.5x within minutes, which separate processes mistake for a
difference between the variants.

Printed: per variant the first call (trace, compile and a short run), every timed run,
the median, the ratio of medians and the median of the per-round ratios.

Run:  python benchmarks/hvp_form.py [--hours 2 --rounds 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import SimConfig  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    p = jn.Params()
    variants = {v: SimConfig(solver=jn.NewtonCG(products=v)) for v in ("jvp", "linearize")}
    first, walls, finals, counts = {}, {v: [] for v in variants}, {}, {}
    for v, cfg in variants.items():
        t0 = time.perf_counter()
        jn.simulate(p, seed=args.seed, t_end_h=args.hours / 8, config=cfg)
        first[v] = time.perf_counter() - t0
    for r in range(args.rounds):
        order = list(variants) if r % 2 == 0 else list(variants)[::-1]
        for v in order:
            t0 = time.perf_counter()
            tr = jn.simulate(p, seed=args.seed, t_end_h=args.hours, config=variants[v])
            walls[v].append(time.perf_counter() - t0)
            c = tr.final.counters
            finals[v] = np.asarray(tr.final.state.particles.r)
            counts[v] = dict(
                events=int(c.removals + c.insertions),
                evals_per_solve=int(c.solver_evaluations) / max(int(c.solves), 1),
            )
    med = {v: statistics.median(w) for v, w in walls.items()}
    ratios = [b / a for a, b in zip(walls["jvp"], walls["linearize"], strict=True)]
    dr = float(np.max(np.abs(finals["jvp"] - finals["linearize"])))
    print(f"default scene, exact mode, {args.hours} h, seed {args.seed}, float64, interleaved")
    print(f"{'products':10s} {'first s':>8s} {'median s':>9s} {'events':>7s} {'evals':>6s}  runs s")
    for v in variants:
        runs = " ".join(f"{w:.2f}" for w in walls[v])
        print(
            f"{v:10s} {first[v]:8.2f} {med[v]:9.3f} {counts[v]['events']:7d} "
            f"{counts[v]['evals_per_solve']:6.1f}  {runs}"
        )
    print(f"linearize / jvp: {med['linearize'] / med['jvp']:.3f}x (medians), ", end="")
    print(f"{statistics.median(ratios):.3f}x (median of the {len(ratios)} per-round ratios)")
    print(f"max |r_jvp - r_linearize| at the end: {dr:.2e} d0")
    if args.json:
        out = dict(
            settings=vars(args),
            first_s=first,
            walls_s=walls,
            median_s=med,
            round_ratios=ratios,
            counts=counts,
            max_dr=dr,
        )
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
