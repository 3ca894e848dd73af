"""Parameter recovery through the particle route (jaxnodule.fit(route="particle")).

Synthetic data: contraction rates of the free patch (``PatchSetup``) at known
θ = (F*, α, C) for several conditions that perturb one parameter each (``*_factor``
overrides, like drugs), each the mean over ``--data-seeds`` seeds not used by the fit,
with its standard error (floored at ``--error-floor`` × rate). The fit starts a factor
``--far`` away in every parameter (up in F* and C, down in α) and runs Adam with the
pathwise + score-function gradient over ``--seeds`` seeds per condition. Printed: the
recovered values and their relative errors, Fisher standard errors and the identified
combinations.

Run:  python benchmarks/particle_fit_recovery.py [--steps 40 --seeds 8 --data-seeds 32]
      (--out FILE.json saves the result)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from jaxnodule.internal import (  # noqa: E402
    PatchSetup,  # noqa: E402
    fit_particle,
    particle_rates,
    rate_data,  # noqa: E402
)

TRUE = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
CONDITIONS = {
    "control": {},
    "F*/2 (blebbistatin-like)": {"F_star_factor": 0.5},
    "alpha/3 (slower turnover)": {"alpha_factor": 1 / 3},
    "C x3 (faster feedback)": {"C_factor": 3.0},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--data-seeds", type=int, default=32)
    ap.add_argument("--far", type=float, default=3.0)
    ap.add_argument("--lr", type=float, default=0.15)
    ap.add_argument("--error-floor", type=float, default=0.02)
    ap.add_argument("--resample", action="store_true", help="fresh seeds every iteration")
    ap.add_argument("--method", default="lm", choices=("lm", "adam"))
    ap.add_argument("--starts", type=int, default=1, help="LM multi-start (n_starts)")
    ap.add_argument("--seed", type=int, default=0, help="first seed of the fit's ensemble")
    ap.add_argument(
        "--data-seed", type=int, default=50_000, help="first seed of the synthetic data"
    )
    ap.add_argument(
        "--windows",
        nargs="+",
        default=["0,0.5", "0.5,2"],
        help="rate windows t0,t1 in h, each measured for every condition (one simulation "
        "per seed serves all windows); '0.5,2' alone is the single-rate design",
    )
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--leap-tau",
        type=float,
        default=0.0,
        help="0 (exact mode, PatchSetup's default); the recovery tables of 2026-12-13/14 in "
        "docs/fitting.md used 0.5, the default then",
    )
    ap.add_argument(
        "--dt-cap",
        type=lambda v: math.inf if v.lower() == "none" else float(v),
        default=None,
        help="PatchSetup.dt_cap (default: its default, 0.025 in exact mode; 'none': no cap, "
        "as every particle-route result before 2026-12-24 (late))",
    )
    args = ap.parse_args()
    setup = PatchSetup(leap_tau=args.leap_tau, dt_cap=args.dt_cap)
    t0 = time.perf_counter()
    windows = [tuple(float(x) for x in w.split(",")) for w in args.windows]
    names, overrides = [], []
    for c, ov in CONDITIONS.items():
        for w0, w1 in windows:
            names.append(f"{c} [{w0:g}-{w1:g} h]" if len(windows) > 1 else c)
            overrides.append({**ov, "t0_h": w0, "t1_h": w1})
    proto = rate_data(names, [1.0] * len(names), [1.0] * len(names), overrides)
    y, se, _ = particle_rates(
        TRUE, proto, setup=setup, seeds=range(args.data_seed, args.data_seed + args.data_seeds)
    )
    err = np.maximum(se, args.error_floor * np.abs(y))
    data = rate_data(names, y.tolist(), err.tolist(), overrides)
    t_data = time.perf_counter() - t0
    print(f"synthetic rates at {TRUE} ({args.data_seeds} seeds each, {t_data:.0f} s):")
    for c, r, e in zip(names, y, err, strict=True):
        print(f"  {c:38s} {r:7.3f} ± {e:.3f} µm/h")
    init = {"F_star": TRUE["F_star"] * args.far, "alpha": TRUE["alpha"] / args.far}
    init["C"] = TRUE["C"] * args.far
    res = fit_particle(
        data,
        init=init,
        steps=args.steps,
        lr=args.lr,
        progress=True,
        resample=args.resample,
        seed=args.seed,
        method="adam" if args.resample else args.method,
        n_starts=args.starts,
    )
    print()
    print(res.summary())
    print("\n| parameter | true | start | recovered | rel. error | Fisher s.e. |")
    print("|---|---|---|---|---|---|")
    rel = {}
    for k in res.names:
        rel[k] = res.values[k] / TRUE[k] - 1
        print(
            f"| {k} | {TRUE[k]:.4g} | {init[k]:.4g} | {res.values[k]:.4g} | {rel[k]:+.1%} | "
            f"{res.stderr[k]:.2g} |"
        )
    print(f"\nchi2 at the fit {res.chi2:.2f} for {len(names)} rates; wall {res.wall_s:.0f} s")
    if args.out:
        out = res.to_dict()
        out.update(
            true=TRUE,
            init=init,
            rel_error=rel,
            data_rate=y.tolist(),
            data_error=err.tolist(),
            data_seed=args.data_seed,
            fit_seed=args.seed,
            windows=windows,
        )
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
