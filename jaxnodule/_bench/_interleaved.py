"""Exact mode against the NumPy/SciPy baseline, timed in interleaved segments.

Run one after the other, minutes apart, the two variants see different machines: on the
shared 2-core machine the ratio of one ``jaxnodule bench --hours 16`` run moved between
2.8x and 4.3x on one day (docs/speed_accuracy.md). Here they alternate segment by segment.
Exact mode runs a chunk of ``segment_h`` hours (the simulation's own chunked loop, one
compiled call per chunk); then the baseline runs the same simulated hours from its own
state (``run_baseline(state=...)``); and so on. Both then see the same machine within a
few minutes, and the per-segment ratios show how much the machine drifted.

* The JAX run is one uninterrupted trajectory, timed chunk by chunk. The baseline runs
  inside the ``on_chunk`` callback, and its time is not counted in the chunk's.
* The baseline is the same model in plain NumPy/SciPy, started from the same initial
  state. Each of its segments draws from its own seed (seed + segment number): the same
  seed would repeat the first segment's draws. So its trajectory is a different sample of
  the same process, and its event count is reported beside exact mode's.
"""

from __future__ import annotations

import statistics
import time

from .._core import PER_HOUR, simulate
from . import _baseline_numpy

__all__ = ["time_interleaved"]


def time_interleaved(params, state, config, hours: float, segment_h: float, seed: int, log=None):
    """Time exact mode and the baseline over ``hours``, alternating every ``segment_h``.

    Args:
        params: ``jaxnodule.Params``.
        state: the JAX initial state (``init_state(seed, n, box, params)``); the baseline
            starts from the same particles and links (``baseline_numpy.initial_state``).
        config: ``SimConfig`` of the exact run (``leap_tau = 0``). Its loop must already
            be compiled for ``chunk_frames = segment_h / save_every`` frames, or the first
            segment's time includes the compile.
        hours: simulated hours, > 0.
        segment_h: simulated hours per segment; a whole number of frames (``save_every``).
        seed: the run's seed; the baseline's segment k draws from ``seed + k``.
        log: optional callable taking one line of text per segment.

    Returns:
        dict with ``segments`` (one dict per chunk: ``t_end_h``, ``jax_s``,
        ``baseline_s``, ``jax_events``, ``baseline_events`` and the baseline's solves, mean
        ms per solve, L-BFGS iterations and ms per evaluation), the totals ``jax_s``,
        ``baseline_s``, ``jax_events``, ``baseline_events``, ``total_ratio`` (baseline
        wall over exact wall), ``median_segment_ratio`` (over the segments with events)
        ``baseline_solve_ms``, ``baseline_lbfgs_iter``, ``baseline_eval_ms`` (means over
        all the baseline's solves) and ``trajectory`` (exact mode's ``Trajectory``).

    Raises:
        ValueError: ``config.leap_tau`` is not 0, ``hours`` is not > 0, or ``segment_h``
            is shorter than one frame or not a whole number of frames.
    """
    if float(config.leap_tau) != 0.0:
        raise ValueError(
            f"config.leap_tau={config.leap_tau}: the interleaved timing compares exact mode; "
            "pass a SimConfig with leap_tau=0"
        )
    if not hours > 0:
        raise ValueError(f"hours={hours} must be > 0")
    frames = segment_h * PER_HOUR / config.save_every
    if round(frames) < 1 or abs(frames - round(frames)) > 1e-9:
        raise ValueError(
            f"segment_h={segment_h} is {frames:g} frames of save_every={config.save_every}: "
            "pass a whole number of frames, at least one"
        )
    n = int(state.particles.r.shape[0])
    box = float(config.box)
    base_state = _baseline_numpy.initial_state(seed, n, box, params)
    segments: list[dict] = []
    mark = {"t": 0.0, "events": 0}

    def on_chunk(frames, carry):
        jax_s = time.perf_counter() - mark["t"]
        # the events up to the chunk's last frame (a chunk stopped early for a host rebuild
        # hands back a carry that may be past it)
        events = int(frames.removals[-1] + frames.insertions[-1])
        t_end = float(frames.t[-1])  # model units
        nonlocal base_state
        b = _baseline_numpy.run_baseline(
            seed=seed + len(segments) + 1,
            n=n,
            box=box,
            t_end=t_end,
            params=params,
            state=base_state,
            save_every=config.save_every,
        )
        base_state = b["final"]
        segments.append(
            dict(
                t_end_h=t_end / PER_HOUR,
                jax_s=jax_s,
                baseline_s=b["wall_s"],
                jax_events=events - mark["events"],
                baseline_events=int(b["n_events"]),
                baseline_solves=int(b["n_steps"]) + 1,  # its first frame's solve too
                baseline_solve_ms=float(b["solve_ms_mean"]),
                baseline_lbfgs_iter=float(b["lbfgs_iter_mean"]),
                baseline_eval_ms=float(b["eval_ms_mean"]),
            )
        )
        if log is not None:
            r = segments[-1]
            log(
                f"  to {r['t_end_h']:5.1f} h: exact {jax_s:7.2f} s, baseline "
                f"{r['baseline_s']:7.2f} s, {r['baseline_s'] / max(jax_s, 1e-9):5.2f}x"
            )
        mark["events"] = events
        mark["t"] = time.perf_counter()  # the baseline's time is not the next chunk's

    mark["t"] = time.perf_counter()
    tr = simulate(
        params,
        state,
        t_end_h=hours,
        config=config,
        chunk_frames=round(frames),
        on_chunk=on_chunk,
    )
    jax_s = sum(r["jax_s"] for r in segments)
    base_s = sum(r["baseline_s"] for r in segments)
    # the loop's first call can return frame 0 alone (a segment with no events): its time
    # counts in the totals, not as a segment ratio
    ratios = [r["baseline_s"] / r["jax_s"] for r in segments if r["jax_events"] > 0]
    solves = sum(r["baseline_solves"] for r in segments)

    def per_solve(key):  # a segment's mean, weighted by its solves
        return sum(r[key] * r["baseline_solves"] for r in segments) / max(solves, 1)

    return dict(
        segments=segments,
        baseline_solve_ms=per_solve("baseline_solve_ms"),
        baseline_lbfgs_iter=per_solve("baseline_lbfgs_iter"),
        baseline_eval_ms=per_solve("baseline_eval_ms"),
        jax_s=jax_s,
        baseline_s=base_s,
        jax_events=sum(r["jax_events"] for r in segments),
        baseline_events=sum(r["baseline_events"] for r in segments),
        total_ratio=base_s / jax_s,
        median_segment_ratio=statistics.median(ratios) if ratios else float("nan"),
        trajectory=tr,
    )
