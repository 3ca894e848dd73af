"""The integrated stress of a contracting band: particle model against the continuum.

Why the continuum band with constant coefficients contracts at half the particle
model's rate although it carries twice the stress (docs/fitting.md, "Cross-validation
of the routes"). Both models obey, in their quasi-static limit, the overdamped virial
identity d Var(x)/dt = −(2 / (α̃ M/ρ0)) ∫σ_xx dx: the variance width of a free aggregate
is set by its integrated stress divided by the drag per cell. So the two are compared
on ∫σ_xx dx per unit length of band, in F0 d0:

* **particle**: the 6 x 30 d0 band of ``particle_band.py`` (the 180 cells nearest a line
  in a 900-cell RSA packing, exact mode, the patch settings), its link virial
  Σ F ℓ_x²/ℓ over the links whose two cells lie in the middle third (|y − 15| < 5 at
  t = 0), divided by that third's length (10 d0). Soft-core and bending terms are left
  out (the band is under tension; they are small there);
* **continuum**: ∫σ dx of the route's band (spring k0 = 5, edge 2 µm, 256 cells) with
  constant (``coefficients="uniform"``) and density-scaled (``"density"``) Ẽ and α̃,
  and the part of it outside the band (ρ < ρ_band/2).

With constant Ẽ, ∫Ẽ ∂v/∂x dx vanishes and d/dt ∫σ dx = −C̃(∫σ dx − F* M): the total
stress goes to F*M whatever the band does, and the background carries a share of it.
With Ẽ ∝ ρ, contraction unloads the band as the particle model's shortening links do.

Run:  python benchmarks/band_stress.py [--seeds 4] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAPER_BAND_SETUP,
    PatchSetup,
    simulate_condition,
    state_from_positions,
)

TIMES_MIN = np.arange(0, 121, 10)


def particle_band(seed: int):
    """(t (F,) minutes, ∫σ_xx dx (F,), width sqrt(12 Var x) (F,) d0) of one band."""
    from particle_band import shapes

    _, band, mid = shapes(seed)
    box = 36.0
    lo, hi = band.min(0), band.max(0)
    r0 = band - 0.5 * (lo + hi) + 0.5 * box
    state = state_from_positions(r0, np.zeros(len(band), bool), seed)
    cfg = PatchSetup().config()._replace(box=box)
    f = jn.simulate(jn.Params(), state, t_end_h=2.0, config=cfg).frames
    r, li, lj = np.asarray(f.r), np.asarray(f.link_i), np.asarray(f.link_j)
    act, ten = np.asarray(f.active), np.asarray(f.tension)
    stress, width = [], []
    for i in range(len(f.t)):
        a = act[i] & mid[li[i]] & mid[lj[i]]
        d = r[i, lj[i]] - r[i, li[i]]
        ell = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        stress.append(float(np.sum(np.where(a, ten[i] * d[:, 0] ** 2 / ell, 0.0)) / 10.0))
        width.append(float(np.sqrt(12.0 * r[i, mid, 0].var())))
    return np.asarray(f.t) / jn.PER_HOUR * 60.0, np.asarray(stress), np.asarray(width)


def continuum_band(coefficients: str, rho_sat):
    setup = PAPER_BAND_SETUP._replace(
        k0=5.0, edge_um=2.0, n_cells=256, rho_sat=rho_sat, coefficients=coefficients
    )
    sol = simulate_condition(None, None, setup, times_h=TIMES_MIN / 60.0)
    rho, sig, x = np.asarray(sol.rho), np.asarray(sol.sigma), np.asarray(sol.x)
    dx = float(x[1] - x[0])
    outside = rho < 0.5 * setup.rho_band
    return {
        "stress": (sig.sum(1) * dx).tolist(),
        "background_stress": [float(sig[i][outside[i]].sum() * dx) for i in range(len(sig))],
        "max_density": rho.max(1).tolist(),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--seed0", type=int, default=910000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    for k in range(args.seeds):
        t, s, w = particle_band(args.seed0 + k)
        rows.append((s, w))
        print(f"seed {args.seed0 + k} [{time.perf_counter() - t0:.0f} s]", flush=True)
    S = np.array([r[0] for r in rows])
    W = np.array([r[1] for r in rows])
    m = len(rows)
    out = {
        "seeds": args.seeds,
        "seed0": args.seed0,
        "t_min": t.tolist(),
        "particle_stress_mean": S.mean(0).tolist(),
        "particle_stress_se": (S.std(0, ddof=1) / np.sqrt(m)).tolist(),
        "particle_width_mean": W.mean(0).tolist(),
        "continuum": {},
    }
    for coef in ("uniform", "density"):
        for law, rs in (("linear", None), ("saturating", 1.0)):
            out["continuum"][f"{coef}, {law}"] = continuum_band(coef, rs)
    print(f"\n∫σ_xx dx per unit length (F0 d0); particle: {m} seeds, middle third of the band")
    head = "  t (min)  particle        " + "  ".join(f"{k:>20s}" for k in out["continuum"])
    print(head)
    for i, tm in enumerate(TIMES_MIN):
        cells = "  ".join(
            f"{v['stress'][i]:8.2f} (bg {v['background_stress'][i]:5.2f})"
            for v in out["continuum"].values()
        )
        print(
            f"  {tm:7.0f}  {S[:, i].mean():6.2f} ± {S[:, i].std(ddof=1) / np.sqrt(m):4.2f}  {cells}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
