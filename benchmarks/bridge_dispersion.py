"""The particle model's own dispersion relation s(q), against the continuum's s+(q).

For each seed (an independent layer): ``prepare_layer`` (the paper's random layer, N cells
at ρ, remodelling with every rule but the anchor drift for ``--prep-hours``), then
``grow_layer`` with the drift switched on, in exact mode and, on the same prepared layer,
in leap mode (``--leap-tau``). Density modes are taken over the interior window with a
Hann taper at each ``--margins`` value and their growth rates measured with the lag
regression of ``mode_growth`` (docs/bridge.md, "The particle model's dispersion
relation"). Errors are delete-one jackknife over seeds.

The continuum's prediction uses the *measured* bridge of ``--bridge`` (a ``jaxnodule
bridge`` summary JSON) with no fitting: s+(q) at the shell's |q|, and the same seen through
the taper (``windowed_rate``). Its error comes from the bridge's seed errors (normal draws
of Ẽ, C̃, α̃, σ*'ρ0).

Per-seed frames are kept in ``--workdir`` (one .npz per seed and mode); a rerun skips the
seeds already there, so an interrupted run loses nothing finished.

Run:  python benchmarks/bridge_dispersion.py [--n 400 --seeds 32 --prep-hours 6
      --hours 2 --leap-tau 0.5 --margins 1,3] [--workdir DIR] [--json out.json]
      [--figure out.png]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import continuum  # noqa: E402
import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    default_window,
    density_modes,
    grow_layer,
    mode_growth,
    prepare_layer,
    relative_diffusivity,
    windowed_rate,
)

#: density of which positions: the cells', or their substrate anchors' (the coarse density
#: without the cells' fast jitter about their anchors)
FIELDS = {"cells": "r", "anchors": "a"}


def run_seed(args, params, seed, path):
    t0 = time.perf_counter()
    state = prepare_layer(
        params,
        n=args.n,
        density=args.density,
        seed=seed,
        prep_hours=args.prep_hours,
        prep_leap_tau=args.prep_leap_tau,
    )
    box = math.sqrt(args.n / args.density)
    t1 = time.perf_counter()
    out = {}
    for label, tau in (("exact", 0.0), ("leap", args.leap_tau)):
        if label == "leap" and tau <= 0:
            continue
        g = grow_layer(
            state,
            params,
            box=box,
            seed=seed,
            hours=args.hours,
            leap_tau=tau,
            save_every=args.save_every,
        )
        out[f"{label}_r"] = g.r
        out[f"{label}_a"] = g.r0
        out[f"{label}_t"] = g.t
        out[f"{label}_S"] = g.S
        out[f"{label}_events"] = np.array([g.removals, g.insertions])
        out[f"{label}_wall"] = np.array(time.perf_counter() - t1)
        t1 = time.perf_counter()
    out["prep_wall"] = np.array(t1 - t0)
    np.savez(path + ".tmp.npz", **out)
    os.replace(path + ".tmp.npz", path)  # a seed is either complete on disk or absent


def bridge_params(path, draws=0, rng=None):
    """MaxwellParams of the measured bridge; with draws > 0 a list of normal draws too."""
    with open(path) as f:
        b = json.load(f)
    keys = ("modulus", "relaxation_rate", "drag", "sigma_slope")

    def make(v):
        return continuum.MaxwellParams(E=v[0], C=v[1], alpha=v[2], rho0=1.0, F_star=v[3])

    mean = [b[k]["value"] for k in keys]
    se = [b[k]["se"] for k in keys]
    samples = []
    for _ in range(draws):
        v = [rng.normal(m, s) for m, s in zip(mean, se, strict=True)]
        if min(v) > 0:
            samples.append(make(v))
    return make(mean), samples, b


def drag_law_rate(cont, params, density):
    """s+(q) with the measured quasi-static failure of the drag, α̃(q) = α̃(1 + Ẽq²/(ρk0))
    (docs/bridge.md, the drag section), as an interpolant: ``dispersion_relation`` takes a
    scalar α̃, so it is evaluated on a grid of q, one α̃(q) at a time."""
    e, al = float(cont.E), float(cont.alpha)
    grid = np.linspace(0.0, 12.0, 481)
    vals = []
    for q in grid:
        a_q = al * (1.0 + e * q**2 / (density * float(params.k0)))
        p = continuum.MaxwellParams(
            E=e, C=float(cont.C), alpha=a_q, rho0=1.0, F_star=float(cont.F_star)
        )
        vals.append(float(continuum.dispersion_relation(np.asarray([q]), p)[0][0]))
    vals = np.asarray(vals)
    return lambda q: np.interp(np.asarray(q, float), grid, vals)


def analyse(
    args,
    data,
    params,
    margin,
    label,
    cont,
    cont_draws,
    side_box,
    cont_d=None,
    drag_fn=None,
    field="cells",
):
    window = default_window(np.zeros((1, 2)), params, side_box, margin)
    side = window[1] - window[0]
    amps, norms = [], []
    for d in data:
        ns, q, a, nm = density_modes(d[f"{label}_{FIELDS[field]}"], window, args.n_max)
        amps.append(a)
        norms.append(nm)
    t = data[0][f"{label}_t"]
    lags = tuple(float(x) for x in args.lags.split(","))
    g = mode_growth(np.stack(amps), t, ns, q=q, t_from=args.t_from, lags=lags, norm=np.stack(norms))
    per_hour = 6.0

    def sp(p, qq):
        return np.asarray(continuum.dispersion_relation(np.asarray(qq, float), p)[0])

    base = t[(t >= args.t_from - 1e-9) & (t <= t[-1] - max(lags) + 1e-9)]
    rows = []
    for k, qk, m, s, se, ps, pse in zip(
        g.shell, g.q, g.modes, g.rate, g.se, g.power_rate, g.power_se, strict=True
    ):
        n_rep = (int(k), 0)
        s_c = float(sp(cont, [qk])[0])
        s_w = windowed_rate(lambda qq: sp(cont, qq), n_rep, side, lags=lags, t_base=base)
        draws = [
            windowed_rate(lambda qq, p=p: sp(p, qq), n_rep, side, lags=lags, t_base=base)
            for p in cont_draws
        ]
        s_d = (
            windowed_rate(lambda qq: sp(cont_d, qq), n_rep, side, lags=lags, t_base=base)
            if cont_d is not None
            else float("nan")
        )
        s_q = (
            windowed_rate(drag_fn, n_rep, side, lags=lags, t_base=base)
            if drag_fn is not None
            else float("nan")
        )
        rows.append(
            {
                "continuum_drag_law_windowed_per_hour": s_q * per_hour,
                "continuum_D_windowed_per_hour": s_d * per_hour,
                "shell": int(k),
                "q": float(qk),
                "wavelength": float(2 * math.pi / qk),
                "modes_per_seed": int(m),
                "rate_per_hour": float(s * per_hour),
                "se_per_hour": float(se * per_hour),
                "power_rate_per_hour": float(ps * per_hour),
                "power_se_per_hour": float(pse * per_hour),
                "continuum_per_hour": s_c * per_hour,
                "continuum_windowed_per_hour": s_w * per_hour,
                "continuum_windowed_se_per_hour": float(np.std(draws, ddof=1) * per_hour)
                if len(draws) > 1
                else float("nan"),
                "power_first": float(g.power[list(g.shell).index(k)][0]),
                "power_last": float(g.power[list(g.shell).index(k)][-1]),
            }
        )
    return {"margin": margin, "window_side": side, "mode": label, "field": field, "rows": rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--density", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--prep-hours", type=float, default=6.0)
    ap.add_argument("--prep-leap-tau", type=float, default=0.5)
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--save-every", type=float, default=0.5)
    ap.add_argument("--leap-tau", type=float, default=0.5)
    ap.add_argument("--margins", default="1,3")
    ap.add_argument("--fields", default="anchors,cells")
    ap.add_argument("--n-max", type=int, default=8)
    ap.add_argument("--t-from", type=float, default=2.0)
    ap.add_argument("--lags", default="2,3,4,5,6")
    ap.add_argument("--bridge", default="docs/results/bridge_N144/bridge.json")
    ap.add_argument("--workdir", default="/tmp/jaxnodule_dispersion")
    ap.add_argument("--analyse-only", action="store_true")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a jaxnodule.Params field (repeatable), e.g. --set g=0.1; the "
        "continuum columns still use --bridge",
    )
    ap.add_argument("--json")
    ap.add_argument("--figure")
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in jn.Params._fields or not value:
            raise SystemExit(f"--set {item!r}: use NAME=VALUE with NAME one of {jn.Params._fields}")
        overrides[name] = float(value)
    params = jn.Params()._replace(**overrides)
    os.makedirs(args.workdir, exist_ok=True)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    tag = f"n{args.n}_rho{args.density:g}_p{args.prep_hours:g}_h{args.hours:g}" + "".join(
        f"_{k}{v:g}" for k, v in sorted(overrides.items())
    )
    paths = {s: os.path.join(args.workdir, f"{tag}_seed{s}.npz") for s in seeds}
    for s in seeds:
        if args.analyse_only or os.path.exists(paths[s]):
            continue
        run_seed(args, params, s, paths[s])
        d = np.load(paths[s])
        print(
            f"seed {s}: prep {float(d['prep_wall']):.1f} s, exact {float(d['exact_wall']):.1f} s"
            + (f", leap {float(d['leap_wall']):.1f} s" if "leap_wall" in d else "")
            + f"; exact events {d['exact_events'].tolist()}",
            flush=True,
        )
    data = [dict(np.load(paths[s])) for s in seeds if os.path.exists(paths[s])]
    print(f"{len(data)} seeds on disk")
    rng = np.random.default_rng(12345)
    cont, draws, bridge = bridge_params(args.bridge, draws=200, rng=rng)
    box = math.sqrt(args.n / args.density)
    # D_rho: each seed's cells walking relative to their neighbourhood (exact runs)
    win0 = default_window(np.zeros((1, 2)), params, box, float(args.margins.split(",")[0]))
    d_seed = [
        relative_diffusivity(d["exact_r"], d["exact_t"], win0, t_from=args.t_from).diffusivity
        for d in data
    ]
    d_rho, d_se = float(np.mean(d_seed)), float(np.std(d_seed, ddof=1) / np.sqrt(len(d_seed)))
    print(
        f"D_rho (relative walk, exact) = {d_rho:.4f} ± {d_se:.4f} d0²/T "
        f"= {6 * d_rho:.3f} ± {6 * d_se:.3f} d0²/h"
    )
    b = bridge
    cont_d = continuum.MaxwellParams(
        E=b["modulus"]["value"],
        C=b["relaxation_rate"]["value"],
        alpha=b["drag"]["value"],
        rho0=1.0,
        F_star=b["sigma_slope"]["value"],
        D_rho=d_rho,
    )
    drag_fn = drag_law_rate(cont, params, args.density)
    results = [{"D_rho": d_rho, "D_rho_se": d_se, "D_rho_per_seed": d_seed}]
    labels = ["exact"] + (["leap"] if "leap_r" in data[0] else [])
    fields = [f for f in args.fields.split(",") if f"exact_{FIELDS[f]}" in data[0]]
    for field, label in ((f, lb) for f in fields for lb in labels):
        for margin in (float(m) for m in args.margins.split(",")):
            res = analyse(
                args, data, params, margin, label, cont, draws, box, cont_d, drag_fn, field
            )
            results.append(res)
            print(
                f"\n{field}, {label}, margin {margin:g} (window {res['window_side']:g} d0), "
                f"{len(data)} seeds; rates in 1/h"
            )
            print(
                f"{'q':>6} {'lambda':>7} {'modes':>5} {'s particle':>16} {'s from power':>16}"
                f" {'cont s+(q)':>10} {'cont windowed':>16} {'rel diff':>8} {'P0->P1':>12}"
            )
            for r in res["rows"]:
                rel = (r["rate_per_hour"] - r["continuum_windowed_per_hour"]) / abs(
                    r["continuum_windowed_per_hour"]
                )
                print(
                    f"{r['q']:6.2f} {r['wavelength']:7.2f} {r['modes_per_seed']:5d} "
                    f"{r['rate_per_hour']:8.3f} ± {r['se_per_hour']:5.3f} "
                    f"{r['power_rate_per_hour']:8.3f} ± {r['power_se_per_hour']:5.3f} "
                    f"{r['continuum_per_hour']:10.3f} "
                    f"{r['continuum_windowed_per_hour']:8.3f} ± "
                    f"{r['continuum_windowed_se_per_hour']:5.3f} {rel:8.2f} "
                    f"{r['continuum_D_windowed_per_hour']:7.3f} "
                    f"{r['continuum_drag_law_windowed_per_hour']:8.3f} "
                    f"{r['power_first']:5.2f}->{r['power_last']:5.2f}"
                )
    # leap against exact, paired by seed (same prepared layer)
    if "leap" in labels:
        print(f"\nleap - exact (paired by seed), {fields[0]}, margin", args.margins.split(",")[0])
        margin = float(args.margins.split(",")[0])
        window = default_window(np.zeros((1, 2)), params, box, margin)
        lags = tuple(float(x) for x in args.lags.split(","))
        both = {}
        for label in ("exact", "leap"):
            amps = []
            for d in data:
                ns, q, a, _ = density_modes(d[f"{label}_{FIELDS[fields[0]]}"], window, args.n_max)
                amps.append(a)
            both[label] = np.stack(amps)
        t = data[0]["exact_t"]
        diff_rows = []
        full = [
            mode_growth(both[lb], t, ns, q=q, t_from=args.t_from, lags=lags).rate
            for lb in ("exact", "leap")
        ]
        n_s = len(data)
        jk = []
        for i in range(n_s):
            keep = np.arange(n_s) != i
            e, lp = (
                mode_growth(both[lb][keep], t, ns, q=q, t_from=args.t_from, lags=lags).rate
                for lb in ("exact", "leap")
            )
            jk.append(lp - e)
        jk = np.asarray(jk)
        se = np.sqrt((n_s - 1) / n_s * ((jk - jk.mean(axis=0)) ** 2).sum(axis=0))
        g = mode_growth(both["exact"], t, ns, q=q, t_from=args.t_from, lags=lags)
        for qk, e, lp, s in zip(g.q, full[0], full[1], se, strict=True):
            print(
                f"  q {qk:5.2f}: exact {6 * e:7.3f}  leap {6 * lp:7.3f}  diff {6 * (lp - e):7.3f} "
                f"± {6 * s:5.3f} /h  ({(lp - e) / s:+.1f} s.e.)"
            )
            diff_rows.append(
                {
                    "q": float(qk),
                    "exact_per_hour": 6 * float(e),
                    "leap_per_hour": 6 * float(lp),
                    "diff_per_hour": 6 * float(lp - e),
                    "diff_se_per_hour": 6 * float(s),
                }
            )
        ev = np.array([[d["exact_events"], d["leap_events"]] for d in data])  # (S, 2, 2)
        print(
            "  events (removals, insertions) exact",
            ev[:, 0].mean(0),
            "leap",
            ev[:, 1].mean(0),
            "per seed",
        )
        results.append(
            {
                "leap_minus_exact": diff_rows,
                "events_exact": ev[:, 0].mean(0).tolist(),
                "events_leap": ev[:, 1].mean(0).tolist(),
            }
        )
    walls = {
        k: float(np.median([float(d[k]) for d in data])) for k in data[0] if k.endswith("wall")
    }
    print("\nmedian wall per seed (s):", {k: round(v, 1) for k, v in walls.items()})
    meta = {k: v for k, v in vars(args).items() if k not in ("json", "figure")}
    meta.update(
        seeds_used=len(data),
        bridge_values={
            k: bridge[k]["value"] for k in ("modulus", "relaxation_rate", "drag", "sigma_slope")
        },
        median_wall_s=walls,
        device=str(jax.devices()[0]),
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "results": results}, f, indent=1)
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for res in results:
            if "rows" not in res or (res["mode"] == "leap" and res["field"] != "anchors"):
                continue  # leap is shown for the anchors only (its cells follow the same way)
            q = [r["q"] for r in res["rows"]]
            ax.errorbar(
                q,
                [r["rate_per_hour"] for r in res["rows"]],
                [r["se_per_hour"] for r in res["rows"]],
                marker="o",
                capsize=2,
                label=f"{res['field']}, {res['mode']}, W = {res['window_side']:g} d0",
            )
        qq = np.linspace(0.05, 4, 200)
        ax.plot(
            qq,
            6 * np.asarray(continuum.dispersion_relation(qq, cont)[0]),
            "k-",
            label="continuum s+(q), measured bridge",
        )
        res0 = next(res for res in results if "rows" in res)
        ax.plot(
            [r["q"] for r in res0["rows"]],
            [r["continuum_windowed_per_hour"] for r in res0["rows"]],
            "k--",
            label=f"continuum through the taper, W = {res0['window_side']:g} d0",
        )
        ax.plot(
            qq, 6 * drag_fn(qq), "k-.", lw=0.8, label="continuum with the measured drag law α̃(q)"
        )
        ax.axhline(0, color="0.7", lw=0.5)
        ax.set_xlabel("q (1/d0)")
        ax.set_ylabel("growth rate s (1/h)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=150)


if __name__ == "__main__":
    main()
