"""A large fixed reference for the particle-route gradient: ∂E[rate]/∂log θ (issue 17).

Central differences of the ensemble-mean rate in log θ, θ = (F*, α, C), with common random
numbers, at two steps h and 2h on the *same* seeds, combined per seed by Richardson
extrapolation, (4 D(h) − D(2h))/3, which removes the O(h²) truncation error that a single
step carries (at h = 0.15 it was of the order of the estimator's own error). The seeds
(``--first-seed`` on) are disjoint from those the tests use for the estimator (0–99), so
the test's comparison is between independent samples.

The result is a property of the model, not of one random stream: the expected rate's
derivative at the tiny patch of ``tests/test_particle_grad.py``. ``tests/`` holds its
numbers as constants; rerun this script when the model changes (the test then fails, as
it should, until the reference is regenerated).

Work is saved after every block of seeds (``--out``), and a rerun resumes from the file.

Run:  python benchmarks/particle_gradient_reference.py --seeds 512 \
          --out docs/results/particle_gradient_reference.json
      (exact mode: --leap-tau 0 --dt-cap none --seeds 384 --first-seed 30000
          --out docs/results/particle_gradient_reference_exact.json)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from jaxnodule.internal import PatchSetup, finite_difference_gradient  # noqa: E402

# tests/test_particle_grad.py's SETUP and THETA
SETUP = PatchSetup(n=36, patch=6.0, box=12.0, hours=1.5, window_h=(0.5, 1.5), leap_tau=0.5)
THETA = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}


def summarise(d_h: np.ndarray, d_2h: np.ndarray, h: float) -> dict:
    rich = (4.0 * d_h - d_2h) / 3.0
    m = len(rich)

    def ms(a):
        return a.mean(0).tolist(), (a.std(0, ddof=1) / np.sqrt(m)).tolist()

    out = {"n_seeds": m, "h": h}
    for key, a in (("fd_h", d_h), ("fd_2h", d_2h), ("richardson", rich)):
        out[key], out[key + "_se"] = ms(a)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=512)
    ap.add_argument("--first-seed", type=int, default=20_000)
    ap.add_argument("--h", type=float, default=0.1)
    ap.add_argument("--block", type=int, default=32)
    ap.add_argument(
        "--leap-tau",
        type=float,
        default=0.5,
        help="leap window (0: exact mode, one event per step)",
    )
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--dt-cap",
        type=lambda v: math.inf if v.lower() == "none" else float(v),
        default=None,
        help="PatchSetup.dt_cap (default: its default, 0.025 in exact mode; 'none': no cap, "
        "as every particle-route result before 2026-12-24 (late))",
    )
    args = ap.parse_args()
    setup = SETUP._replace(leap_tau=args.leap_tau, dt_cap=args.dt_cap)
    d_h = np.zeros((0, 3))
    d_2h = np.zeros((0, 3))
    if args.out is not None and args.out.exists():
        saved = json.loads(args.out.read_text())
        same_tau = saved["setup"]["leap_tau"] == args.leap_tau
        if saved["h"] == args.h and saved["first_seed"] == args.first_seed and same_tau:
            d_h, d_2h = np.asarray(saved["per_seed_h"]), np.asarray(saved["per_seed_2h"])
            print(f"resuming after {len(d_h)} seeds")
    t0 = time.perf_counter()
    while len(d_h) < args.seeds:
        a = args.first_seed + len(d_h)
        seeds = range(a, a + min(args.block, args.seeds - len(d_h)))
        d_h = np.concatenate(
            [d_h, finite_difference_gradient(THETA, seeds, setup, h=args.h, per_seed=True)]
        )
        d_2h = np.concatenate(
            [d_2h, finite_difference_gradient(THETA, seeds, setup, h=2 * args.h, per_seed=True)]
        )
        s = summarise(d_h, d_2h, args.h)
        print(
            f"{len(d_h):5d} seeds [{time.perf_counter() - t0:7.1f} s]  Richardson "
            + ", ".join(
                f"{n} {v:+.3f} ± {e:.3f}"
                for n, v, e in zip(THETA, s["richardson"], s["richardson_se"], strict=True)
            ),
            flush=True,
        )
        if args.out is not None:
            args.out.write_text(
                json.dumps(
                    {
                        **s,
                        "first_seed": args.first_seed,
                        "setup": setup._replace(mechanisms=None)._asdict(),
                        "theta": THETA,
                        "per_seed_h": d_h.tolist(),
                        "per_seed_2h": d_2h.tolist(),
                    }
                )
                + "\n"
            )
    s = summarise(d_h, d_2h, args.h)
    print(f"\n| quantity | {' | '.join(THETA)} |\n|---|---|---|---|")
    for key, label in (
        ("fd_h", f"D(h = {args.h:g})"),
        ("fd_2h", f"D(2h = {2 * args.h:g})"),
        ("richardson", "(4 D(h) − D(2h))/3"),
    ):
        cells = " | ".join(
            f"{v:+.3f} ± {e:.3f}" for v, e in zip(s[key], s[key + "_se"], strict=True)
        )
        print(f"| {label} | {cells} |")


if __name__ == "__main__":
    main()
