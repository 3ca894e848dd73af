"""Is the particle patch's fast onset a 2D effect? A square patch against a long band.

The continuum route models a 1D band (uniform along y) and the particle route a square
patch. At the defaults, with the substrate spring, a sharp edge and the linear law, the
continuum's late rate (0.5–2 h) is within 10 % of the particle patch's, but its onset
(0–0.5 h) is half (docs/fitting.md, "Cross-validation of the routes"). One candidate is
geometry: a square contracts along x and y at once, and its corners and its short sides
pull too. This benchmark measures the particle model on both shapes, cut from one random
sequential packing per seed so that only the shape differs:

* a packing of 900 cells in a 30 x 30 d0 square (density 1/d0², RSA with d_min 0.8,
  :func:`jaxnodule.internal.random_packing`);
* **square**: the 36 cells nearest the centre in the max-norm (a 6 x 6 d0 = 60 µm
  square, the particle route's default patch);
* **band**: the 180 cells nearest the line x = 15 (a 6 x 30 d0 band), its width along x
  measured on the cells of its middle third (|y − 15| < 5 at t = 0), away from the ends.

Fixed cell counts keep every seed on one compiled loop per shape.

Both run in exact mode with the particle route's patch settings (``PatchSetup().config()``:
no fixed band, 8 soft-core pair slots, step cap 0.025), centred in a box with 3 d0 of free
substrate around, and the width sqrt(12 Var x) gives the least-squares rates over
0–0.5 h and 0.5–2 h, as :func:`jaxnodule.internal.patch_rate` does. Seeds are paired
(the same packing for both shapes) and their differences are reported with their own
standard errors.

``--continuum`` adds the continuum route's band at the same defaults (the four aggregates
of the cross-validation; ``jaxnodule.internal.simulate_condition``), measured both ways:
with the route's own soft-threshold width of ρ(x) (``continuum_rate``) and with the
particle route's sqrt(12 Var x), here of the density above twice its background, both by
least squares over frames every 10 min; and its mean tension σ/ρ over the cells above
half the band density. With ``--json`` of an existing file and ``--continuum`` alone
(``--seeds 0``), the particle rows are kept and the continuum part is added.

Run:  python benchmarks/particle_band.py [--seeds 16] [--continuum] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PatchSetup,
    random_packing,
    state_from_positions,
    window_weights,
)

D0_UM = 10.0
WINDOWS = ((0.0, 0.5), (0.5, 2.0))


def shapes(seed: int):
    """(square positions, band positions, band middle-third mask), d0, from one packing."""
    r = random_packing(900, 30.0, 0.8, seed)
    sq = r[np.argsort(np.max(np.abs(r - 15.0), axis=1), kind="stable")[:36]]
    band = r[np.argsort(np.abs(r[:, 0] - 15.0), kind="stable")[:180]]
    return sq, band, np.abs(band[:, 1] - 15.0) < 5.0


def run(r, seed, box, hours=2.0):
    """Exact-mode frames of a shape at positions r: (t (F,), positions (F, N, 2), events).

    ``box`` is the shape's nominal size + 6 d0 (static: one compile per shape)."""
    lo, hi = r.min(0), r.max(0)
    shifted = r - 0.5 * (lo + hi) + 0.5 * box  # centred, ~3 d0 of free substrate around
    state = state_from_positions(shifted, np.zeros(len(r), bool), seed)
    cfg = PatchSetup().config()._replace(box=box)
    tr = jn.simulate(jn.Params(), state, t_end_h=hours, config=cfg)
    c = tr.final.counters
    f = tr.frames
    act = np.asarray(f.active)
    tension = np.sum(np.asarray(f.tension) * act, axis=1) / np.maximum(act.sum(axis=1), 1)
    return f.t, np.asarray(f.r), int(c.removals + c.insertions), tension


def rates(t, frames_r, sel):
    """Rates −dw/dt (µm/h) over WINDOWS of the width sqrt(12 Var x) of the cells ``sel``."""
    x = frames_r[:, sel, 0]
    w = np.sqrt(12.0 * x.var(axis=1)) * D0_UM
    return [float(np.asarray(window_weights(jnp.asarray(t), win)) @ w) for win in WINDOWS]


#: the continuum aggregates of docs/fitting.md's cross-validation (ContinuumSetup fields)
AGGREGATES = {
    "default": {},
    "edge 2 um, 256 cells": {"edge_um": 2.0, "n_cells": 256},
    "spring k0 = 5, edge 2 um, 256 cells, linear law": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
    },
    "spring k0 = 500, edge 2 um, 256 cells, linear law": {
        "k0": 500.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
    },
}


