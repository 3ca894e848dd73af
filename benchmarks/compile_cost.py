"""Compile against run cost of one event-loop configuration (why tests share configurations).

For a small test layer (default N = 64, L = 8, A = 1/30, float64) and each mode (exact;
leap τ = 0.5), in one process: the first ``simulate`` call (tracing, XLA compilation of the
initial equilibrium and of the frame loop, and the run), then ``--repeats`` further runs
of the same configuration from other seeds (the compiled code is reused). Printed: the
first call, the median rerun and their ratio, side by side in one run.

Run:  python benchmarks/compile_cost.py [--n 64 --box 8 --hours 2 --repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

from jaxnodule import Params, init_state, simulate  # noqa: E402
from jaxnodule.internal import SimConfig  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--box", type=float, default=8.0)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    p = Params(A=1 / 30)
    rows = []
    for name, tau in (("exact", 0.0), ("leap 0.5", 0.5)):
        cfg = SimConfig(box=args.box, save_every=0.5, leap_tau=tau)
        times = []
        for seed in range(args.repeats + 1):
            state = init_state(seed, n=args.n, box=args.box, params=p)
            t0 = time.perf_counter()
            tr = simulate(p, state, t_end_h=args.hours, config=cfg)  # frames come back as NumPy
            times.append(time.perf_counter() - t0)
        rerun = statistics.median(times[1:])
        rows.append((name, times[0], rerun, int(tr.final.counters.removals)))
    print(f"N = {args.n}, L = {args.box}, {args.hours} h, float64, {jax.devices()[0].platform}")
    print(f"{'mode':10s} {'first call (s)':>15s} {'rerun median (s)':>17s} {'first/rerun':>12s}")
    for name, first, rerun, _ in rows:
        print(f"{name:10s} {first:15.1f} {rerun:17.2f} {first / rerun:12.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
