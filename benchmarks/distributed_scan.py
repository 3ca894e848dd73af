"""A 32-seed scan in process and on a local Dask cluster of 1 and 2 workers (issue 20).

Every variant runs in a fresh Python process, so each pays its own compilation unless the
persistent compilation cache (``jaxnodule.internal.enable_compile_cache``) already holds
the executable: *cold* variants start from an empty cache folder, *warm* ones reuse the
folder a cold variant filled. The tasks are the same ``RunTask`` objects in every variant
(the small scene, N = 64, L = 8, ``--t-end`` hours, float64, exact mode), and the results
are checked to be bit-identical across variants (final S of every seed).

Printed: the scan's wall time; the first and the second task of each worker process (the
first pays the compilation or the cache load); the median task after the first; and the
engine's per-task overhead, (wall x workers - sum of task walls) / tasks, which charges
the engine with cluster start, scheduling, idle workers at the end and result transfer.

    python benchmarks/distributed_scan.py              # 32 seeds, 2 h each
    python benchmarks/distributed_scan.py --seeds 8 --t-end 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time


def _variant(name: str, seeds: int, t_end: float, folder: str, cache: str | None) -> dict:
    """Run one variant in this process; return timings (called in a fresh subprocess)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxnodule as jn
    from jaxnodule.internal import RunTask, enable_compile_cache, run_task

    base = jn.load_scene("small")
    scene = base._replace(seeds=tuple(range(seeds)), output=base.output._replace(t_end_h=t_end))
    sub = jn.scene_to_toml(jn.validate_scene(scene)._replace(scan=None))
    tasks = [
        RunTask(sub, "", s, os.path.join(folder, f"run_seed{s}.npz"), compile_cache=cache)
        for s in range(seeds)
    ]
    t0 = time.time()
    if name == "inprocess":
        if cache:
            enable_compile_cache(cache)
        ex = jn.InProcessExecutor()
        results = ex.map(run_task, tasks, quiet=True)
    else:
        workers = int(name[len("dask") :])
        with jn.DaskExecutor(workers=workers, compile_cache=cache) as ex:
            results = ex.map(run_task, tasks, names=[f"seed {s}" for s in range(seeds)], quiet=True)
    wall = time.time() - t0
    from jaxnodule.internal import read_run

    finals = [float(read_run(t.out).frames.S[-1]) for t in tasks]
    return {"wall": wall, "results": results, "S_final": finals}


def _summarise(label: str, data: dict, workers: int) -> dict:
    res = data["results"]
    by_pid: dict = {}
    for r in sorted(res, key=lambda r: r["nth"]):
        by_pid.setdefault(r["pid"], []).append(r["wall_seconds"])
    firsts = [v[0] for v in by_pid.values()]
    seconds = [v[1] for v in by_pid.values() if len(v) > 1]
    later = [w for v in by_pid.values() for w in v[1:]]
    total_task = sum(r["wall_seconds"] for r in res)
    overhead = (data["wall"] * workers - total_task) / len(res)
    return {
        "variant": label,
        "wall": data["wall"],
        "first": statistics.median(firsts),
        "second": statistics.median(seconds) if seconds else float("nan"),
        "later": statistics.median(later) if later else float("nan"),
        "overhead": overhead,
        "processes": len(by_pid),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--variant", help=argparse.SUPPRESS)
    ap.add_argument("--cache", help=argparse.SUPPRESS)
    ap.add_argument("--folder", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.variant:
        out = _variant(args.variant, args.seeds, args.t_end, args.folder, args.cache or None)
        print("RESULT " + json.dumps(out))
        return

    env = dict(os.environ, JAX_PLATFORMS="cpu", OPENBLAS_NUM_THREADS="1")
    env.pop("XLA_FLAGS", None)
    plan = [
        ("inprocess", "inprocess", "cold-a"),
        ("dask1", "dask 1 worker, cold cache", "cold-b"),
        ("dask1", "dask 1 worker, warm cache", "cold-b"),
        ("dask2", "dask 2 workers, cold cache", "cold-c"),
        ("dask2", "dask 2 workers, warm cache", "cold-c"),
        ("inprocess", "inprocess, warm cache", "cold-c"),
    ]
    rows, finals = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, label, cache_name in plan:
            folder = os.path.join(tmp, label.replace(" ", "_").replace(",", ""))
            cache = "" if label == "inprocess" else os.path.join(tmp, cache_name)
            cmd = [
                sys.executable,
                __file__,
                "--variant",
                name,
                "--seeds",
                str(args.seeds),
                "--t-end",
                str(args.t_end),
                "--folder",
                folder,
                "--cache",
                cache,
            ]
            t0 = time.time()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if proc.returncode != 0:
                sys.exit(f"{label} failed:\n{proc.stderr[-4000:]}")
            line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
            data = json.loads(line[len("RESULT ") :])
            workers = 1 if name == "inprocess" else int(name[4:])
            row = _summarise(label, data, workers)
            row["process"] = time.time() - t0
            rows.append(row)
            finals[label] = data["S_final"]
            print(f"  ran {label}: {row['wall']:.1f} s", file=sys.stderr)

    ref = rows[0]
    print(f"\n{args.seeds} seeds x {args.t_end:g} h, small scene (N = 64, L = 8), float64 exact")
    print(
        f"{'variant':30s} {'scan s':>8s} {'x inproc':>8s} {'1st task':>9s} {'2nd task':>9s}"
        f" {'median later':>12s} {'overhead/task':>13s}"
    )
    for r in rows:
        print(
            f"{r['variant']:30s} {r['wall']:8.1f} {ref['wall'] / r['wall']:8.2f} "
            f"{r['first']:9.2f} {r['second']:9.2f} {r['later']:12.3f} {r['overhead']:13.3f}"
        )
    same = all(v == finals["inprocess"] for v in finals.values())
    print(f"\nfinal S of every seed identical across variants: {same}")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
