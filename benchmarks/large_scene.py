"""One large scene run for 16 h with the wall time of every simulated hour.

The 10,000-cell target of issue 7: N = 10,000 at the paper's density (L = 100 d0),
leap τ = 0.5, float64. A one-frame warm-up compiles the loop (the "first call"), then
the run proceeds in 1 h chunks; after each, an ``on_chunk`` callback prints the chunk's
wall time, the cumulative wall time, the events so far and S, so a run that is stopped
early still shows where the time goes.

Run:  python benchmarks/large_scene.py [--n 10000 --hours 16 --leap-tau 0.5 --seed 0]
"""

from __future__ import annotations

import argparse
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
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    box = float(np.sqrt(args.n))
    p = jn.Params()
    cfg = jn.SimConfig(box=box, leap_tau=args.leap_tau, save_every=3.0)
    t0 = time.perf_counter()
    st = jn.init_state(args.seed, args.n, box, p)
    print(f"init {time.perf_counter() - t0:.1f} s", flush=True)
    t0 = time.perf_counter()
    jn.simulate(p, st, t_end_h=0.5, config=cfg, chunk_frames=2)
    print(f"first call {time.perf_counter() - t0:.1f} s", flush=True)
    t_start = time.perf_counter()
    last = [t_start]

    def report(frames, carry):
        now = time.perf_counter()
        c = carry.counters
        print(
            f"t={float(frames.t[-1]) / jn.PER_HOUR:5.1f} h  chunk {now - last[0]:6.1f} s  "
            f"total {now - t_start:7.1f} s  events {int(c.removals) + int(c.insertions)}  "
            f"S {float(frames.S[-1]):.2f}",
            flush=True,
        )
        last[0] = now

    jn.simulate(p, st, t_end_h=args.hours, config=cfg, chunk_frames=2, on_chunk=report)
    print(f"{args.hours:g} h wall {time.perf_counter() - t_start:.1f} s", flush=True)


if __name__ == "__main__":
    main()
