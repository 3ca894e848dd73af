"""Ensemble throughput: one vmap-ed call against a sequential loop and against processes.

Side by side in one run, for B independent seeds of the same scene (float64, leap mode
by default, as in the recommended setting of ``docs/speed_accuracy.md``):

* ``sequential``: B calls of :func:`jaxnodule.simulate` in one process (one compile);
* ``vmap``: one :func:`jaxnodule.simulate_ensemble` call over the B seeds;
* ``sharded vmap``: the same call with ``devices="all"`` over 2 forced host devices
  (``--xla_force_host_platform_device_count=2``, set here before jax is imported): each
  device runs B/2 members as its own batched loop (``jax.shard_map``);
* ``processes``: B/2 seeds in each of 2 worker processes (``multiprocessing``, spawn),
  each with its own compile; the wall time includes process start and compile, so the
  compile time of one worker is printed next to it;
* ``vmap, one member stops``: the vmap batch with one member given k = 1e9, so that its
  equilibrium cannot converge and it stops at its first step. Before the fix in
  ``jaxnodule/_core/_loop.py`` (a stopped member takes zero steps), that member re-ran its
  failing Newton solve to max_iter on every iteration of the batched loop.

Compile and run are separated by a warm-up call of the same static shapes. Times are
medians of ``--repeats``; throughput is simulated hours × members per wall second.

Run:  python benchmarks/ensemble_throughput.py [--n 64 --box 8 --hours 2 --batch 8]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")


def _setup():
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxnodule as jn

    return jax, jn


def _worker(args):
    seeds, n, box, hours, leap = args
    _, jn = _setup()
    cfg = jn.SimConfig(box=box, leap_tau=leap)
    t0 = time.perf_counter()
    jn.simulate(
        jn.Params(), jn.init_state(seeds[0], n=n, box=box), t_end_h=1.0 / jn.PER_HOUR, config=cfg
    )
    t_compile = time.perf_counter() - t0
    for s in seeds:
        jn.simulate(jn.Params(), jn.init_state(s, n=n, box=box), t_end_h=hours, config=cfg)
    return t_compile


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--box", type=float, default=8.0)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    jax, jn = _setup()
    import jax.numpy as jnp

    b, t_end = args.batch, args.hours * jn.PER_HOUR
    cfg = jn.SimConfig(box=args.box, leap_tau=args.leap_tau)
    states = [jn.init_state(s, n=args.n, box=args.box) for s in range(b)]
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)
    p = jn.Params()
    rows_ok = jn.stack([p] * b)
    rows_bad = jn.stack([p._replace(k=1e9)] + [p] * (b - 1))

    def sequential():
        for s in states:
            jn.simulate(p, s, t_end_h=t_end / jn.PER_HOUR, config=cfg)

    def vmapped(rows, devices=None):
        return lambda: jn.simulate_ensemble(
            rows, batch, t_end_h=t_end / jn.PER_HOUR, config=cfg, throw=False, devices=devices
        )

    variants = {
        "sequential": sequential,
        "vmap": vmapped(rows_ok),
        f"sharded vmap ({jax.device_count()} host devices)": vmapped(rows_ok, "all"),
        "vmap, one member stops": vmapped(rows_bad),
    }
    results = {}
    for name, fn in variants.items():
        t0 = time.perf_counter()
        fn()  # compile + first run
        first = time.perf_counter() - t0
        walls = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fn()
            walls.append(time.perf_counter() - t0)
        results[name] = (first, statistics.median(walls))
        print(f"  {name}: first call {first:.1f} s, median {results[name][1]:.2f} s", flush=True)

    # processes: each worker compiles its own loop (spawn: no state shared)
    half = [list(range(0, b, 2)), list(range(1, b, 2))]
    ctx = mp.get_context("spawn")
    walls, compiles = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        with ctx.Pool(2) as pool:
            tc = pool.map(_worker, [(h, args.n, args.box, args.hours, args.leap_tau) for h in half])
        walls.append(time.perf_counter() - t0)
        compiles.append(max(tc))
    proc_wall = statistics.median(walls)
    proc_compile = statistics.median(compiles)

    seq = results["sequential"][1]
    print(
        f"\nEnsemble throughput: B = {b} seeds, N = {args.n}, L = {args.box}, {args.hours} h, "
        f"leap tau = {args.leap_tau}, float64, {os.cpu_count()} CPUs (medians of "
        f"{args.repeats})\n"
    )
    print("| variant | wall (s) | member-hours / s | speed-up vs sequential |")
    print("|---|---|---|---|")
    for name, (_, wall) in results.items():
        print(f"| {name} | {wall:.2f} | {b * args.hours / wall:.1f} | {seq / wall:.2f}x |")
    print(
        f"| 2 processes (incl. start + compile {proc_compile:.0f} s) | {proc_wall:.2f} | "
        f"{b * args.hours / proc_wall:.1f} | {seq / proc_wall:.2f}x |"
    )
    net = proc_wall - proc_compile
    print(
        f"| 2 processes, compile excluded | {net:.2f} | {b * args.hours / net:.1f} | "
        f"{seq / net:.2f}x |"
    )
    stop = results["vmap, one member stops"][1] / results["vmap"][1]
    print(f"\nvmap with one stopped member / vmap: {stop:.2f}x")


if __name__ == "__main__":
    main()
