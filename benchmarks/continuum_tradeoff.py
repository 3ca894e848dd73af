"""Error against wall time for the continuum solver: solver × tolerance × grid size.

Problem: default (particle-bridge) parameters, periodic domain of length 2π,
ρ(x, 0) = 1 + 0.05 cos x + 0.03 sin 3x, σ(x, 0) = σ*(ρ), integrated to t = 8 (linear growth
has amplified the modes ~3× and the profile has become visibly nonlinear, before any
concentration).

Columns:
    err_time  relative L1 error of ρ(T) against a Tsit5 rtol=1e-12 run on the same grid
              (time-integration error only);
    err_total relative L1 error against a fine-grid reference (N_ref = 512, Tsit5,
              rtol 1e-10), coarse-grained by cell averaging (space + time error);
    wall_s    wall time of a second (compiled) call.

Usage: ``python benchmarks/continuum_tradeoff.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import continuum  # noqa: E402

T_END = 8.0


def initial(n):
    x = (np.arange(n) + 0.5) * 2 * np.pi / n
    # Cell averages of the smooth profile, so grids of all sizes sample the same data.
    dx = 2 * np.pi / n
    xl, xr = x - dx / 2, x + dx / 2
    avg = 1 + (0.05 * (np.sin(xr) - np.sin(xl)) - 0.01 * (np.cos(3 * xr) - np.cos(3 * xl))) / dx
    return avg


def run(params, n, solver, rtol, atol=None, max_steps=30_000):
    rho0 = initial(n)
    atol = rtol * 1e-3 if atol is None else atol

    def go():
        sol = continuum.solve(
            params,
            rho0,
            None,
            T_END,
            solver=solver,
            rtol=rtol,
            atol=atol,
            n_save=2,
            max_steps=max_steps,
        )
        jax.block_until_ready(sol.rho)
        return sol

    go()  # compile
    t0 = time.perf_counter()
    sol = go()
    wall = time.perf_counter() - t0
    return np.asarray(sol.rho[-1]), wall, int(sol.stats["num_steps"]), sol.report


def coarse(fine, n):
    return fine.reshape(n, -1).mean(axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="continuum_tradeoff", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small grids and tolerances only")
    args = ap.parse_args(argv)
    continuum.limit_blas_threads(1)
    params = continuum.MaxwellParams()
    if args.quick:
        sizes, tols, n_ref = (32, 64), (1e-4, 1e-6), 256
    else:
        sizes, tols, n_ref = (64, 128, 256), (1e-4, 1e-6, 1e-8), 512
    solvers = ("tsit5", "kvaerno5", "kencarp4")
    ref_fine, _, _, _ = run(params, n_ref, "tsit5", 1e-10, max_steps=200_000)
    print(f"reference: N={n_ref}, tsit5, rtol=1e-10; same-grid: tsit5, rtol=1e-12; t_end={T_END}")
    header = (
        f"{'solver':>9} {'N':>5} {'rtol':>7} {'steps':>7} {'wall_s':>8} "
        f"{'err_time':>10} {'err_total':>10}"
    )
    print(header)
    print("-" * len(header))
    for n in sizes:
        ref_same, _, _, _ = run(params, n, "tsit5", 1e-12, max_steps=200_000)
        ref_c = coarse(ref_fine, n)
        for solver in solvers:
            for rtol in tols:
                rho, wall, steps, rep = run(params, n, solver, rtol)
                e_t = np.abs(rho - ref_same).sum() / np.abs(ref_same).sum()
                e_tot = np.abs(rho - ref_c).sum() / np.abs(ref_c).sum()
                flag = "" if not rep.stopped_early else f"  [{rep.reason}]"
                print(
                    f"{solver:>9} {n:>5} {rtol:>7.0e} {steps:>7d} {wall:>8.3f} {e_t:>10.2e} "
                    f"{e_tot:>10.2e}{flag}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
