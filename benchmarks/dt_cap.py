"""Effect of the Δt cap (rate refreshes without events) on cost and observables.

Between events the rest lengths drift, so rates frozen at the start of a waiting time go
stale; ``SimConfig.dt_cap`` bounds the step and refreshes them. This prints, per cap, the
wall time, steps, events and end-of-run observables (mean ± s.e.m. over seeds), side by
side in one run.

Run:  python benchmarks/dt_cap.py [--n 64 --box 8 --hours 8 --seeds 4]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--box", type=float, default=8.0)
    ap.add_argument("--hours", type=float, default=8.0)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args(argv)
    p = jn.Params()
    caps = [None, 0.1, 0.02]
    print(
        f"{'dt_cap':>7s} {'wall s':>8s} {'steps':>7s} {'events':>7s} {'S_end':>14s} "
        f"{'links_end':>14s}"
    )
    for cap in caps:
        cfg = jn.SimConfig(box=args.box, save_every=6.0, dt_cap=cap)
        walls, steps, events, s_end, l_end = [], [], [], [], []
        jn.simulate(p, jn.init_state(99, args.n, args.box, p), t_end_h=1.0, config=cfg)  # compile
        for seed in range(args.seeds):
            st = jn.init_state(seed, args.n, args.box, p)
            t0 = time.perf_counter()
            tr = jn.simulate(p, st, t_end_h=args.hours, config=cfg)
            walls.append(time.perf_counter() - t0)
            c = tr.final.counters
            steps.append(int(c.solves))
            events.append(int(c.removals) + int(c.insertions))
            s_end.append(float(tr.frames.S[-1]))
            l_end.append(float(tr.frames.n_links[-1]))

        def ms(v):
            return f"{np.mean(v):6.3f}±{np.std(v, ddof=1) / np.sqrt(len(v)):.3f}"

        print(
            f"{str(cap):>7s} {statistics.median(walls):8.1f} {np.mean(steps):7.0f} "
            f"{np.mean(events):7.0f} {ms(s_end):>14s} {ms(l_end):>14s}",
            flush=True,
        )


if __name__ == "__main__":
    main()
