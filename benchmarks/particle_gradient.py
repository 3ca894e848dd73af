"""Bias and variance of the particle-route gradient estimator against the ensemble size.

The estimator (``jaxnodule/_fit/_particle_grad.py``) of ∂E[rate]/∂log θ, θ = (F*, α, C), is
pathwise (events fixed, forward mode through the jitted loop) plus a score-function term
with a leave-one-out baseline. Reference: ensemble central differences in log θ
(step ``--h``) with common random numbers over ``--ref-seeds`` seeds.

From ``--seeds`` per-seed estimator samples the script forms estimates of ensemble size
M ∈ {4, 8, 16, 32, ...} (disjoint groups of seeds, each with its own baseline), and
prints, per parameter, the bias (mean over groups − reference, with its standard
error) and the standard deviation of one size-M estimate; also for the pathwise term
alone, which is biased. Times of one estimator run and one plain run are printed too.

Run:  python benchmarks/particle_gradient.py [--seeds 64 --ref-seeds 64 --h 0.15]
      (a few minutes on 2 cores for the tiny default patch; --out FILE.json saves)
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

from jaxnodule.internal import (  # noqa: E402
    PatchSetup,
    finite_difference_gradient,
    rate_and_gradient,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--ref-seeds", type=int, default=64)
    ap.add_argument("--h", type=float, default=0.15)
    ap.add_argument("--n", type=int, default=36)
    ap.add_argument("--patch", type=float, default=6.0)
    ap.add_argument("--box", type=float, default=12.0)
    ap.add_argument("--hours", type=float, default=1.5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    setup = PatchSetup(
        n=args.n,
        patch=args.patch,
        box=args.box,
        hours=args.hours,
        window_h=(min(0.5, args.hours / 3), args.hours),
    )
    theta = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
    names = list(theta)

    t0 = time.perf_counter()
    rate_and_gradient(theta, [1000, 1001], setup)  # compile
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    est = rate_and_gradient(theta, range(args.seeds), setup)
    t_est = (time.perf_counter() - t0) / args.seeds
    t0 = time.perf_counter()
    fd, fd_se = finite_difference_gradient(
        theta, range(10_000, 10_000 + args.ref_seeds), setup, h=args.h
    )
    t_fd = (time.perf_counter() - t0) / (args.ref_seeds * 2 * len(names))

    rates, d_path, dl = est.rates, est.d_rate, est.d_log_p
    print(
        f"patch N={args.n}, {args.patch}x{args.patch} d0 in L={args.box}, {args.hours} h, "
        f"leap tau={setup.leap_tau}; mean rate {est.rate:.3f} ± {est.rate_se:.3f} µm/h"
    )
    print(
        f"compile {t_compile:.1f} s; estimator run {t_est:.3f} s/seed; plain run "
        f"{t_fd:.3f} s; ratio {t_est / t_fd:.1f}x\n"
    )
    print(f"reference (CRN central differences, h = {args.h:.2f}, {args.ref_seeds} seeds):")
    for k, name in enumerate(names):
        print(f"  dE[rate]/dlog {name:6s} = {fd[k]:+.4f} ± {fd_se[k]:.4f} µm/h")
    rows = []
    print("\n| parameter | M | estimator bias | sd of one estimate | pathwise-only bias |")
    print("|---|---|---|---|---|")
    m_list = [m for m in (4, 8, 16, 32, 64) if m <= args.seeds // 2 or m == args.seeds]
    for m in m_list:
        groups = [np.arange(g * m, (g + 1) * m) for g in range(args.seeds // m)]
        full, path = [], []
        for idx in groups:
            r, p_, s_ = rates[idx], d_path[idx], dl[idx]
            b = (r.sum() - r) / (m - 1)
            full.append((p_ + (r - b)[:, None] * s_).mean(0))
            path.append(p_.mean(0))
        full, path = np.asarray(full), np.asarray(path)
        for k, name in enumerate(names):
            bias = full[:, k].mean() - fd[k]
            bias_se = (
                np.sqrt(full[:, k].var(ddof=1) / len(groups) + fd_se[k] ** 2)
                if len(groups) > 1
                else float("nan")
            )
            sd = full[:, k].std(ddof=1) if len(groups) > 1 else float("nan")
            pbias = path[:, k].mean() - fd[k]
            rows.append(dict(param=name, M=m, bias=bias, bias_se=bias_se, sd=sd, path_bias=pbias))
            print(f"| {name} | {m} | {bias:+.4f} ± {bias_se:.4f} | {sd:.4f} | {pbias:+.4f} |")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(
                dict(
                    setup=setup._replace(mechanisms=None)._asdict(),
                    fd=fd.tolist(),
                    fd_se=fd_se.tolist(),
                    rows=rows,
                    rate=est.rate,
                    t_est=t_est,
                    t_plain=t_fd,
                ),
                fh,
                indent=1,
            )


if __name__ == "__main__":
    main()
