"""Scaling with system size at the paper's density (N = L², i.e. one cell per d0²).

For each N the box is L = sqrt(N) d0 (N = 400 is the default scene, L = 20). Each size is
compiled once (a short warm-up run of the same static shapes, timed as "compile"), then
run for ``--hours`` simulated hours from t = 0. Printed per size: wall time per simulated
hour, events (removals + insertions), steps (equilibrium solves), Newton-CG evaluations,
time per event and per solve, and the fitted cost exponents

    wall/h ∝ N^a,   wall/solve ∝ N^b,   wall/event ∝ N^c.

In leap mode the number of windows per hour does not depend on N, so a ≈ b; per-event
cost c = b − 1 when the event count grows ∝ N. ``--exact`` also runs exact mode (one
event per equilibrium solve; there the cost per hour is (events/h ∝ N) × (cost/solve)).
The extrapolation to the 10,000-cell, 16 h target uses the fitted power law.

Run:  python benchmarks/scaling.py [--sizes 400 1600 6400 25600 --hours 1 --leap-tau 0.5]
      (--out FILE.json saves the table)
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402


def run_size(n: int, hours: float, leap_tau: float, seed: int) -> dict:
    box = float(np.sqrt(n))
    p = jn.Params()
    # exact mode at large N runs for minutes of model time only: one frame spans the run,
    # so that the warm-up (one frame, the same compiled chunk) costs no more than it
    frame = jn.PER_HOUR / 2 if leap_tau > 0 else min(jn.PER_HOUR / 2, hours * jn.PER_HOUR)
    cfg = jn.SimConfig(box=box, leap_tau=leap_tau, save_every=frame)
    t0 = time.perf_counter()
    state = jn.init_state(seed, n, box, p)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the warm-up: one frame, same chunk shape as the timed run, so the timed run reuses it
    jn.simulate(p, state, t_end_h=cfg.save_every / jn.PER_HOUR, config=cfg)
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = jn.simulate(p, state, t_end_h=hours, config=cfg)
    wall = time.perf_counter() - t0
    c = traj.final.counters
    events = int(c.removals) + int(c.insertions)
    solves = int(c.solves)
    row = {
        "n": n,
        "box": box,
        "leap_tau": leap_tau,
        "hours": hours,
        "init_s": t_init,
        "first_call_s": t_compile,
        "wall_s": wall,
        "wall_per_hour_s": wall / hours,
        "events": events,
        "solves": solves,
        "evaluations": int(c.solver_evaluations),
        "ms_per_event": 1e3 * wall / max(events, 1),
        "ms_per_solve": 1e3 * wall / max(solves, 1),
        "S_end": float(traj.frames.S[-1]),
    }
    print(
        f"  N={n:6d} L={box:5.0f} tau={leap_tau}: init {t_init:5.1f} s, first call "
        f"{t_compile:5.1f} s, {wall:7.1f} s for {hours} h, {events} events, {solves} solves",
        flush=True,
    )
    return row


def exponent(rows, key):
    n = np.log([r["n"] for r in rows])
    y = np.log([r[key] for r in rows])
    return float(np.polyfit(n, y, 1)[0]) if len(rows) > 1 else float("nan")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[400, 1600, 6400, 25600])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--exact", type=int, nargs="*", default=[], help="sizes in exact mode")
    ap.add_argument("--exact-hours", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    tables = {}
    tables[f"leap {args.leap_tau}"] = [
        run_size(n, args.hours, args.leap_tau, args.seed) for n in args.sizes
    ]
    if args.exact:
        tables["exact"] = [run_size(n, args.exact_hours, 0.0, args.seed) for n in args.exact]
    print(f"\nScaling at one cell per d0² (float64, {os.cpu_count()} CPUs, seed {args.seed})\n")
    summary = {}
    for name, rows in tables.items():
        print(f"### {name}\n")
        print(
            "| N | L | first call (s) | wall / sim. h (s) | events / h | solves / h | "
            "ms / solve | ms / event | evaluations / solve |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['n']} | {r['box']:.0f} | {r['first_call_s']:.1f} | "
                f"{r['wall_per_hour_s']:.2f} | {r['events'] / r['hours']:.0f} | "
                f"{r['solves'] / r['hours']:.0f} | {r['ms_per_solve']:.2f} | "
                f"{r['ms_per_event']:.3f} | {r['evaluations'] / max(r['solves'], 1):.1f} |"
            )
        a = exponent(rows, "wall_per_hour_s")
        b = exponent(rows, "ms_per_solve")
        c = exponent(rows, "ms_per_event")
        print(f"\nfitted exponents: wall/h ∝ N^{a:.2f}, per solve N^{b:.2f}, per event N^{c:.2f}")
        entry = {"rows": rows, "exp_wall_per_hour": a, "exp_per_solve": b, "exp_per_event": c}
        if len(rows) > 1:
            ln = np.log([r["n"] for r in rows])
            coef = np.polyfit(ln, np.log([r["wall_per_hour_s"] for r in rows]), 1)
            t16 = 16 * float(np.exp(np.polyval(coef, np.log(10_000))))
            entry["extrapolated_16h_N10000_s"] = t16
            print(f"power-law extrapolation: N = 10,000 for 16 h ≈ {t16 / 60:.1f} min\n")
        summary[name] = entry
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(summary, fh, indent=1)


if __name__ == "__main__":
    main()
