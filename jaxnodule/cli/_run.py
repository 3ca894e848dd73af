"""``jaxnodule run``: run a scene (default: the paper's default scene) with progress.

Parses the command line into a :class:`jaxnodule.Scene` and hands it to the runner
(:func:`jaxnodule.internal.run_scan`, :func:`jaxnodule.internal.run_one`); every output
rule (atomic chunks, ``--resume``, ``--skip-complete``) lives there.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from .._core import Params
from .._runner import on_sigterm, run_one, run_scan
from ._args import add_executor_args, executor_from_args, parse_assignments


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule run",
        description="Run a scene: a built-in name (see `jaxnodule scenes`) or a TOML file. "
        "Default: the paper's default scene, N=400 cells in a 20x20 d0 square for 16 h "
        "(Fig. model_dev), a frame every 10 min.",
    )
    ap.add_argument("scene", nargs="?", default="default", help="scene name or TOML file")
    ap.add_argument(
        "--t-end-h",
        "--t-end",
        dest="t_end",
        type=float,
        default=None,
        help="end time in hours (--t-end is the same option)",
    )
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
        help="leap window in model time units of 1/B = 10 min, as SimConfig.leap_tau and "
        "the scene files' [numerics] leap_tau (0 = exact event-by-event mode; see "
        "docs/speed_accuracy.md)",
    )
    ap.add_argument(
        "--leap-substeps",
        type=int,
        default=None,
        help="leap mode: sub-steps of rest-length adaptation and equilibrium per window, "
        "with the window's events at its midpoint, as [numerics] leap_substeps (1 when a "
        "scene does not set it; the default scene runs --leap-tau 0.2 --leap-substeps 2, "
        "within the seed spread of exact mode there, see docs/speed_accuracy.md)",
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
    add_executor_args(
        ap,
        "where the runs of a scan go (docs/distributed.md): in this process (default), or on "
        "Dask (pip install 'jaxnodule[dask]'). Each (scan point, seed) is one task writing "
        "its own file; a killed worker's task is retried and resumes its partial file.",
    )
    return ap


def _scene_from_args(args):
    from .._scenes import SceneError, load_scene, validate_scene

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
        if args.leap_tau == 0 and args.leap_substeps is None:
            # exact mode has no windows: do not carry the scene's sub-step count into
            # the metadata of an exact run
            num = num._replace(leap_substeps=1)
    if args.leap_substeps is not None:
        num = num._replace(leap_substeps=args.leap_substeps)
    overrides = parse_assignments(args.set, names=Params._fields)
    params = scene.params._replace(**overrides) if overrides else scene.params
    return validate_scene(scene._replace(output=out, numerics=num, params=params, **size))


def _run_continuum(args, scene) -> int:
    """A ``model = "continuum"`` scene: measure s±(q), compare, write figure + summary."""
    from .._runner import run_continuum_scene
    from .._scenes import SceneError

    unused = [
        f"--{k.replace('_', '-')}"
        for k in (
            "t_end",
            "seed",
            "seeds",
            "n",
            "box",
            "leap_tau",
            "leap_substeps",
            "chunk_frames",
            "resume",
        )
        if getattr(args, k, None) is not None
    ]
    if unused:
        raise SceneError(
            f"{', '.join(unused)} do not apply to the continuum scene {scene.name!r}; "
            "use --set NAME=VALUE (E, C, alpha, rho0, F_star, D_rho), --float32 and --out"
        )
    if args.set:
        from .._scenes import with_params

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
        from .._scenes import FLOAT32_MIN_RTOL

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
        from .._io import read_run

        rf = read_run(args.resume)
        dtype64 = rf.meta["dtype"] == "float64"
    else:
        rf = None
        dtype64 = not args.float32
    import jax

    if dtype64:
        jax.config.update("jax_enable_x64", True)
    from .._scenes import loads_scene

    previous = signal.signal(signal.SIGTERM, on_sigterm)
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
        from .._scenes import ContinuumScene, load_scene

        loaded = load_scene(args.scene)
        if isinstance(loaded, ContinuumScene):
            return _run_continuum(args, loaded)
        run_scan(
            _scene_from_args(args),
            args.out,
            chunk_frames=args.chunk_frames or 8,
            skip_complete=args.skip_complete,
            summary=not args.no_summary,
            quiet=args.quiet,
            executor=executor_from_args(args),
        )
    except KeyboardInterrupt:
        sys.stderr.write(
            "\ninterrupted: every finished chunk is saved; continue with "
            "`jaxnodule run --resume FILE`\n"
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
