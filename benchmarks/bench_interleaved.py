"""Exact mode against the NumPy/SciPy baseline, timed in interleaved segments.

``jaxnodule bench`` runs exact mode for the whole scene, then the baseline, minutes
apart. On the shared 2-core machine the speed drifts between the two, and the ratio in
one run moved between 2.8x and 4.3x on one day (docs/speed_accuracy.md). Here the two
alternate segment by segment: exact mode runs a chunk of ``--segment-h`` hours (the
simulation's own chunked loop, one compiled call per chunk), then the baseline runs the
same simulated hours from its own state (``run_baseline(state=...)``), and so on. Both
then see the same machine within a few minutes.

* The JAX run is one uninterrupted trajectory, timed chunk by chunk: the baseline runs
  inside the ``on_chunk`` callback, and its time is not counted in the chunk's.
* The baseline is the same model in plain NumPy/SciPy (``jaxnodule/_bench/
  _baseline_numpy.py``), started from the same initial state. Each of its segments draws
  from its own seed (seed + segment), so its trajectory is a different sample of the
  same process; its event count is printed beside exact mode's.

Printed per segment: simulated hours, wall seconds of each, their ratio and the events;
then the ratio of the totals and the median of the per-segment ratios.

Run:  python benchmarks/bench_interleaved.py [--hours 16 --segment-h 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule import PER_HOUR  # noqa: E402
from jaxnodule.internal import SimConfig, baseline_numpy  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=16.0)
    ap.add_argument("--segment-h", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    p, cfg = jn.Params(), SimConfig()
    frames_per_seg = round(args.segment_h * PER_HOUR / cfg.save_every)
    if frames_per_seg < 1:
        raise ValueError(f"--segment-h {args.segment_h} is shorter than one frame")
    # compile (the chunk size is part of the compiled loop) and a first short run
    t0 = time.perf_counter()
    jn.simulate(p, seed=args.seed, t_end_h=args.segment_h, config=cfg, chunk_frames=frames_per_seg)
    compile_s = time.perf_counter() - t0
    state0 = jn.init_state(args.seed, 400, cfg.box, p)
    base_state = baseline_numpy.initial_state(args.seed, 400, cfg.box, p)
    rows: list[dict] = []
    mark = {"t": 0.0, "events": 0}

    def on_chunk(frames, carry):
        jax_s = time.perf_counter() - mark["t"]
        # the events up to the chunk's last frame (a chunk stopped early for a host
        # rebuild hands back a carry that may be past it)
        events = int(frames.removals[-1] + frames.insertions[-1])
        t_end = float(frames.t[-1])  # model units
        nonlocal base_state
        b = baseline_numpy.run_baseline(
            seed=args.seed + len(rows) + 1,
            n=400,
            box=cfg.box,
            t_end=t_end,
            params=p,
            state=base_state,
            save_every=cfg.save_every,
        )
        base_state = b["final"]
        rows.append(
            dict(
                t_end_h=t_end / PER_HOUR,
                jax_s=jax_s,
                baseline_s=b["wall_s"],
                jax_events=events - mark["events"],
                baseline_events=b["n_events"],
            )
        )
        r = rows[-1]
        print(
            f"  to {r['t_end_h']:5.1f} h: exact {jax_s:7.2f} s, baseline {b['wall_s']:7.2f} s, "
            f"{b['wall_s'] / jax_s:5.2f}x",
            flush=True,
        )
        mark["events"] = events
        mark["t"] = time.perf_counter()  # the baseline's time is not the chunk's

    # frame 0 is the initial equilibrium, which the baseline's first call also solves
    mark["t"] = time.perf_counter()
    tr = jn.simulate(
        p,
        state0,
        t_end_h=args.hours,
        config=cfg,
        chunk_frames=frames_per_seg,
        on_chunk=on_chunk,
    )
    jax_total = sum(r["jax_s"] for r in rows)
    base_total = sum(r["baseline_s"] for r in rows)
    # a chunk can end at its first frame (the loop's first call returns frame 0 alone):
    # its times count in the totals, not as a segment ratio
    ratios = [r["baseline_s"] / r["jax_s"] for r in rows if r["jax_events"] > 0]
    print(f"\ndefault scene, exact mode against the baseline, {args.hours:g} h, seed {args.seed}")
    head = ("to h", 6), ("exact s", 8), ("baseline s", 10), ("ratio", 6), ("events", 7)
    print(" ".join(f"{h:>{w}s}" for h, w in head) + " base ev")
    for r in rows:
        q = r["baseline_s"] / max(r["jax_s"], 1e-9)
        print(
            f"{r['t_end_h']:6.1f} {r['jax_s']:8.2f} {r['baseline_s']:10.2f} {q:5.2f}x "
            f"{r['jax_events']:7d} {r['baseline_events']:7d}"
        )
    c = tr.final.counters
    print(
        f"total: exact {jax_total:.1f} s ({int(c.removals + c.insertions)} events), baseline "
        f"{base_total:.1f} s ({sum(r['baseline_events'] for r in rows)} events): "
        f"{base_total / jax_total:.2f}x; median of the per-segment ratios "
        f"{statistics.median(ratios):.2f}x; exact mode's first call {compile_s:.1f} s"
    )
    if args.json:
        out = dict(
            settings=vars(args),
            compile_s=compile_s,
            segments=rows,
            total_ratio=base_total / jax_total,
            median_segment_ratio=statistics.median(ratios),
        )
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
