"""The particle route's gradient ensemble on Dask against in process (issue 20).

``rates_and_gradients`` (the pathwise + score estimator that ``fit(route="particle")``
evaluates each iteration) over ``--seeds`` seeds, three times: in this process, and on a
local Dask cluster of ``--workers`` processes twice (the second call reuses the warm
workers, as every iteration after the first of a fit does). The Dask estimates must equal
the in-process one bit for bit; the table gives the wall time of each call.

    python benchmarks/particle_grad_dask.py [--seeds 8] [--workers 2] [--patch-n 36]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import PatchSetup, rates_and_gradients  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--patch-n", type=int, default=36)
    args = ap.parse_args()
    setup = PatchSetup(
        n=args.patch_n, patch=6.0, box=12.0, hours=1.5, window_h=(0.5, 1.5), leap_tau=0.5
    )
    theta = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
    seeds = list(range(args.seeds))
    rows = []
    t0 = time.perf_counter()
    here = rates_and_gradients(theta, seeds, setup, windows=[setup.window_h])[0]
    rows.append(("in process (compile included)", time.perf_counter() - t0))
    t0 = time.perf_counter()
    rates_and_gradients(theta, seeds, setup, windows=[setup.window_h])
    rows.append(("in process, again", time.perf_counter() - t0))
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        with jn.DaskExecutor(workers=args.workers, compile_cache=cache) as ex:
            rows.append(("dask: start the cluster", time.perf_counter() - t0))
            results = []
            for label in ("dask: first call (workers compile)", "dask: second call"):
                t0 = time.perf_counter()
                results.append(
                    rates_and_gradients(theta, seeds, setup, windows=[setup.window_h], executor=ex)[
                        0
                    ]
                )
                rows.append((f"{label}, {args.workers} workers", time.perf_counter() - t0))
    same = all(
        np.array_equal(here.rates, r.rates) and np.array_equal(here.per_seed, r.per_seed)
        for r in results
    )
    print(
        f"\n{args.seeds} seeds, patch N = {args.patch_n}, {setup.hours} h, leap tau "
        f"{setup.leap_tau}; cores: {os.cpu_count()}"
    )
    for label, wall in rows:
        print(f"  {label:45s} {wall:7.2f} s")
    print(f"rate {here.rate:.4f} ± {here.rate_se:.4f} um/h; grad {np.round(here.grad, 4)}")
    print(f"Dask estimates identical to in process: {same}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
