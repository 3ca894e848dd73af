"""Exact mode with and without the closed-form gradient rules, side by side, and its kernels.

The rules (``jaxnodule/_core/_gradients.py``) change how ``jax.grad`` differentiates the
link and soft-core energies, not what it computes. This benchmark measures what they buy
in the loop that matters, exact mode's Newton–CG solve, and shows where a CG iteration's
time goes.

* **A/B.** Each variant runs in its own subprocess (the switch is read when the loop is
  traced, and the loop is compiled once per process), the variants alternating for
  ``--rounds`` rounds. Each subprocess compiles with one short call, then times
  ``--repeats`` runs of the default scene (N = 400, seed 0, float64) for ``--hours`` from
  t = 0, in exact mode (``--leap-tau 0``) or leap mode. Printed: the median wall time per
  variant, the ratio, and the event count, evaluations per solve and final positions,
  which must agree (the rules are exact rewrites, so the trajectories are the same up to
  rounding).
* **Before** (``--before DIR``): a third variant, the package imported from ``DIR`` (a
  checkout of an earlier commit, e.g. made with ``git worktree add``), run with its own
  defaults, so that a change to the solver loop is measured in the same run.
* **Kernels** (``--profile``). One more run under ``jax.profiler``; the XLA:CPU kernels
  executed once per CG iteration (those whose call count equals the iteration count)
  are summed and the largest listed.

Run:  python benchmarks/solve_kernels.py [--hours 1 --repeats 3 --rounds 2 --profile]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

_CHILD = r"""
import collections, glob, json, os, sys, tempfile, time
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxnodule as jn
from jaxnodule.internal import SimConfig
try:
    from jaxnodule.internal import plain_autodiff
except ImportError:  # an earlier checkout (--before), which has no rules
    plain_autodiff = None
variant, hours, repeats, tau, profile = (sys.argv[1], float(sys.argv[2]),
    int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] == "1")
import contextlib
ctx = plain_autodiff() if variant == "plain" else contextlib.nullcontext()
p, cfg = jn.Params(), SimConfig(leap_tau=tau)
with ctx:
    t0 = time.perf_counter()
    jn.simulate(p, seed=0, t_end_h=hours / 8, config=cfg)
    first = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = jn.simulate(p, seed=0, t_end_h=hours, config=cfg)
        walls.append(time.perf_counter() - t0)
    kernels = {}
    if profile:
        from jax._src.lib import _profile_data
        d = tempfile.mkdtemp()
        jax.profiler.start_trace(d)
        tr = jn.simulate(p, seed=0, t_end_h=hours, config=cfg)
        jax.profiler.stop_trace()
        pd = _profile_data.ProfileData.from_file(
            glob.glob(d + "/**/*.xplane.pb", recursive=True)[0])
        tot, cnt = collections.Counter(), collections.Counter()
        for plane in pd.planes:
            for line in plane.lines:
                if "XLAEigen" not in line.name and "PjRtCpuClient" not in line.name:
                    continue
                for ev in line.events:
                    tot[ev.name] += ev.duration_ns
                    cnt[ev.name] += 1
        c = tr.final.counters
        # CG iterations = evaluations − (2 + line-search trials) per Newton step: take the
        # most frequent kernel count above the solve count as the iteration count
        counts = collections.Counter(v for v in cnt.values() if v > 5 * int(c.solves))
        n_cg = max(counts, key=lambda v: (counts[v], v)) if counts else 1
        per = {k: tot[k] / n_cg / 1e3 for k in tot if abs(cnt[k] - n_cg) <= 2}
        kernels = dict(cg_iterations=n_cg, per_iteration_us=sum(per.values()),
                       n_kernels=len(per),
                       top=sorted(per.items(), key=lambda kv: -kv[1])[:8])
c = tr.final.counters
print("RESULT " + json.dumps(dict(
    first=first, walls=walls, events=int(c.removals + c.insertions),
    evals=int(c.solver_evaluations) / max(int(c.solves), 1),
    r=np.asarray(tr.final.state.particles.r).tolist(), kernels=kernels)))
"""


def child(variant: str, args) -> dict:
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    if variant == "before":
        env["PYTHONPATH"] = os.path.abspath(args.before)
    cmd = [sys.executable, "-c", _CHILD, variant, str(args.hours), str(args.repeats)]
    cmd += [str(args.leap_tau), "1" if args.profile else "0"]
    # run from the root so that a --before path, not this checkout, provides the package
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, cwd="/")
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"{variant} failed:\n{proc.stderr[-3000:]}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--leap-tau", type=float, default=0.0)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--before", default=None, help="checkout of an earlier commit")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import numpy as np

    variants = (["before"] if args.before else []) + ["plain", "closed"]
    res: dict = {v: [] for v in variants}
    for _ in range(args.rounds):
        for v in variants:
            res[v].append(child(v, args))
    med = {v: statistics.median(w for r in rs for w in r["walls"]) for v, rs in res.items()}
    ref = res["plain"][0]
    print(f"default scene, {args.hours} h, leap_tau {args.leap_tau}, seed 0, float64")
    print(f"{'gradient':10s} {'first s':>8s} {'median s':>9s} {'events':>7s} {'evals':>7s}")
    for v, rs in res.items():
        print(
            f"{v:10s} {statistics.median(r['first'] for r in rs):8.2f} {med[v]:9.3f} "
            f"{rs[0]['events']:7d} {rs[0]['evals']:7.1f}"
        )
    dr = float(np.max(np.abs(np.asarray(res["closed"][0]["r"]) - np.asarray(ref["r"]))))
    print(f"speed-up (plain / closed): {med['plain'] / med['closed']:.2f}x")
    print(f"max |r_closed - r_plain| at the end: {dr:.2e} d0")
    if args.before:
        rb = np.asarray(res["before"][0]["r"])
        db = float(np.max(np.abs(np.asarray(res["closed"][0]["r"]) - rb)))
        print(f"speed-up (before / closed): {med['before'] / med['closed']:.2f}x")
        print(f"max |r_closed - r_before| at the end: {db:.2e} d0")
    if args.profile:
        for v, rs in res.items():
            k = rs[0]["kernels"]
            if not k:
                continue
            print(
                f"\n{v}: {k['cg_iterations']} CG iterations, {k['n_kernels']} kernels each, "
                f"{k['per_iteration_us']:.1f} µs per iteration (under the profiler)"
            )
            for name, us in k["top"]:
                print(f"  {us:7.2f} µs  {name}")
    if args.json:
        for rs in res.values():
            for r in rs:
                r.pop("r")
        out = dict(settings=vars(args), median_s=med, max_dr=dr, runs=res)
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
