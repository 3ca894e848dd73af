"""``jaxnodule run``: run a scene (default: the paper's default scene) with progress.

Output is written after every chunk of frames, atomically (:mod:`jaxnodule._output`), so
an interrupted run (Ctrl-C, SIGTERM, a killed process) keeps every finished chunk in a
readable file, and ``jaxnodule run --resume FILE`` continues it bit for bit.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import sys
import time

from ._params import PER_HOUR, Params, parse_assignments


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule run",
        description="Run a scene: a built-in name (see `jaxnodule scenes`) or a TOML file. "
        "Default: the paper's default scene, N=400 cells in a 20x20 d0 square for 16 h "
        "(Fig. model_dev), a frame every 10 min.",
    )
    ap.add_argument("scene", nargs="?", default="default", help="scene name or TOML file")
    ap.add_argument("--t-end", type=float, default=None, help="end time in hours")
    ap.add_argument("--seed", type=int, default=None, help="random seed (one run)")
    ap.add_argument(
        "--seeds", default=None, help="comma-separated seeds, overriding the scene's list"
    )
    ap.add_argument("--n", type=int, default=None, help="number of particles N")
    ap.add_argument("--box", type=float, default=None, help="side length L in d0")
    ap.add_argument(
        "--out",
        default=None,
        help="output .npz for a single run (default out/run.npz for the default scene, "
        "out/SCENE.npz otherwise); for scans / several seeds a folder "
        "(default out/SCENE/) holding LABEL_seedK.npz",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a parameter; names: {', '.join(Params._fields)}",
    )
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    ap.add_argument(
        "--leap-tau",
        type=float,
        default=None,
        help="leap window in time units (0 = exact event-by-event mode; see "
        "docs/speed_accuracy.md)",
    )
    ap.add_argument(
        "--chunk-frames",
        type=int,
        default=None,
        help="frames per chunk written to disk (default 8)",
    )
    ap.add_argument("--resume", metavar="FILE", help="continue an interrupted run file")
    ap.add_argument(
        "--skip-complete",
        action="store_true",
        help="skip runs whose output file is already complete (continue a scan)",
    )
    ap.add_argument(
        "--no-summary", action="store_true", help="do not write summary.json and figures"
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _progress(done_h: float, total_h: float, t0: float, extra: str = "") -> None:
    width = 30
    frac = 0.0 if total_h <= 0 else min(done_h / total_h, 1.0)
    bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
    sys.stderr.write(f"\r[{bar}] {done_h:5.1f}/{total_h:.1f} h  {time.time() - t0:6.1f} s  {extra}")
    sys.stderr.flush()


class _Interrupted(KeyboardInterrupt):
    pass


def _on_sigterm(signum, frame):  # noqa: ARG001
    raise _Interrupted()


def _scene_from_args(args):
    from ._scene import SceneError, load_scene, validate_scene

    scene = load_scene(args.scene)
    size = {}
    if args.n is not None:
        size["n"] = args.n
    if args.box is not None:
        size["box"] = args.box
    if args.seed is not None:
        size["seeds"] = (args.seed,)
    if args.seeds is not None:
        try:
            size["seeds"] = tuple(int(v) for v in args.seeds.split(","))
        except ValueError:
            raise SceneError(f"--seeds={args.seeds!r}: give integers like 0,1,2") from None
    out = scene.output
    if args.box is not None and args.box != scene.box and out.kymograph_lines:
        # kymograph lines are drawn in the scene's box; keep them in place relative to it
        f = args.box / scene.box
        out = out._replace(
            kymograph_lines=tuple(
                ln._replace(origin=(ln.origin[0] * f, ln.origin[1] * f), length=ln.length * f)
                for ln in out.kymograph_lines
            )
        )
    if args.t_end is not None:
        if not args.t_end >= 0:
            raise SceneError(f"--t-end={args.t_end} must be >= 0 hours")
        out = out._replace(t_end_h=args.t_end)
    num = scene.numerics
    if args.float32:
        num = num._replace(dtype="float32", tol=max(num.tol, 1e-3))
    if args.leap_tau is not None:
        num = num._replace(leap_tau=args.leap_tau)
    overrides = parse_assignments(args.set)
    params = scene.params._replace(**overrides) if overrides else scene.params
    return validate_scene(scene._replace(output=out, numerics=num, params=params, **size))


def _outputs(scene, runs, out_arg):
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


def _is_complete(path: str) -> bool:
    from ._output import read_run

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

    from . import __version__
    from ._api import carry_treedef, simulate
    from ._init import init_state
    from ._output import write_run
    from ._plot import save_final_png
    from ._scene import scene_to_toml, schedule_segments, sim_config, t_end_units
    from ._simulate import Frames

    dtype = jnp.float32 if sub.numerics.dtype == "float32" else jnp.float64
    config = sim_config(sub)._replace(leap_tau=sub.numerics.leap_tau)
    t_end = t_end_units(sub)
    state = init_state(seed, sub.n, sub.box, sub.params, dtype=dtype)
    schedule = [(t0 * PER_HOUR, p) for t0, _, p in schedule_segments(sub)[1:]]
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
        chunks.append(resume_file.frames)
        wall_before = float(resume_file.meta.get("wall_seconds", 0.0))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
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
        t_end=t_end,
        config=config,
        chunk_frames=chunk_frames,
        on_chunk=on_chunk,
        schedule=schedule,
        resume=resume,
        check=False,
    )
    frames = write(traj.final, complete=int(traj.final.status.error) == 0)
    if not quiet:
        sys.stderr.write("\n")
    from ._simulate import check_status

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
    print(f"wrote {out} and {png}")
    return {"out": out, "wall_seconds": wall, "S_final": float(frames.S[-1])}


def _run_continuum(args, scene) -> int:
    """A ``model = "continuum"`` scene: measure s±(q), compare, write figure + summary."""
    from ._continuum_scene import run_continuum_scene
    from ._scene import SceneError

    unused = [
        f"--{k.replace('_', '-')}"
        for k in ("t_end", "seed", "seeds", "n", "box", "leap_tau", "chunk_frames", "resume")
        if getattr(args, k, None) is not None
    ]
    if unused:
        raise SceneError(
            f"{', '.join(unused)} do not apply to the continuum scene {scene.name!r}; "
            "use --set NAME=VALUE (E, C, alpha, rho0, F_star, D_rho), --float32 and --out"
        )
    if args.set:
        from ._continuum_scene import with_params

        params = dict(scene.params)
        for item in args.set:
            name, sep, value = item.partition("=")
            if not sep:
                raise SceneError(f"--set {item!r}: expected NAME=VALUE, e.g. --set F_star=1")
            try:
                params[name.strip()] = float(value)
            except ValueError:
                raise SceneError(f"--set {item!r}: value {value!r} is not a number") from None
        scene = with_params(scene, params)
    if args.float32:
        from ._continuum_scene import FLOAT32_MIN_RTOL

        scene = scene._replace(
            dtype="float32",
            rtol=max(scene.rtol, FLOAT32_MIN_RTOL),
            atol=max(scene.atol, FLOAT32_MIN_RTOL / 10),
            tolerance=max(scene.tolerance, 5e-3),
        )
        print(
            f"float32: rtol {scene.rtol:g}, atol {scene.atol:g}, check tolerance "
            f"{scene.tolerance:g} (float32 cannot meet tighter tolerances)",
            file=sys.stderr,
        )
    folder = args.out or f"out/{scene.name}"
    summary = run_continuum_scene(scene, folder, quiet=args.quiet)
    print(f"wrote {os.path.join(folder, 'summary.json')} and dispersion.png")
    return 0 if summary["passed"] else 1


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.chunk_frames is not None and args.chunk_frames < 1:
        raise ValueError(f"--chunk-frames={args.chunk_frames} must be >= 1")
    if args.resume:
        from ._output import read_run

        rf = read_run(args.resume)
        dtype64 = rf.meta["dtype"] == "float64"
    else:
        rf = None
        dtype64 = not args.float32
    import jax

    if dtype64:
        jax.config.update("jax_enable_x64", True)
    from ._scene import expand_scan, loads_scene

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        if rf is not None:
            if rf.meta.get("complete"):
                print(f"{args.resume} is already complete ({rf.meta['frames_done']} frames)")
                return 0
            sub = loads_scene(rf.meta["scene_toml"])
            run_one(
                sub,
                int(rf.meta["seed"]),
                args.resume,
                label=rf.meta.get("label", ""),
                chunk_frames=int(rf.meta["chunk_frames"]),
                quiet=args.quiet,
                resume_file=rf,
            )
            return 0
        from ._continuum_scene import ContinuumScene
        from ._scene import load_scene

        loaded = load_scene(args.scene)
        if isinstance(loaded, ContinuumScene):
            return _run_continuum(args, loaded)
        scene = _scene_from_args(args)
        runs = [(label, s) for label, _ in expand_scan(scene) for s in scene.seeds]
        subs = dict(expand_scan(scene))
        outs = _outputs(scene, runs, args.out)
        for (label, seed), out in zip(runs, outs, strict=True):
            if len(runs) > 1 and not args.quiet:
                print(f"run {label or scene.name} seed {seed} -> {out}", file=sys.stderr)
            if args.skip_complete and _is_complete(out):
                print(f"{out} is complete; skipped")
                continue
            run_one(
                subs[label],
                seed,
                out,
                label=label,
                chunk_frames=args.chunk_frames or 8,
                quiet=args.quiet,
            )
        if not args.no_summary:
            from ._figures import summarize_scene

            folder = os.path.dirname(os.path.abspath(outs[0]))
            prefix = "" if len(runs) > 1 else os.path.splitext(os.path.basename(outs[0]))[0] + "_"
            summarize_scene(
                scene, [(lab, s, o) for (lab, s), o in zip(runs, outs, strict=True)], folder, prefix
            )
            print(f"wrote {os.path.join(folder, prefix + 'summary.json')} and figures")
    except KeyboardInterrupt:
        sys.stderr.write(
            "\ninterrupted: every finished chunk is saved; continue with "
            "`jaxnodule run --resume FILE`\n"
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
