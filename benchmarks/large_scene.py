"""One large scene run for 16 h with the wall time of every simulated hour.

The 10,000-cell target of issue 7: N = 10,000 at the paper's density (L = 100 d0),
leap τ = 0.5, float64. A one-frame warm-up compiles the loop (the "first call"), then
the run proceeds in 1 h chunks; after each, an ``on_chunk`` callback prints the chunk's
wall time, the cumulative wall time, the events so far and S, so a run that is stopped
early still shows where the time goes.

``--leap-substeps K`` runs the windows in K sub-steps (``SimConfig.leap_substeps``; the
default scene uses K = 2). ``--json`` writes the per-hour rows.

Run:  python benchmarks/large_scene.py [--n 10000 --hours 16 --leap-tau 0.5
      --leap-substeps 1 --seed 0 --json OUT]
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
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--hours", type=float, default=16.0)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--leap-substeps", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    box = float(np.sqrt(args.n))
    p = jn.Params()
    cfg = jn.SimConfig(
        box=box, leap_tau=args.leap_tau, leap_substeps=args.leap_substeps, save_every=3.0
    )
    t0 = time.perf_counter()
    st = jn.init_state(args.seed, args.n, box, p)
    print(f"init {time.perf_counter() - t0:.1f} s", flush=True)
    t0 = time.perf_counter()
    jn.simulate(p, st, t_end_h=0.5, config=cfg, chunk_frames=2)
    first_call = time.perf_counter() - t0
    print(f"first call {first_call:.1f} s", flush=True)
    t_start = time.perf_counter()
    last = [t_start]
    rows = []

    def report(frames, carry):
        now = time.perf_counter()
        c = carry.counters
        rows.append(
            dict(
                t_h=float(frames.t[-1]) / jn.PER_HOUR,
                chunk_s=now - last[0],
                total_s=now - t_start,
                events=int(c.removals) + int(c.insertions),
                S=float(frames.S[-1]),
            )
        )
        print(
            f"t={float(frames.t[-1]) / jn.PER_HOUR:5.1f} h  chunk {now - last[0]:6.1f} s  "
            f"total {now - t_start:7.1f} s  events {int(c.removals) + int(c.insertions)}  "
            f"S {float(frames.S[-1]):.2f}",
            flush=True,
        )
        last[0] = now

    tr = jn.simulate(p, st, t_end_h=args.hours, config=cfg, chunk_frames=2, on_chunk=report)
    wall = time.perf_counter() - t_start
    c = tr.final.counters
    print(
        f"{args.hours:g} h wall {wall:.1f} s; {int(c.solves)} solves, "
        f"{int(c.solver_evaluations) / max(int(c.solves), 1):.1f} evaluations per solve",
        flush=True,
    )
    if args.json:
        out = dict(
            n=args.n,
            box=box,
            leap_tau=args.leap_tau,
            leap_substeps=args.leap_substeps,
            seed=args.seed,
            first_call_s=first_call,
            wall_s=wall,
            solves=int(c.solves),
            evaluations=int(c.solver_evaluations),
            hours=rows,
        )
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