def continuum_rows():
    """The continuum band at the defaults, measured both ways, and its tension σ/ρ."""
    from jaxnodule.internal import PAPER_BAND_SETUP, continuum_rate, simulate_condition

    times = np.arange(0, 121, 10) / 60.0
    t_units = jnp.asarray(times * jn.PER_HOUR)
    out = {}
    for name, kw in AGGREGATES.items():
        setup = PAPER_BAND_SETUP._replace(**kw)
        sol = simulate_condition(None, None, setup, times_h=times)
        rho, sig, x = np.asarray(sol.rho), np.asarray(sol.sigma), np.asarray(sol.x)
        wgt = np.maximum(rho - 2.0 * setup.rho_background * setup.rho_band, 0.0)
        xm = (wgt * x).sum(1) / wgt.sum(1)
        w = np.sqrt(12.0 * (wgt * (x - xm[:, None]) ** 2).sum(1) / wgt.sum(1)) * D0_UM
        var_rates = [float(np.asarray(window_weights(t_units, win)) @ w) for win in WINDOWS]
        thr = [float(continuum_rate(None, {"t0_h": a, "t1_h": b}, setup)) for a, b in WINDOWS]
        inside = rho > 0.5 * setup.rho_band
        ten = [float((sig[i] / rho[i])[inside[i]].mean()) for i in range(len(times))]
        out[name] = dict(threshold_rates=thr, variance_rates=var_rates, tension=ten)
        print(
            f"  {name:50s} threshold {np.round(thr, 2).tolist()}  sqrt(12 Var x) "
            f"{np.round(var_rates, 2).tolist()}  sigma/rho at 10, 20, 30 min "
            f"{np.round(ten[1:4], 3).tolist()}",
            flush=True,
        )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--seed0", type=int, default=910000)
    ap.add_argument("--continuum", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.seeds == 0:
        if not (args.continuum and args.json):
            raise SystemExit("--seeds 0 adds --continuum to the existing --json file")
        with open(args.json) as f:
            out = json.load(f)
        print("continuum band at the defaults, rates µm/h over", WINDOWS)
        out["continuum"] = continuum_rows()
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"wrote {args.json}")
        return
    rows = []
    t0 = time.perf_counter()
    for k in range(args.seeds):
        seed = args.seed0 + k
        sq, band, mid = shapes(seed)
        t, fr, e_sq, ten_sq = run(sq, seed, 12.0)
        r_sq = rates(t, fr, np.ones(len(sq), bool))
        t, fr, e_band, ten_band = run(band, seed, 36.0)
        r_band, r_all = rates(t, fr, mid), rates(t, fr, np.ones(len(band), bool))
        rows.append(
            dict(
                seed=seed,
                n_square=len(sq),
                n_band=len(band),
                square=r_sq,
                band_middle=r_band,
                band_all=r_all,
                events_square=e_sq,
                events_band=e_band,
                t=np.asarray(t).tolist(),
                tension_square=ten_sq.tolist(),
                tension_band=ten_band.tolist(),
            )
        )
        print(
            f"seed {seed}: square {np.round(r_sq, 2).tolist()} ({len(sq)} cells), band middle "
            f"{np.round(r_band, 2).tolist()}, band all {np.round(r_all, 2).tolist()} "
            f"({len(band)} cells)  [{time.perf_counter() - t0:.0f} s]",
            flush=True,
        )
    out = dict(seeds=args.seeds, seed0=args.seed0, windows=WINDOWS, rows=rows)
    m = len(rows)
    summary = {}
    for key in ("square", "band_middle", "band_all"):
        a = np.array([r[key] for r in rows])
        summary[key] = dict(mean=a.mean(0).tolist(), se=(a.std(0, ddof=1) / np.sqrt(m)).tolist())
    d = np.array([r["band_middle"] for r in rows]) / np.array([r["square"] for r in rows])
    summary["band_middle / square"] = dict(
        mean=d.mean(0).tolist(), se=(d.std(0, ddof=1) / np.sqrt(m)).tolist()
    )
    # the mean tension of the active links against the single-chain law of a link at
    # fixed length, F*(1 - exp(-lambda t)) with lambda = C k / F* (eq. link_adjust;
    # the continuum's Maxwell law sigma*(1 - exp(-C~ t)) in link units)
    p = jn.Params()
    t = np.asarray(rows[0]["t"])
    law = float(p.F_star) * (1 - np.exp(-float(p.C) * float(p.k) / float(p.F_star) * t))
    for key in ("tension_square", "tension_band"):
        a = np.array([r[key] for r in rows])
        summary[key] = dict(mean=a.mean(0).tolist(), se=(a.std(0, ddof=1) / np.sqrt(m)).tolist())
    summary["single_chain_law"] = law.tolist()
    out["summary"] = summary
    if args.continuum:
        print("continuum band at the defaults, rates µm/h over", WINDOWS)
        out["continuum"] = continuum_rows()
    print("mean tension of the active links (F0) against F*(1 - exp(-C k t / F*)):")
    print(f"  {'t (min)':>8s} {'square':>14s} {'band':>14s} {'law':>7s}")
    for i in range(len(t)):
        sq_, bd_ = summary["tension_square"], summary["tension_band"]
        print(
            f"  {10 * t[i]:8.0f} {sq_['mean'][i]:7.3f} ± {sq_['se'][i]:.3f} "
            f"{bd_['mean'][i]:7.3f} ± {bd_['se'][i]:.3f} {law[i]:7.3f}"
        )
    print(f"\n{m} paired seeds; rates µm/h (± s.e.), windows {WINDOWS}")
    for key, s in summary.items():
        if key.startswith("tension") or key == "single_chain_law":
            continue
        cells = ", ".join(
            f"{mu:.3f} ± {se:.3f}" if "/" in key else f"{mu:.2f} ± {se:.2f}"
            for mu, se in zip(s["mean"], s["se"], strict=True)
        )
        print(f"  {key:22s} {cells}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
