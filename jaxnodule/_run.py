"""``jaxnodule run``: the default paper scene, with progress, npz output and a PNG."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from ._params import PER_HOUR, Params, parse_assignments, replace_params


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule run",
        description="Run the default paper scene: N=400 cells in a 20x20 d0 square for 16 h "
        "(Fig. model_dev), saving a frame every 10 min.",
    )
    ap.add_argument("--t-end", type=float, default=16.0, help="end time in hours (default 16)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ap.add_argument("--n", type=int, default=400, help="number of particles N (default 400)")
    ap.add_argument("--box", type=float, default=20.0, help="side length L in d0 (default 20)")
    ap.add_argument("--out", default="out/run.npz", help="output .npz (a PNG is written beside it)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a parameter; names: {', '.join(Params._fields)}",
    )
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _progress(done_h: float, total_h: float, t0: float, extra: str = "") -> None:
    width = 30
    frac = 0.0 if total_h <= 0 else min(done_h / total_h, 1.0)
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    sys.stderr.write(f"\r[{bar}] {done_h:5.1f}/{total_h:.1f} h  {time.time() - t0:6.1f} s  {extra}")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.t_end < 0:
        raise ValueError(f"--t-end={args.t_end} must be >= 0 hours")
    overrides = parse_assignments(args.set)
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from . import __version__
    from ._api import simulate
    from ._init import init_state
    from ._plot import save_final_png
    from ._simulate import SimConfig

    params = replace_params(Params(), **overrides)
    dtype = jnp.float32 if args.float32 else jnp.float64
    config = SimConfig(box=args.box)
    t_end = args.t_end * PER_HOUR
    state = init_state(args.seed, args.n, args.box, params, dtype=dtype)
    t0 = time.time()

    def on_chunk(frames, carry):
        if not args.quiet:
            ev = int(carry.counters.removals) + int(carry.counters.insertions)
            _progress(float(frames.t[-1]) / PER_HOUR, args.t_end, t0, f"{ev} events")

    traj = simulate(params, state, t_end=t_end, config=config, on_chunk=on_chunk)
    wall = time.time() - t0
    if not args.quiet:
        sys.stderr.write("\n")
    out = args.out
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    f = traj.frames
    meta = {
        "version": __version__,
        "seed": args.seed,
        "n": args.n,
        "box": args.box,
        "t_end_hours": args.t_end,
        "dtype": "float32" if args.float32 else "float64",
        "params": {k: float(v) for k, v in params._asdict().items()},
        "units": {"length": "d0 = 10 um", "time": "1/B = 10 min", "force": "F0"},
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "wall_seconds": wall,
    }
    np.savez_compressed(
        out,
        meta=json.dumps(meta),
        fixed=np.asarray(state.particles.fixed),
        **{name: np.asarray(getattr(f, name)) for name in f._fields},
    )
    png = os.path.splitext(out)[0] + ".png"
    save_final_png(
        png,
        f,
        np.asarray(state.particles.fixed),
        args.box,
        title=f"t = {float(f.t[-1]) / PER_HOUR:.1f} h, S = {float(f.S[-1]):.2f}",
    )
    c = traj.final.counters
    print(
        f"done: {len(f.t)} frames to t = {float(f.t[-1]) / PER_HOUR:.2f} h in {wall:.1f} s; "
        f"removals {int(c.removals)}, insertions {int(c.insertions)}, "
        f"links {int(f.n_links[-1])}, S = {float(f.S[-1]):.3f}"
    )
    print(f"wrote {out} and {png}")
    return 0
