"""``jaxnodule bench``: the default scene, timed against the NumPy/SciPy baseline in one run.

Prints compile time, wall time, events/s, time per equilibrium solve and per
energy+gradient evaluation for exact mode and the leap settings, and the same numbers for
the plain NumPy/SciPy implementation of the same model (``jaxnodule/_bench/_baseline_numpy.py``,
which needs scipy), with the ratios. Every number comes from this
run; the machine is shared, so read the ratios.

Exact mode and the baseline alternate in segments of ``--segment-h`` simulated hours
(``jaxnodule/_bench/_interleaved.py``): run minutes apart, the two saw machines whose speed
differed by up to 1.5x, and the ratio of one run moved between 2.8x and 4.3x. The leap
settings, a few seconds each, run after them. ``--segment-h 0`` times exact mode in one
piece and the baseline after everything else, as before.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time


def _baseline_module():
    """The NumPy/SciPy reference implementation, shipped in the package (needs scipy)."""
    try:
        from .._bench import _baseline_numpy
    except ImportError as exc:  # scipy is a core dependency; guard broken installs anyway
        raise RuntimeError(
            f"the NumPy/SciPy baseline needs scipy ({exc}); install it with "
            "`pip install scipy` or run `jaxnodule bench --no-baseline`"
        ) from exc
    return _baseline_numpy


def build_parser():
    ap = argparse.ArgumentParser(prog="jaxnodule bench", description=__doc__)
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours (default 1)")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--box", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--leap-tau",
        type=float,
        action="append",
        default=None,
        help="leap windows to time (time units; repeatable; default 0.2 and 0.5)",
    )
    ap.add_argument(
        "--exact-geometry",
        action="append",
        choices=("kinetic", "certified"),
        default=None,
        help="insertion geometries to time exact mode with (repeatable; default kinetic, "
        "the simulation's default; certified is the witness-list search it replaced)",
    )
    ap.add_argument(
        "--exact-preconditioner",
        action="append",
        choices=("jacobi", "lu", "blocks"),
        default=None,
        help="CG preconditioners to time exact mode with (repeatable; default jacobi, the "
        "simulation's default; lu is the sparse LU of the Hessian reused over many events, "
        "measured slower; blocks the inverse Hessian blocks inside XLA, measured 1.1-1.2x; "
        "docs/speed_accuracy.md)",
    )
    ap.add_argument(
        "--refresh-evals",
        type=int,
        default=None,
        help="NewtonCG.refresh_evals of the lu and blocks variants (default: NewtonCG's)",
    )
    ap.add_argument(
        "--leap-substeps",
        type=int,
        action="append",
        default=None,
        help="SimConfig.leap_substeps to time each leap window with (repeatable; default 1)",
    )
    ap.add_argument(
        "--segment-h",
        type=float,
        default=None,
        help="simulated hours per segment in which exact mode and the baseline alternate "
        "(default: --hours / 8, at least one frame; 0: exact mode in one piece, the baseline "
        "at the end)",
    )
    ap.add_argument("--no-baseline", action="store_true", help="skip the NumPy/SciPy run")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.hours <= 0:
        raise ValueError(f"--hours={args.hours} must be > 0")
    import jax

    jax.config.update("jax_enable_x64", True)

    from .._bench._interleaved import time_interleaved
    from .._core import (
        PER_HOUR,
        NewtonCG,
        Params,
        SimConfig,
        energy_fn,
        init_state,
        pack,
        simulate,
    )

    p = Params()
    t_end = args.hours * PER_HOUR
    taus = args.leap_tau if args.leap_tau is not None else [0.2, 0.5]
    geoms = args.exact_geometry or ["kinetic"]
    preconds = args.exact_preconditioner or ["jacobi"]
    solvers = {pc: NewtonCG(preconditioner=pc) for pc in ("jacobi", "lu", "blocks")}
    if args.refresh_evals is not None:
        for pc in ("lu", "blocks"):
            solvers[pc] = solvers[pc]._replace(refresh_evals=args.refresh_evals)
    rows = []
    state = init_state(args.seed, args.n, args.box, p)
    variants = [(0.0, g, pc, 1) for g in geoms for pc in preconds]
    ks = args.leap_substeps or [1]
    variants += [(tau, "kinetic", "jacobi", k) for tau in taus for k in ks]
    save_every = SimConfig().save_every
    if args.segment_h is None:  # about 8 segments, a whole number of frames
        seg_frames = max(1, round(t_end / 8 / save_every))
        args.segment_h = seg_frames * save_every / PER_HOUR
    if args.segment_h < 0:
        raise ValueError(f"--segment-h={args.segment_h} must be >= 0 (0: no interleaving)")
    interleave = args.segment_h > 0 and not args.no_baseline
    inter = None
    for i, (tau, geom, pc, k) in enumerate(variants):
        solver = solvers[pc]
        cfg = SimConfig(box=args.box, leap_tau=tau, geometry=geom, solver=solver, leap_substeps=k)
        # the first exact variant (the default geometry and preconditioner unless others
        # are asked for) alternates with the baseline; the others run in one piece
        paired = interleave and i == 0
        chunk = round(args.segment_h * PER_HOUR / save_every) if paired else 16
        t0 = time.perf_counter()
        # compiles init and the chunk loop (its chunk size is static)
        simulate(p, state, t_end_h=1.0 / PER_HOUR, config=cfg, chunk_frames=max(chunk, 1))
        compile_s = time.perf_counter() - t0
        if paired:
            inter = time_interleaved(
                p,
                state,
                cfg,
                hours=args.hours,
                segment_h=args.segment_h,
                seed=args.seed,
                log=lambda line: print(line, file=sys.stderr, flush=True),
            )
            tr, wall = inter["trajectory"], inter["jax_s"]
        else:
            t0 = time.perf_counter()
            tr = simulate(p, state, t_end_h=t_end / PER_HOUR, config=cfg)
            wall = time.perf_counter() - t0
        c = tr.final.counters
        ev = int(c.removals) + int(c.insertions)
        solves = int(c.solves)
        rows.append(
            {
                "variant": ("jax exact" if tau == 0 else f"jax leap {tau:g}")
                + ("" if geom == "kinetic" else f" ({geom})")
                + (f" {pc}" if pc != "jacobi" else "")
                + (f"{solver.refresh_evals}" if solver.refresh_evals is not None else "")
                + (f" K{k}" if k > 1 else ""),
                "compile_s": compile_s,
                "wall_s": wall,
                "events": ev,
                "events_per_s": ev / wall,
                "solves": solves,
                "ms_per_solve_and_step": 1e3 * wall / solves,
                "evals_per_solve": int(c.solver_evaluations) / solves,
                "S_end": float(tr.frames.S[-1]),
            }
        )
        print(f"  timed {rows[-1]['variant']}: {wall:.1f} s", file=sys.stderr, flush=True)
    # one energy+gradient evaluation at the final state of the exact run (median of 50)
    st = tr.final.state
    e = energy_fn(SimConfig().mechanisms)
    nbrs = tr.final.nbrs
    from .._core import PAIR_MARGIN, repulsion_pairs

    cap = SimConfig().pair_capacity * args.n
    nb, _ = repulsion_pairs(st.particles.r, nbrs.idx, p.d_core + 2 * PAIR_MARGIN, cap)
    g = jax.jit(jax.grad(lambda x: e(x, st.particles, st.links, p, nb)))
    x = pack(st.particles.r, st.particles.phi)
    jax.block_until_ready(g(x))
    ts = []
    for _ in range(50):
        t0 = time.perf_counter()
        jax.block_until_ready(g(x))
        ts.append(time.perf_counter() - t0)
    eval_ms = 1e3 * statistics.median(ts)
    base = None
    if inter is not None:
        base = {
            "variant": "numpy/scipy baseline",
            "wall_s": inter["baseline_s"],
            "events": inter["baseline_events"],
            "events_per_s": inter["baseline_events"] / inter["baseline_s"],
            "interleaved_with": rows[0]["variant"],
            "segment_h": args.segment_h,
            "segments": inter["segments"],
            "median_segment_ratio": inter["median_segment_ratio"],
            "ms_per_solve": inter["baseline_solve_ms"],
            "eval_ms": inter["baseline_eval_ms"],
            "lbfgs_iter_mean": inter["baseline_lbfgs_iter"],
        }
    elif not args.no_baseline:
        mod = _baseline_module()
        b = mod.run_baseline(
            seed=args.seed, n=args.n, box=args.box, t_end=t_end, params=p, state=None
        )
        base = {
            "variant": "numpy/scipy baseline",
            "wall_s": b["wall_s"],
            "events": b["n_events"],
            "events_per_s": b["events_per_s"],
            "ms_per_solve": b["solve_ms_mean"],
            "eval_ms": b["eval_ms_mean"],
            "lbfgs_iter_mean": b["lbfgs_iter_mean"],
        }
    print(
        f"\ndefault scene N={args.n}, L={args.box:g}, {args.hours:g} h simulated, seed "
        f"{args.seed}, float64; jax devices {jax.devices()}"
    )
    print(
        f"{'variant':22s} {'compile s':>9s} {'wall s':>8s} {'events':>7s} {'events/s':>9s} "
        f"{'ms/step':>8s} {'evals/solve':>11s} {'vs baseline':>11s}"
    )
    for r in rows:
        ratio = f"{base['wall_s'] / r['wall_s']:10.2f}x" if base else "-"
        print(
            f"{r['variant']:22s} {r['compile_s']:9.1f} {r['wall_s']:8.2f} {r['events']:7d} "
            f"{r['events_per_s']:9.1f} {r['ms_per_solve_and_step']:8.2f} "
            f"{r['evals_per_solve']:11.1f} {ratio:>11s}"
        )
    if base:
        print(
            f"{base['variant']:22s} {'-':>9s} {base['wall_s']:8.2f} {base['events']:7d} "
            f"{base['events_per_s']:9.1f} {base['ms_per_solve']:8.2f} "
            f"{base['lbfgs_iter_mean']:11.1f} {'1.00x':>11s}"
        )
    if inter is not None:
        segs = inter["segments"]
        print(
            f"\n{rows[0]['variant']} and the baseline alternated in {len(segs)} segments of "
            f"{args.segment_h:g} h (the baseline reseeded per segment):"
        )
        print(
            f"{'to h':>6s} {'exact s':>8s} {'baseline s':>10s} {'ratio':>7s} {'events':>7s} base ev"
        )
        for r in segs:
            print(
                f"{r['t_end_h']:6.2f} {r['jax_s']:8.2f} {r['baseline_s']:10.2f} "
                f"{r['baseline_s'] / max(r['jax_s'], 1e-9):6.2f}x {r['jax_events']:7d} "
                f"{r['baseline_events']:7d}"
            )
        print(
            f"ratio of the totals {inter['total_ratio']:.2f}x, median of the segment ratios "
            f"{inter['median_segment_ratio']:.2f}x"
        )
    print(
        f"energy+gradient evaluation (N={args.n}, with soft core): jax {eval_ms:.3f} ms"
        + (f", numpy {base['eval_ms']:.3f} ms" if base else "")
    )
    print(
        "ms/step = wall / (equilibrium solves): each step is one geometry update, one "
        "event (or leap window) and one solve"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "baseline": base, "eval_ms": eval_ms}, fh, indent=1)
    return 0
