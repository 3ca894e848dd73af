"""The particle route's rates in leap mode against exact mode, at the fit's design.

The particle fit's observable is the contraction rate of a free 36-cell patch
(``PatchSetup``) over two windows, 0–0.5 h and 0.5–2 h. Exact mode (``leap_tau = 0``) is
the paper's model: one event, then mechanical equilibrium. Leap mode batches the events
of a window of τ. This runs both on the same seeds (the same initial packing and noise
key; the event streams differ) at the conditions of the recovery design and prints, per
condition and window, the ensemble mean rate ± s.e. of each mode, their ratio and the
paired difference ± its s.e., and the same for the estimated gradient ∂rate/∂log θ.

Run:  python benchmarks/particle_leap_bias.py --seeds 64 --tau 0.5 \\
          --out docs/results/particle_leap_bias.json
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

from jaxnodule.internal import PatchSetup, particle_rates, rate_data  # noqa: E402

TRUE = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
CONDITIONS = {
    "control": {},
    "F*/2": {"F_star_factor": 0.5},
    "alpha/3": {"alpha_factor": 1 / 3},
    "C x3": {"C_factor": 3.0},
}
WINDOWS = [(0.0, 0.5), (0.5, 2.0)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--first-seed", type=int, default=700_000)
    ap.add_argument("--tau", type=float, nargs="*", default=[0.5])
    ap.add_argument(
        "--dt-cap",
        type=float,
        nargs="*",
        default=[],
        help="also exact mode with these step caps (PatchSetup.dt_cap), against exact mode "
        "with no cap",
    )
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    names, overrides = [], []
    for c, ov in CONDITIONS.items():
        for w0, w1 in WINDOWS:
            names.append(f"{c} [{w0:g}-{w1:g} h]")
            overrides.append({**ov, "t0_h": w0, "t1_h": w1})
    proto = rate_data(names, [1.0] * len(names), [1.0] * len(names), overrides)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    runs = {}
    # a mode is (leap τ, dt cap); the reference is exact mode with no cap (the paper's
    # literal scheme; math.inf), the leap modes have none (their window is the step)
    modes = [(0.0, math.inf), *((t, None) for t in args.tau), *((0.0, c) for c in args.dt_cap)]
    for tau, cap in modes:
        t0 = time.perf_counter()
        setup = PatchSetup()._replace(leap_tau=tau, dt_cap=cap)
        _, _, _, r_s, g_s = particle_rates(TRUE, proto, setup=setup, seeds=seeds, per_seed=True)
        runs[tau, cap] = (r_s, g_s, time.perf_counter() - t0)
        print(
            f"tau = {tau:g}, dt_cap = {cap}: {runs[tau, cap][2]:.0f} s for {args.seeds} seeds",
            flush=True,
        )
    n = args.seeds
    ex_r, ex_g, _ = runs[0.0, math.inf]
    out = {"true": TRUE, "seeds": [seeds.start, seeds.stop], "conditions": names, "modes": {}}
    for tau, cap in modes[1:]:
        r, g, wall = runs[tau, cap]
        label = f"leap tau = {tau:g}" if tau else f"exact mode, dt_cap = {cap:g}"
        print(f"\n{label} against exact mode ({n} paired seeds), rates in µm/h:")
        print("| condition | exact | variant | variant/exact | variant − exact (paired) | z |")
        print("|---|---|---|---|---|---|")
        rows = []
        for c, name in enumerate(names):
            d = r[c] - ex_r[c]
            m_e, m_l = ex_r[c].mean(), r[c].mean()
            se_e, se_l = ex_r[c].std(ddof=1) / np.sqrt(n), r[c].std(ddof=1) / np.sqrt(n)
            se_d = d.std(ddof=1) / np.sqrt(n)
            ratio_se = abs(m_l / m_e) * np.hypot(se_l / m_l, se_e / m_e)
            z = d.mean() / se_d
            gd = g[c] - ex_g[c]
            rows.append(
                {
                    "condition": name,
                    "exact": [m_e, se_e],
                    "leap": [m_l, se_l],
                    "ratio": [m_l / m_e, ratio_se],
                    "diff": [d.mean(), se_d],
                    "z": z,
                    "grad_exact": ex_g[c].mean(0).tolist(),
                    "grad_leap": g[c].mean(0).tolist(),
                    "grad_diff": gd.mean(0).tolist(),
                    "grad_diff_se": (gd.std(0, ddof=1) / np.sqrt(n)).tolist(),
                }
            )
            print(
                f"| {name} | {m_e:.3f} ± {se_e:.3f} | {m_l:.3f} ± {se_l:.3f} | "
                f"{m_l / m_e:.4f} ± {ratio_se:.4f} | {d.mean():+.3f} ± {se_d:.3f} | {z:+.2f} |"
            )
        # all 8 rates at once: the mean relative difference and its paired s.e.
        rel = (r - ex_r) / ex_r.mean(1, keepdims=True)
        per_seed = rel.mean(0)
        print(
            f"mean relative difference over the 8 rates: {per_seed.mean():+.4f} ± "
            f"{per_seed.std(ddof=1) / np.sqrt(n):.4f}"
        )
        print("\ngradient ∂rate/∂log(F*, α, C), variant − exact (paired), ± s.e.:")
        for row in rows:
            cells = ", ".join(
                f"{a:+.2f} ± {b:.2f}"
                for a, b in zip(row["grad_diff"], row["grad_diff_se"], strict=True)
            )
            print(f"  {row['condition']:22s} {cells}")
        out["modes"][str(tau) if tau else f"dt_cap={cap:g}"] = {
            "rows": rows,
            "wall_s": wall,
            "wall_exact_s": runs[0.0, math.inf][2],
            "mean_relative_difference": [
                float(per_seed.mean()),
                float(per_seed.std(ddof=1) / np.sqrt(n)),
            ],
        }
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
