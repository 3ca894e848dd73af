"""The scene runner: one (scene point, seed) run to an incremental file.

Output is written after every chunk of frames, atomically (:func:`jaxnodule.internal.write_run`),
so an interrupted run (Ctrl-C, SIGTERM, a killed process) keeps every finished chunk in a
readable file, and ``jaxnodule run --resume FILE`` continues it bit for bit. This module
parses no argv: :mod:`jaxnodule.cli` does.
"""

from __future__ import annotations

import os
import platform
import sys
import time

from .._core import PER_HOUR


def _progress(done_h: float, total_h: float, t0: float, extra: str = "") -> None:
    width = 30
    frac = 0.0 if total_h <= 0 else min(done_h / total_h, 1.0)
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    sys.stderr.write(f"\r[{bar}] {done_h:5.1f}/{total_h:.1f} h  {time.time() - t0:6.1f} s  {extra}")
    sys.stderr.flush()


class Interrupted(KeyboardInterrupt):
    pass


def on_sigterm(signum, frame):  # noqa: ARG001
    raise Interrupted()


def output_paths(scene, runs, out_arg):
    """One output path per (label, seed) run."""
    single = len(runs) == 1
    if single:
        if out_arg is None:
            out_arg = "out/run.npz" if scene.name == "default" else f"out/{scene.name}.npz"
        return [out_arg if out_arg.endswith(".npz") else out_arg + ".npz"]
    folder = out_arg or f"out/{scene.name}"
    folder = folder[:-4] if folder.endswith(".npz") else folder
    return [
        os.path.join(folder, f"{(label or 'run').replace('=', '').replace(',', '_')}_seed{s}.npz")
        for label, s in runs
    ]


def mode_description(numerics) -> str:
    """Say in words which time-stepping a run used: exact, or leap with its window.

    The default scene runs in leap mode (``[numerics] leap_tau = 0.2``, ``leap_substeps =
    2``) so that the README's first command finishes in well under 90 s; the run's
    metadata and its last line must say so, since exact mode is the paper's scheme.

    Args:
        numerics: the scene's :class:`jaxnodule.internal.Numerics`.

    Returns:
        One line, e.g. ``"exact (one event, then mechanical equilibrium)"``.
    """
    if numerics.leap_tau <= 0:
        return "exact (one event, then mechanical equilibrium: the paper's scheme)"
    minutes = numerics.leap_tau * 10.0  # one model time unit 1/B = 10 min
    return (
        f"leap (approximate): windows of tau = {numerics.leap_tau:g} ({minutes:g} min), "
        f"{numerics.leap_substeps} sub-step(s) each; --leap-tau 0 runs exact mode "
        "(accuracy: docs/speed_accuracy.md)"
    )


def is_complete(path: str) -> bool:
    from .._io import read_run

    try:
        return bool(read_run(path).meta.get("complete"))
    except ValueError:
        return False


def run_one(
    sub,
    seed: int,
    out: str,
    *,
    label: str = "",
    chunk_frames: int = 8,
    quiet: bool = False,
    resume_file=None,
) -> dict:
    """Run one (scene, seed) to ``out``, writing after every chunk. Returns a summary."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from .._core import Frames, carry_treedef, init_state, simulate
    from .._io import write_run
    from .._plot import save_final_png
    from .._scenes import scene_to_toml, schedule_segments, sim_config
    from .._version import __version__

    dtype = jnp.float32 if sub.numerics.dtype == "float32" else jnp.float64
    config = sim_config(sub)._replace(leap_tau=sub.numerics.leap_tau)

    state = init_state(seed, sub.n, sub.box, sub.params, dtype=dtype)
    schedule_h = [(t0, p) for t0, _, p in schedule_segments(sub)[1:]]
    fixed = np.asarray(state.particles.fixed)
    meta = {
        "version": __version__,
        "scene_toml": scene_to_toml(sub),
        "scene": sub.name,
        "label": label,
        "seed": seed,
        "n": sub.n,
        "box": sub.box,
        "t_end_hours": sub.output.t_end_h,
        "dtype": sub.numerics.dtype,
        "leap_tau": sub.numerics.leap_tau,
        "leap_substeps": sub.numerics.leap_substeps,
        "mode": mode_description(sub.numerics),
        "chunk_frames": chunk_frames,
        "params": {k: float(v) for k, v in sub.params._asdict().items()},
        "units": {"length": "d0 = 10 um", "time": "1/B = 10 min", "force": "F0"},
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": getattr(__import__("jaxlib"), "__version__", "?"),
        "devices": [str(d) for d in jax.devices()],
    }
    resume = None
    chunks: list = []
    wall_before = 0.0
    if resume_file is not None:
        treedef = carry_treedef(state, sub.params, config)
        carry = jax.tree_util.tree_unflatten(
            treedef, [jnp.asarray(a) for a in resume_file.carry_leaves]
        )
        done = int(resume_file.meta["frames_done"])
        resume = (carry, done)
        # provenance: the frame counts at which this run was continued (--resume, a retry)
        meta["resumed_at"] = [*resume_file.meta.get("resumed_at", []), done]
        chunks.append(resume_file.frames)
        wall_before = float(resume_file.meta.get("wall_seconds", 0.0))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    if not quiet:
        sys.stderr.write(f"mode: {meta['mode']}\n")
    t0 = time.time()

    def write(carry, complete):
        frames = Frames(*(np.concatenate([getattr(c, f) for c in chunks]) for f in Frames._fields))
        m = dict(
            meta,
            complete=complete,
            frames_done=int(frames.t.shape[0]),
            wall_seconds=wall_before + time.time() - t0,
            error=int(carry.status.error),
        )
        leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves(carry)]
        write_run(out, m, frames, fixed, leaves)
        return frames

    def on_chunk(frames, carry):
        chunks.append(frames)
        write(carry, complete=False)
        if not quiet:
            ev = int(carry.counters.removals) + int(carry.counters.insertions)
            _progress(float(frames.t[-1]) / PER_HOUR, sub.output.t_end_h, t0, f"{ev} events")

    traj = simulate(
        sub.params,
        state,
        t_end_h=sub.output.t_end_h,
        config=config,
        chunk_frames=chunk_frames,
        on_chunk=on_chunk,
        schedule_h=schedule_h,
        resume=resume,
        throw=False,
    )
    frames = write(traj.final, complete=int(traj.final.status.error) == 0)
    if not quiet:
        sys.stderr.write("\n")
    from .._core import check_status

    check_status(traj.final)
    png = os.path.splitext(out)[0] + ".png"
    save_final_png(
        png,
        frames,
        fixed,
        sub.box,
        title=f"t = {float(frames.t[-1]) / PER_HOUR:.1f} h, S = {float(frames.S[-1]):.2f}",
    )
    c = traj.final.counters
    wall = wall_before + time.time() - t0
    print(
        f"done: {len(frames.t)} frames to t = {float(frames.t[-1]) / PER_HOUR:.2f} h in "
        f"{wall:.1f} s; removals {int(c.removals)}, insertions {int(c.insertions)}, "
        f"links {int(frames.n_links[-1])}, S = {float(frames.S[-1]):.3f}"
    )
    print(f"mode: {meta['mode']}")
    print(f"wrote {out} and {png}")
    return {"out": out, "wall_seconds": wall, "S_final": float(frames.S[-1])}
