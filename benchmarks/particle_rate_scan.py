"""Patch contraction rates of the particle route against F*, in an onset and a late window.

Prints, for F*/F0 in ``--f-star`` at (α, C) = (0.1, 1/6) and at the recovery benchmark's
start (1/30, 0.5), the 8-seed mean rate over 0.5–2 h with its standard error and the
estimated gradient in log (F*, α, C), and the rates over 0–0.5, 0.5–1 and 1–2 h (one
simulation per seed serves every window). This is the measurement behind the two-window
design of ``benchmarks/particle_fit_recovery.py`` (docs/fitting.md).

Run:  python benchmarks/particle_rate_scan.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import math
import time

import jax

jax.config.update("jax_enable_x64", True)

from jaxnodule.internal import PatchSetup, rates_and_gradients  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--f-star", type=float, nargs="+", default=[1, 2, 4, 6, 9, 25])
    ap.add_argument(
        "--leap-tau", type=float, default=0.5, help="the tables in docs/fitting.md used 0.5"
    )
    ap.add_argument(
        "--dt-cap",
        type=lambda v: math.inf if v.lower() == "none" else float(v),
        default=None,
        help="PatchSetup.dt_cap (default: its default, 0.025 in exact mode; 'none': no cap, "
        "as every particle-route result before 2026-12-24 (late))",
    )
    args = ap.parse_args(argv)
    setup = PatchSetup(leap_tau=args.leap_tau, dt_cap=args.dt_cap)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    windows = [(0.5, 2.0), (0.0, 0.5), (0.5, 1.0), (1.0, 2.0)]
    print("| F* | α | C | rate 0.5–2 h | d/dlog(F*, α, C) | 0–0.5 h | 0.5–1 h | 1–2 h | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for fs in args.f_star:
        for al, c in [(0.1, 1 / 6), (1 / 30, 0.5)]:
            t0 = time.perf_counter()
            est = rates_and_gradients(
                {"F_star": fs, "alpha": al, "C": c}, seeds, setup, windows=windows
            )
            g = ", ".join(f"{x:+.1f}" for x in est[0].grad)
            rest = " | ".join(f"{e.rate:.2f}" for e in est[1:])
            print(
                f"| {fs:g} | {al:.4g} | {c:.3g} | {est[0].rate:.2f} ± {est[0].rate_se:.2f} | "
                f"{g} | {rest} | {time.perf_counter() - t0:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
