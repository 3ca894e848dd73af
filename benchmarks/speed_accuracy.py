"""Speed–accuracy trade of every numerical knob, against exact float64, in one run.

Knobs: equilibrium tolerance, the Δt cap, the leap window τ (``SimConfig.leap_tau``) and
float32 against float64. For every variant and seed the same initial state is run; seeds
are interleaved across variants so that machine-load drift hits all variants alike.

Error of an observable = |mean over seeds (variant) − mean over seeds (exact)| divided by
the seed-to-seed standard deviation of the exact runs, averaged over the hourly frames
(S(t), link count) or taken at the end (tension distribution: mean, std and 90 % quantile
of active-link tensions; clusters: count and mean size). "Within noise" = error below the
standard error of a difference of two means of n seeds, √(2/n) (0.5 for 8 seeds).

Run:  python benchmarks/speed_accuracy.py [--n 100 --box 10 --hours 8 --seeds 8] [--resume]
      (writes docs/results/speed_accuracy.json and docs/speed_accuracy.png)

Variants run in groups of ``--group-size`` (default 6) beside the exact reference, each
group's loops compiled once at its start: jaxnodule keeps 8 compiled event loops, so one
interleaved pass over all 18 variants recompiled every run (the 2026-12-24/25 run's walls
were ~30 s of compile each; its accuracy columns stand). Speed-ups are against the exact
runs of the same group.

Finished work is kept: after each seed of a group the runs so far are written to
``OUT.partial.json``; ``--resume`` reads it (same settings and variants, else an error)
and goes on from the next seed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import clusters  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
DOCS = os.path.join(HERE, "..", "docs")


def variants():
    """(name, dtype, SimConfig kwargs). The first is the reference."""
    return [
        ("exact f64 tol1e-8", "f64", dict()),
        ("tol 1e-6", "f64", dict(solver=jn.NewtonCG(tol=1e-6))),
        ("tol 1e-4", "f64", dict(solver=jn.NewtonCG(tol=1e-4))),
        ("dt_cap 0.1", "f64", dict(dt_cap=0.1)),
        ("leap 0.05", "f64", dict(leap_tau=0.05)),
        ("leap 0.1", "f64", dict(leap_tau=0.1)),
        ("leap 0.1 K2", "f64", dict(leap_tau=0.1, leap_substeps=2)),
        ("leap 0.2", "f64", dict(leap_tau=0.2)),
        ("leap 0.2 K2", "f64", dict(leap_tau=0.2, leap_substeps=2)),
        ("leap 0.5", "f64", dict(leap_tau=0.5)),
        ("leap 0.5 K2", "f64", dict(leap_tau=0.5, leap_substeps=2)),
        ("leap 0.5 K4", "f64", dict(leap_tau=0.5, leap_substeps=4)),
        ("leap 0.5 K8", "f64", dict(leap_tau=0.5, leap_substeps=8)),
        ("leap 1.0 K4", "f64", dict(leap_tau=1.0, leap_substeps=4)),
        ("leap 1.0", "f64", dict(leap_tau=1.0)),
        ("f32 exact tol1e-4", "f32", dict(solver=jn.NewtonCG(tol=1e-4))),
        ("f32 exact tol1e-3", "f32", dict(solver=jn.NewtonCG(tol=1e-3))),
        ("f32 leap 0.5 tol1e-3", "f32", dict(solver=jn.NewtonCG(tol=1e-3), leap_tau=0.5)),
    ]


def observables(tr, box, per_hour):
    f = tr.frames
    idx = np.arange(per_hour, f.t.shape[0], per_hour)  # t = 0 is shared
    act = f.active[-1]
    ten = np.asarray(f.tension[-1], float)[act]
    cl = clusters(np.asarray(f.r[-1], float), box)
    return {
        "S": np.asarray(f.S, float)[idx],
        "links": np.asarray(f.n_links, float)[idx],
        "tension_mean": float(ten.mean()),
        "tension_std": float(ten.std()),
        "tension_q90": float(np.quantile(ten, 0.9)),
        "cluster_count": float(cl.count),
        "cluster_mean_size": float(cl.mean_size) if cl.count else 0.0,
        "removals": float(tr.final.counters.removals),
        "insertions": float(tr.final.counters.insertions),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--box", type=float, default=10.0)
    ap.add_argument("--hours", type=float, default=8.0)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--only", default=None, help="comma-separated variant names")
    ap.add_argument("--out", default=os.path.join(DOCS, "results", "speed_accuracy.json"))
    ap.add_argument("--png", default=os.path.join(DOCS, "speed_accuracy.png"))
    ap.add_argument("--resume", action="store_true", help="go on from OUT.partial.json")
    ap.add_argument(
        "--group-size",
        type=int,
        default=6,
        help="variants per group beside the exact reference (<= 7: jaxnodule keeps 8 "
        "compiled loops)",
    )
    args = ap.parse_args(argv)
    p = jn.Params()
    vs = variants()
    if args.only:
        keep = set(args.only.split(","))
        vs = [v for v in vs if v[0] in keep or v is vs[0]]
    t_end = args.hours * jn.PER_HOUR
    # Variants run in groups that share the exact reference: jaxnodule keeps 8 compiled
    # event loops (an lru_cache bounded by the kernel's memory-map limit), so an interleaved
    # pass over all 18 variants recompiled every run, and the walls of the 2026-12-25 run
    # were ~30 s of compile each (its accuracy columns are unaffected). Within a group the
    # seeds are interleaved across variants as before, and speed-ups are against the
    # exact runs of the same group.
    if not 1 <= args.group_size <= 7:
        raise SystemExit(
            f"--group-size={args.group_size}: must be 1 to 7 (with the exact reference, at "
            "most the 8 loops jaxnodule keeps compiled)"
        )
    ref_name = vs[0][0]
    others = vs[1:]
    groups = [
        [vs[0], *others[i : i + args.group_size]] for i in range(0, len(others), args.group_size)
    ] or [[vs[0]]]
    res = {name: {"wall": [], "steps": [], "events": [], "obs": []} for name, _, _ in vs}
    res[ref_name]["wall_by_group"] = [[] for _ in groups]
    compile_s = {}
    partial = args.out + ".partial.json"
    settings = dict(
        n=args.n,
        box=args.box,
        hours=args.hours,
        seeds=args.seeds,
        variants=[v[0] for v in vs],
        group_size=args.group_size,
    )
    done = [0, 0]  # (group, seeds done in it)
    if args.resume:
        with open(partial) as fh:
            saved = json.load(fh)
        if saved["settings"] != settings:
            raise SystemExit(
                f"--resume: {partial} was written with {saved['settings']}, not {settings}; "
                "rerun with those settings or without --resume"
            )
        res, done, compile_s = saved["res"], saved["done"], saved["compile_s"]
        print(f"resumed from {partial}: group {done[0]}, {done[1]} seeds done", flush=True)
    for g, group in enumerate(groups):
        if g < done[0]:
            continue
        configs = {}
        for name, dt, kw in group:  # compile this group's loops (they stay cached)
            cfg = jn.SimConfig(box=args.box, **kw)
            dtype = jnp.float32 if dt == "f32" else jnp.float64
            st = jn.init_state(10_000, args.n, args.box, p, dtype=dtype)
            t0 = time.perf_counter()
            jn.simulate(p, st, t_end_h=1.0 / jn.PER_HOUR, config=cfg)  # compile, 1 frame
            compile_s.setdefault(name, time.perf_counter() - t0)
            configs[name] = (cfg, dtype)
        first = done[1] if g == done[0] else 0
        for seed in range(first, args.seeds):
            for name, _, _ in group:
                cfg, dtype = configs[name]
                st = jn.init_state(seed, args.n, args.box, p, dtype=dtype)
                t0 = time.perf_counter()
                try:
                    tr = jn.simulate(p, st, t_end_h=t_end / jn.PER_HOUR, config=cfg)
                except jn.SimulationError as exc:
                    res[name].setdefault("failed", []).append(f"seed {seed}: {exc}")
                    print(f"  {name} seed {seed} FAILED: {exc}", flush=True)
                    continue
                wall = time.perf_counter() - t0
                if name == ref_name:
                    res[name]["wall_by_group"][g].append(wall)
                    if g > 0:  # the reference is deterministic: keep one copy of its runs
                        continue
                res[name]["wall"].append(wall)
                c = tr.final.counters
                res[name]["steps"].append(int(c.solves))
                res[name]["events"].append(int(c.removals) + int(c.insertions))
                res[name]["obs"].append(observables(tr, args.box, int(jn.PER_HOUR)))
            print(f"group {g + 1}/{len(groups)} seed {seed} done", flush=True)
            with open(partial, "w") as fh:  # a long run never loses a finished seed
                json.dump(
                    dict(
                        settings=settings,
                        done=[g, seed + 1] if seed + 1 < args.seeds else [g + 1, 0],
                        compile_s=compile_s,
                        res=res,
                    ),
                    fh,
                    default=lambda a: np.asarray(a).tolist(),
                )
    group_of = {name: g for g, group in enumerate(groups) for name, _, _ in group[1:]}
    group_of[ref_name] = 0

    ref = res[vs[0][0]]["obs"]

    def stack(obs, key):
        return np.array([o[key] for o in obs], float)

    keys = [
        "S",
        "links",
        "tension_mean",
        "tension_std",
        "tension_q90",
        "cluster_count",
        "cluster_mean_size",
        "removals",
        "insertions",
    ]
    summary = []
    for name, _, _ in vs:
        r = res[name]
        errs, signed = {}, {}
        if not r["obs"]:
            summary.append({"variant": name, "failed": r.get("failed", [])})
            continue
        for key in keys:
            a, b = stack(r["obs"], key), stack(ref, key)
            spread = b.std(axis=0, ddof=1)
            spread = np.where(spread > 0, spread, np.nan)
            d = (a.mean(axis=0) - b.mean(axis=0)) / spread
            errs[key] = float(np.nanmean(np.abs(d)))
            signed[key] = float(np.nanmean(d))
        ref_wall = statistics.median(res[ref_name]["wall_by_group"][group_of[name]])
        summary.append(
            {
                "variant": name,
                "compile_s": compile_s[name],
                "wall_median_s": statistics.median(r["wall"]),
                "group": group_of[name],
                "speedup_vs_exact_in_group": ref_wall / statistics.median(r["wall"]),
                "steps_mean": float(np.mean(r["steps"])),
                "events_mean": float(np.mean(r["events"])),
                "errors_in_seed_sd": errs,
                "signed_errors_in_seed_sd": signed,
                "max_error": float(np.nanmax(list(errs.values()))),
                "S_end_mean": float(stack(r["obs"], "S")[:, -1].mean()),
                "n_ok": len(r["obs"]),
                "failed": r.get("failed", []),
            }
        )
    hdr = (
        f"{'variant':20s} {'compile s':>9s} {'wall s':>8s} {'speedup':>8s} {'steps':>7s} "
        f"{'events':>7s} {'S_end':>6s} " + " ".join(f"{k[:10]:>10s}" for k in keys) + "   max"
    )
    print(
        f"\nN={args.n}, L={args.box}, {args.hours} h, {args.seeds} seeds; errors in units of "
        f"the exact runs' seed-to-seed s.d. (noise level of a difference of means: "
        f"{np.sqrt(2 / args.seeds):.2f})"
    )
    print(hdr)
    for s in summary:
        if "wall_median_s" not in s:
            print(f"{s['variant']:20s} all runs failed: {s['failed'][:1]}")
            continue
        print(
            f"{s['variant']:20s} {s['compile_s']:9.1f} {s['wall_median_s']:8.2f} "
            f"{s['speedup_vs_exact_in_group']:8.1f} {s['steps_mean']:7.0f} {s['events_mean']:7.0f} "
            f"{s['S_end_mean']:6.2f} "
            + " ".join(f"{s['errors_in_seed_sd'][k]:10.2f}" for k in keys)
            + f"  {s['max_error']:5.2f}"
            + (f"  ({len(s['failed'])} failed)" if s["failed"] else "")
        )
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(
            {
                "n": args.n,
                "box": args.box,
                "hours": args.hours,
                "seeds": args.seeds,
                "noise_level": float(np.sqrt(2 / args.seeds)),
                "summary": summary,
                # per-seed observables and wall times, so that a later reading (or a
                # reviewer) can recompute any error without rerunning
                "exact_wall_by_group": res[ref_name]["wall_by_group"],
                "runs": {
                    name: {
                        "wall": r["wall"],
                        "obs": [
                            {k: np.asarray(v).tolist() for k, v in o.items()} for o in r["obs"]
                        ],
                    }
                    for name, r in res.items()
                },
            },
            fh,
            indent=1,
        )
    print(f"wrote {args.out}")
    plot(args.out, args.png)


def plot(json_path, png_path):
    """Pareto plot: max error (seed s.d.) against wall time, from the saved results."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(json_path) as fh:
        data = json.load(fh)
    fig, ax = plt.subplots(figsize=(6, 4))
    for s in data["summary"]:
        if "wall_median_s" not in s:
            continue
        ax.scatter(
            s["wall_median_s"], s["max_error"], color="k" if "f32" not in s["variant"] else "C3"
        )
        ax.annotate(
            s["variant"],
            (s["wall_median_s"], s["max_error"]),
            fontsize=7,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax.axhline(data["noise_level"], ls="--", color="0.5", lw=1)
    ax.text(
        ax.get_xlim()[0],
        data["noise_level"],
        " noise level √(2/n)",
        va="bottom",
        fontsize=7,
        color="0.4",
    )
    ax.set_xscale("log")
    ax.set_xlabel("wall time per run, s (median over seeds)")
    ax.set_ylabel("max observable error / seed s.d.")
    ax.set_title(
        f"N={data['n']}, L={data['box']}, {data['hours']} h, {data['seeds']} seeds", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)
    print(f"wrote {png_path}")


if __name__ == "__main__":
    main()
