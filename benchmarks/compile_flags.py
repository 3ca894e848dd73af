"""Compile time against run time for XLA:CPU flag sets (the ≤ 20 s compile target).

Each flag set runs in a fresh subprocess (XLA_FLAGS is read once, at backend start):
the default scene (N = 400, L = 20, float64) is compiled by a one-frame call ("first
call": tracing + XLA compile + one frame), then run for ``--hours`` in exact mode and
in leap mode (τ = 0.5), each after its own warm-up. Printed: first-call time, the memory
mappings the compiled code holds (/proc/self/maps, the resource that crashed CI when it
ran out), and the wall times, with ratios against the default flags, side by side in
one run. ``--repeats`` repeats every subprocess and takes medians.

Flag sets:
* ``default``: XLA's defaults.
* ``no-fusion-emitters``: ``--xla_cpu_use_fusion_emitters=false`` (the older loop
  emitter; fewer, larger kernels).
* ``opt-level-1``: ``--xla_backend_optimization_level=1`` (less LLVM optimisation).

Run:  python benchmarks/compile_flags.py [--hours 1 --repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

FLAGS = {
    "default": "",
    "no-fusion-emitters": "--xla_cpu_use_fusion_emitters=false",
    "opt-level-1": "--xla_backend_optimization_level=1",
}

_CHILD = r"""
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jaxnodule as jn
hours = float(sys.argv[1])
p = jn.Params()
state = jn.init_state(0, 400, 20.0, p)
out = {}
for name, tau in (("exact", 0.0), ("leap 0.5", 0.5)):
    cfg = jn.SimConfig(box=20.0, leap_tau=tau)
    t0 = time.perf_counter()
    jn.simulate(p, state, t_end_h=1.0 / jn.PER_HOUR, config=cfg)
    out[name + " first call"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = jn.simulate(p, state, t_end_h=hours, config=cfg)
    out[name + " run"] = time.perf_counter() - t0
    out[name + " events"] = int(tr.final.counters.removals + tr.final.counters.insertions)
with open("/proc/self/maps") as fh:
    out["maps"] = sum(1 for _ in fh)
print("RESULT " + json.dumps(out))
"""


def run(flags: str, hours: float) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = flags
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(hours)],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"XLA_FLAGS={flags!r} failed:\n{proc.stderr[-2000:]}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--sets", nargs="+", default=list(FLAGS), choices=list(FLAGS))
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    res = {}
    for _ in range(args.repeats):  # interleaved, so that load drifts hit every set
        for name in args.sets:
            r = run(FLAGS[name], args.hours)
            print(f"  {name}: {r}", flush=True)
            res.setdefault(name, []).append(r)
    med = {n: {k: statistics.median(x[k] for x in rs) for k in rs[0]} for n, rs in res.items()}
    base = med[args.sets[0]]
    print(
        f"\nXLA:CPU flags, default scene (N = 400), {args.hours} h, medians of "
        f"{args.repeats} subprocess(es) per set, ratios against {args.sets[0]!r}\n"
    )
    print(
        "| flags | exact first call (s) | leap first call (s) | maps | exact run (s) | "
        "leap run (s) | exact events |"
    )
    print("|---|---|---|---|---|---|---|")
    for n, m in med.items():

        def cell(k, m=m):
            return f"{m[k]:.1f} ({m[k] / base[k]:.2f}x)"

        print(
            f"| {n} `{FLAGS[n]}` | {cell('exact first call')} | {cell('leap 0.5 first call')} | "
            f"{m['maps']:.0f} | {cell('exact run')} | {cell('leap 0.5 run')} | "
            f"{m['exact events']:.0f} |"
        )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"medians": med, "runs": res, "flags": FLAGS}, fh, indent=1)


if __name__ == "__main__":
    main()
