"""Cross-validation of the fit routes: the continuum route fitted to particle-model data.

Issue 15, point 3. The particle model (exact mode, the patch of ``PatchSetup``, the
converged step cap) generates the fit design's rates at 9 truth points θ = (F*, α, C)
that span a factor 4 in each parameter: the L9(3³) orthogonal array over the levels
{½, 1, 2} × the defaults (2 F0, 0.1, 1/6 per unit), so each level of each parameter
appears three times and every pair of levels once. Each point's data set is the design
of ``particle_fit_coverage.py``: control, F*/2, α/3 and C×3, each from its own
``--data-seeds`` simulations (independent experiments), each measured over 0–0.5 h and
0.5–2 h of one movie (the two windows share the simulations). Every row names its
aggregate (``width_um`` = 60, the shared default) and window, so the CSV row means the
same on either route.

Phases (each writes its JSON after every finished unit; a rerun continues):

* ``--phase data``: the particle data, with per-seed rates. This is the expensive part
  (about 2.5 s per simulation on one core).
* ``--phase k0``: the control's two rates at the defaults against the substrate
  stiffness k0 (5, 50, 500 F0/d0; the quasi-static drag F0ρ/(αd0) does not depend on
  it), beside the continuum's at the same aggregate: how much of the routes' difference
  the substrate spring in series makes.
* ``--phase bridge``: the bridge itself calibrated: the four factors (c_E, c_C, c_α,
  c_σ) of ``ContinuumSetup.bridge`` that bring the continuum's rates at the 9 truths
  closest to the particle data (Levenberg–Marquardt on χ² of all 72 rates in log c, from
  ``MEASURED_BRIDGE``). If no factors reach χ² near its 68 degrees of freedom, the
  routes differ by more than miscalibrated coefficients.
* ``--phase fit``: the continuum route (``fit(data, route="continuum")``) on every data
  set, with the assumed bridge and with the measured one of docs/bridge.md (its
  measured/assumed ratios as constant factors), then the calibrated bridge by
  leave-one-point-out (see ``calibrate``). Printed: recovered against true values with
  95 % intervals, coverage with Wilson intervals, χ² and the bias in log θ.

The calibrated bridge (``calibrate``). Under the one-to-one map between (F*, α, C) at
fixed k and (σ*, α̃, C̃) at fixed Ẽ, constant factors on the bridge are constant
factors on the fitted values (``ContinuumSetup.bridge``). So calibrating the bridge on
training points is estimating the offset b = mean(log θ_true − log θ̂) over them. For
each held-out point p the other n = 8 give b̂ and the sample covariance S of the
residuals r_j − b̂, and the 95 % prediction interval is
log θ̂_p + b̂ ± t(0.975, n − 1) ((1 + 1/n) S_ii)^(1/2): the textbook interval for a new
draw from the residuals' distribution, which holds at 95 % when the points are
exchangeable. S includes each training fit's own noise, so the held-out fit's
covariance is not added again.

Run:  python benchmarks/fit_route_crossval.py --phase data \
          --out docs/results/fit_route_crossval_data.json
      python benchmarks/fit_route_crossval.py --phase k0 \
          --out docs/results/fit_route_crossval_k0.json
      python benchmarks/fit_route_crossval.py --phase bridge --steps 20 \
          --data docs/results/fit_route_crossval_data.json \
          --out docs/results/fit_route_crossval_bridge.json
      python benchmarks/fit_route_crossval.py --phase fit \
          --data docs/results/fit_route_crossval_data.json \
          --out docs/results/fit_route_crossval.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402
from particle_fit_coverage import wilson  # noqa: E402  (this folder, as a script)

from jaxnodule.internal import PatchSetup, particle_rates, rate_data  # noqa: E402

DEFAULT = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
NAMES = ("F_star", "alpha", "C")
LEVELS = (0.5, 1.0, 2.0)
#: L9(3^3): columns 1-3 of Taguchi's L9 array, one row per truth point
L9 = (
    (0, 0, 0),
    (0, 1, 1),
    (0, 2, 2),
    (1, 0, 1),
    (1, 1, 2),
    (1, 2, 0),
    (2, 0, 2),
    (2, 1, 0),
    (2, 2, 1),
)
CONDITIONS = {
    "control": {},
    "F*/2": {"F_star_factor": 0.5},
    "alpha/3": {"alpha_factor": 1 / 3},
    "C x3": {"C_factor": 3.0},
}
WINDOWS = ((0.0, 0.5), (0.5, 2.0))
WIDTH_UM = 60.0


def truth(point: int) -> dict:
    """Truth θ of design point ``point`` (0-8)."""
    return {n: DEFAULT[n] * LEVELS[lv] for n, lv in zip(NAMES, L9[point], strict=True)}


def design_rows():
    """(names, overrides) of the 8 rates of one data set."""
    names, ovs = [], []
    for cname, ov in CONDITIONS.items():
        for w0, w1 in WINDOWS:
            names.append(f"{cname} [{w0:g}-{w1:g} h]")
            ovs.append({**ov, "width_um": WIDTH_UM, "t0_h": w0, "t1_h": w1})
    return names, ovs


def generate(args) -> None:
    setup = PatchSetup()
    out = {"points": []}
    if os.path.exists(args.out):
        with open(args.out) as fh:
            out = json.load(fh)
        print(f"continuing: {len(out['points'])} points already in {args.out}")
    out.update(
        design="L9 over {1/2, 1, 2} x (F*=2, alpha=0.1, C=1/6); conditions control, F*/2, "
        "alpha/3, C x3; windows 0-0.5 h and 0.5-2 h; exact mode, PatchSetup() defaults",
        data_seeds=args.data_seeds,
        data_seed=args.data_seed,
        setup=setup._asdict() | {"mechanisms": str(setup.mechanisms)},
    )
    names, ovs = design_rows()
    for p in range(len(out["points"]), len(L9)):
        th = truth(p)
        t0 = time.perf_counter()
        rates, errs, per_seed = [], [], []
        for c, cname in enumerate(CONDITIONS):
            rows = [i for i, n in enumerate(names) if n.startswith(cname + " [")]
            proto = rate_data(
                [names[i] for i in rows], [1.0] * 2, [1.0] * 2, [ovs[i] for i in rows]
            )
            first = args.data_seed + (p * len(CONDITIONS) + c) * args.data_seeds
            r, se, _, r_s, _ = particle_rates(
                th, proto, setup=setup, seeds=range(first, first + args.data_seeds), per_seed=True
            )
            rates += r.tolist()
            errs += se.tolist()
            per_seed += r_s.tolist()
        out["points"].append(
            {
                "point": p,
                "truth": th,
                "conditions": names,
                "overrides": ovs,
                "rates": rates,
                "errors": errs,
                "per_seed": per_seed,
                "wall_s": time.perf_counter() - t0,
            }
        )
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)
        print(
            f"point {p} {th}: "
            + " ".join(f"{r:.2f}±{e:.2f}" for r, e in zip(rates, errs, strict=True))
            + f"  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


def k0_phase(args) -> None:
    from jaxnodule.internal import Params, continuum_rates

    ovs = [{"width_um": WIDTH_UM, "t0_h": w0, "t1_h": w1} for w0, w1 in WINDOWS]
    proto = rate_data([f"control [{w0:g}-{w1:g} h]" for w0, w1 in WINDOWS], [1, 1], [1, 1], ovs)
    from jaxnodule.internal import PAPER_BAND_SETUP

    base = [float(r) for r in continuum_rates(DEFAULT, ovs, PAPER_BAND_SETUP)]
    out = {"continuum": base, "particle": {}}
    print(f"continuum (assumed bridge, 128 cells): {out['continuum']}")
    # the continuum aggregate's own choices: its edge (tanh half-width; the particle
    # patch's edge is one cell sharp) and its stress law
    out["continuum_variants"] = {}
    for label, kw in (
        ("edge 5 um, 256 cells", {"edge_um": 5.0, "n_cells": 256}),
        ("edge 2 um, 256 cells", {"edge_um": 2.0, "n_cells": 256}),
        ("edge 2 um, 512 cells", {"edge_um": 2.0, "n_cells": 512}),
        ("edge 2 um, 256 cells, linear law", {"edge_um": 2.0, "n_cells": 256, "rho_sat": None}),
        ("spring k0 = 5", {"k0": 5.0}),
        ("spring k0 = 5, edge 2 um, 256 cells", {"k0": 5.0, "edge_um": 2.0, "n_cells": 256}),
        (
            "spring k0 = 5, edge 2 um, 256 cells, linear law",
            {"k0": 5.0, "edge_um": 2.0, "n_cells": 256, "rho_sat": None},
        ),
        (
            "spring k0 = 500, edge 2 um, 256 cells, linear law",
            {"k0": 500.0, "edge_um": 2.0, "n_cells": 256, "rho_sat": None},
        ),
    ):
        r = [float(v) for v in continuum_rates(DEFAULT, ovs, PAPER_BAND_SETUP._replace(**kw))]
        out["continuum_variants"][label] = r
        print(f"continuum, {label}: {[round(v, 2) for v in r]}", flush=True)
    seeds = range(args.data_seed + 100_000, args.data_seed + 100_000 + args.data_seeds)
    for k0 in (5.0, 50.0, 500.0):
        t0 = time.perf_counter()
        r, se, _ = particle_rates(DEFAULT, proto, fixed=Params(k0=k0), seeds=seeds)
        out["particle"][str(k0)] = {"rates": r.tolist(), "errors": se.tolist()}
        print(
            f"k0 = {k0:g}: {r.round(2).tolist()} ± {se.round(2).tolist()}"
            f" ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)


def scaled_theta(th: dict, logc):
    """θ at which the plain bridge equals the bridge with factors e^logc at θ."""
    import jax.numpy as jnp

    c = jnp.exp(logc)
    return {
        "F_star": th["F_star"] * c[3],
        "alpha": th["alpha"] / c[2],
        "C": th["C"] * c[1] * c[3] / c[0],
        "k": 10.0 * c[0],
    }


#: continuum aggregates compared at the truths: the default one, a sharp edge (the
#: particle patch's edge is one cell), the paper's linear stress law, and the substrate
#: spring in series (``ContinuumSetup.k0`` = the particle model's 5 F0/d0)
VARIANTS = {
    "default": {},
    "edge 2 um, 256 cells": {"edge_um": 2.0, "n_cells": 256},
    "edge 2 um, 256 cells, linear law": {"edge_um": 2.0, "n_cells": 256, "rho_sat": None},
    "spring k0 = 5": {"k0": 5.0},
    "spring k0 = 5, edge 2 um, 256 cells, linear law": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
    },
    # the same, measured as the particle route measures (sqrt(12 Var x), not the
    # kymograph's threshold width): one observable on both routes
    "spring k0 = 5, edge 2 um, 256 cells, linear law, variance width": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
        "observable": "variance",
    },
    # Ẽ and α̃ proportional to the local density (ContinuumSetup.coefficients): the
    # band's empty surroundings carry neither stiffness nor drag, as on the particle
    # model's cell-free substrate
    "density coefficients, spring k0 = 5, edge 2 um, 256 cells, linear law": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
        "coefficients": "density",
    },
    "density coefficients, spring k0 = 5, edge 2 um, 256 cells, linear law, variance width": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "rho_sat": None,
        "coefficients": "density",
        "observable": "variance",
    },
    "density coefficients, spring k0 = 5, edge 2 um, 256 cells, variance width": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "coefficients": "density",
        "observable": "variance",
    },
    # the same with constant steps of 0.01 units: with the spring the stiffest rate is
    # the anchors' k0ρ0/α̃ + C̃, not the stress diffusion's 4Ẽ/(α̃dx²) that dt="auto"
    # bounds. At the 9 truths its 72 rates are "auto"'s to 1e-6 (χ² 22,956.05 both),
    # at 8 ms per condition; 0.02 blows up at point 6's C×3, the edges' advection
    # (docs/fitting.md)
    "density coefficients, spring k0 = 5, edge 2 um, 256 cells, variance width, dt 0.01": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 256,
        "coefficients": "density",
        "observable": "variance",
        "dt": 0.01,
    },
    "density coefficients, spring k0 = 5, edge 2 um, 128 cells, variance width": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 128,
        "coefficients": "density",
        "observable": "variance",
    },
    "density coefficients, spring k0 = 5, edge 2 um, 128 cells, linear law, variance width": {
        "k0": 5.0,
        "edge_um": 2.0,
        "n_cells": 128,
        "rho_sat": None,
        "coefficients": "density",
        "observable": "variance",
    },
}


def bridge_phase(args) -> None:
    import jax.numpy as jnp

    from jaxnodule.internal import MEASURED_BRIDGE, PAPER_BAND_SETUP, FitError, continuum_rates

    with open(args.data) as fh:
        data = json.load(fh)
    setup = PAPER_BAND_SETUP._replace(**{"n_cells": args.n_cells, **VARIANTS[args.variant]})
    pts = data["points"]
    y = np.concatenate([p["rates"] for p in pts])
    e = np.concatenate([p["errors"] for p in pts])

    def rates(logc):
        return jnp.concatenate(
            [continuum_rates(scaled_theta(p["truth"], logc), p["overrides"], setup) for p in pts]
        )

    def f(logc):
        return np.asarray(rates(jnp.asarray(logc)))

    def jac(logc, h=1e-3):
        # central differences: the continuum route's adjoint is reverse mode only, and a
        # Jacobian of 72 rates in 4 factors costs 8 evaluations this way (the rates'
        # step-count jitter, ~3e-8 relative, is far below h^2)
        cols = []
        for i in range(logc.size):
            d = np.zeros_like(logc)
            d[i] = h
            cols.append((f(logc + d) - f(logc - d)) / (2 * h))
        return np.stack(cols, axis=1)

    # first, no fitting: the rates at the truths with the measured bridge, for the
    # default continuum aggregate and for one with a sharp edge (the particle patch's
    # edge is one cell) and the paper's linear stress law
    variants = {}
    chosen = VARIANTS if args.truth_variants is None else args.truth_variants.split(";")
    for label in chosen:
        kw = VARIANTS[label]
        su = PAPER_BAND_SETUP._replace(bridge=tuple(MEASURED_BRIDGE), **kw)
        per_point, failed = [], []
        for p in pts:
            try:
                per_point.append(np.asarray(continuum_rates(p["truth"], p["overrides"], su)))
            except FitError as err:
                # the continuum band collapses (no volume exclusion) where the particle
                # aggregate packs and stalls: such a point is reported, not fitted
                failed.append({"point": p["point"], "error": str(err)[:200]})
                per_point.append(np.full(len(p["rates"]), np.nan))
        m = np.concatenate(per_point)
        ok = np.isfinite(m)
        ratio = m / y
        moving = (np.abs(y) > 1.0) & ok  # a stalled rate (point 6, alpha/3 late) has no ratio
        variants[label] = {
            "chi2": float(np.sum(((m[ok] - y[ok]) / e[ok]) ** 2)),
            "n_rates": int(ok.sum()),
            "failed_points": failed,
            "ratio_onset": np.percentile(ratio[0::2][ok[0::2]], [0, 50, 100]).tolist(),
            "ratio_late": np.percentile(ratio[1::2][moving[1::2]], [0, 50, 100]).tolist(),
            "rates": m.tolist(),
        }
        print(f"at the truths, {label}: {variants[label]}", flush=True)
    if args.steps == 0:  # the evaluation at the truths only
        with open(args.out, "w") as fh:
            json.dump(
                {"variants_at_truth": variants, "data": y.tolist(), "errors": e.tolist()},
                fh,
                indent=1,
            )
        return
    logc = np.log(np.asarray(MEASURED_BRIDGE))
    history = []
    lam = 1e-3
    r = (np.asarray(f(logc)) - y) / e
    chi2 = float(r @ r)
    for it in range(args.steps):
        t0 = time.perf_counter()
        J = jac(logc) / e[:, None]
        A = J.T @ J
        g = J.T @ r
        while True:
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A)), g)
            step = step * min(1.0, 1.0 / np.max(np.abs(step)))  # at most a factor e
            r_new = (np.asarray(f(logc + step)) - y) / e
            if float(r_new @ r_new) < chi2:
                logc, r, chi2 = logc + step, r_new, float(r_new @ r_new)
                lam = max(lam / 3, 1e-6)
                break
            lam *= 4
            if lam > 1e6:
                break
        history.append({"iteration": it, "chi2": chi2, "factors": np.exp(logc).tolist()})
        with open(args.out, "w") as fh:  # a long calibration keeps its finished iterations
            json.dump({"variants_at_truth": variants, "history": history}, fh, indent=1)
        print(
            f"iteration {it}: chi2 {chi2:.1f}, factors (E, C, alpha, sigma) "
            f"{np.exp(logc).round(3).tolist()} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        if lam > 1e6 or np.max(np.abs(step)) < 1e-4:
            break
    pred = np.asarray(f(logc))
    out = {
        "variants_at_truth": variants,
        "variant": args.variant,
        "setup": setup._asdict(),
        "n_cells": args.n_cells,
        "start": list(MEASURED_BRIDGE),
        "factors": np.exp(logc).tolist(),
        "chi2": chi2,
        "n_rates": int(y.size),
        "dof": int(y.size) - 4,
        "history": history,
        "predictions": pred.tolist(),
        "data": y.tolist(),
        "errors": e.tolist(),
        "chi2_at_measured": float(
            np.sum(((np.asarray(f(np.log(np.asarray(MEASURED_BRIDGE)))) - y) / e) ** 2)
        ),
        "chi2_at_assumed": float(np.sum(((np.asarray(f(np.zeros(4))) - y) / e) ** 2)),
    }
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    ratio = pred / y
    print(
        f"best factors {out['factors']}: chi2 {chi2:.1f} for {out['dof']} dof "
        f"(measured bridge {out['chi2_at_measured']:.1f}, assumed {out['chi2_at_assumed']:.1f});"
        f" continuum/particle rate ratio median {np.median(ratio):.2f}, "
        f"range {ratio.min():.2f}-{ratio.max():.2f}"
    )


def fit_phase(args) -> None:
    from jaxnodule.internal import MEASURED_BRIDGE, PAPER_BAND_SETUP, fit

    with open(args.data) as fh:
        data = json.load(fh)
    out = {"fits": {}}
    if os.path.exists(args.out):
        with open(args.out) as fh:
            out = json.load(fh)
    known = {"assumed": (1.0, 1.0, 1.0, 1.0), "measured": tuple(MEASURED_BRIDGE)}
    bridges = {b: known[b] for b in args.bridges.split(",")}
    out["bridges"] = bridges
    out["init"] = DEFAULT
    out["variant"] = args.variant
    out["n_cells"] = args.n_cells
    out["steps"] = args.steps
    points = [int(p) for p in args.points.split(",")] if args.points else None
    for bname, factors in bridges.items():
        if args.variant == "default":
            setup = PAPER_BAND_SETUP._replace(n_cells=args.n_cells, bridge=factors)
        else:
            setup = PAPER_BAND_SETUP._replace(**{**VARIANTS[args.variant], "bridge": factors})
        for pt in data["points"]:
            if points is not None and pt["point"] not in points:
                continue
            key = f"{bname}/{pt['point']}"
            if key in out["fits"]:
                continue
            d = rate_data(pt["conditions"], pt["rates"], pt["errors"], pt["overrides"])
            t0 = time.perf_counter()
            res = fit(d, init=DEFAULT, setup=setup, progress=False, steps=args.steps)
            out["fits"][key] = {
                "point": pt["point"],
                "truth": pt["truth"],
                "values": {n: float(res.values[n]) for n in NAMES},
                "stderr_log": {n: float(res.stderr_log[n]) for n in NAMES},
                "ci95": {n: [float(v) for v in res.ci95[n]] for n in NAMES},
                "chi2": float(res.chi2),
                "dof": int(res.dof),
                "converged": bool(res.converged),
                "message": str(res.message),
                "predictions": [float(v) for v in res.predictions],
                "data": pt["rates"],
                "errors": pt["errors"],
                "wall_s": time.perf_counter() - t0,
            }
            with open(args.out, "w") as fh:
                json.dump(out, fh, indent=1)
            f = out["fits"][key]
            print(
                f"{key}: "
                + "  ".join(f"{n} {f['values'][n]:.3g} (true {f['truth'][n]:.3g})" for n in NAMES)
                + f"  chi2 {f['chi2']:.1f}/{f['dof']}  ({f['wall_s']:.0f} s)",
                flush=True,
            )
    if points is not None:
        return  # the calibration needs every point
    last = list(bridges)[-1]
    out["calibrated_from"] = last
    out["calibrated"] = calibrate([out["fits"][f"{last}/{p['point']}"] for p in data["points"]])
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(summary(out, [p["point"] for p in data["points"]]))


def calibrate(fits: list[dict]) -> dict:
    """Leave-one-point-out calibration of the fitted log θ (see the module docstring;
    ``jaxnodule.leave_one_out_calibration``)."""
    from jaxnodule import leave_one_out_calibration

    truth_v = np.array([[f["truth"][n] for n in NAMES] for f in fits])
    fitted_v = np.array([[f["values"][n] for n in NAMES] for f in fits])
    cal = leave_one_out_calibration(truth_v, fitted_v)
    truth, fitted = np.log(truth_v), np.log(fitted_v)
    r = truth - fitted
    n_pts = len(fits)
    rows = [
        {
            "point": fits[p]["point"],
            "offset": ((r.sum(axis=0) - r[p]) / (n_pts - 1)).tolist(),
            "estimate": cal.estimate[p].tolist(),
            "ci95": np.stack([cal.lower[p], cal.upper[p]], axis=1).tolist(),
            "covers": [bool(c) for c in cal.covers[p]],
        }
        for p in range(n_pts)
    ]
    b_all = r.mean(axis=0)
    # the factors on (C̃, α̃, σ*) that make the fit return the calibrated values directly
    factors = {
        "sigma": math.exp(-b_all[0]),
        "alpha": math.exp(b_all[1]),
        "C": math.exp(b_all[0] - b_all[2]),
    }
    slope = []
    for i in range(3):
        x, y = truth[:, i], fitted[:, i]
        A = np.stack([x - x.mean(), np.ones_like(x)], axis=1)
        coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
        sig2 = float(res[0]) / (n_pts - 2) if res.size else 0.0
        slope.append([float(coef[0]), math.sqrt(sig2 / np.sum((x - x.mean()) ** 2))])
    return {
        "rows": rows,
        "offset_all": b_all.tolist(),
        "offset_sd": r.std(axis=0, ddof=1).tolist(),
        "factors_relative_to_measured": factors,
        "slope_fitted_on_true": slope,
    }


def summary(out: dict, points: list[int]) -> str:
    lines = []
    for bname in out["bridges"]:
        fits = [out["fits"][f"{bname}/{p}"] for p in points]
        lines.append(f"\n{bname} bridge (no calibration):")
        lines.append("point | " + " | ".join(f"{n} true, fitted [95 %]" for n in NAMES) + " | chi2")
        cov = np.zeros(3, int)
        for f in fits:
            cells = []
            for i, n in enumerate(NAMES):
                lo, hi = f["ci95"][n]
                ok = lo <= f["truth"][n] <= hi
                cov[i] += ok
                cells.append(f"{f['truth'][n]:.3g}, {f['values'][n]:.3g} [{lo:.3g}, {hi:.3g}]")
            lines.append(f"{f['point']} | " + " | ".join(cells) + f" | {f['chi2']:.1f}/{f['dof']}")
        n = len(fits)
        lines.append(
            "coverage: "
            + ", ".join(
                f"{nm} {k}/{n} [{wilson(k, n)[0]:.2f}, {wilson(k, n)[1]:.2f}]"
                for nm, k in zip(NAMES, cov, strict=True)
            )
        )
        bias = np.log([[f["values"][m] / f["truth"][m] for m in NAMES] for f in fits])
        lines.append(
            "mean log(fitted/true) ± s.e.: "
            + ", ".join(
                f"{nm} {bias[:, i].mean():+.3f} ± {bias[:, i].std(ddof=1) / math.sqrt(n):.3f}"
                for i, nm in enumerate(NAMES)
            )
        )
    cal = out["calibrated"]
    lines.append(
        f"\ncalibrated bridge, leave one point out ({out['calibrated_from']} bridge + offsets):"
    )
    cov = np.zeros(3, int)
    for row in cal["rows"]:
        cov += np.asarray(row["covers"], int)
        lines.append(
            f"{row['point']} | "
            + " | ".join(
                f"{row['estimate'][i]:.3g} [{row['ci95'][i][0]:.3g}, {row['ci95'][i][1]:.3g}]"
                for i in range(3)
            )
        )
    n = len(cal["rows"])
    lines.append(
        "coverage: "
        + ", ".join(
            f"{nm} {k}/{n} [{wilson(k, n)[0]:.2f}, {wilson(k, n)[1]:.2f}]"
            for nm, k in zip(NAMES, cov, strict=True)
        )
        + f"; all {int(cov.sum())}/{3 * n}"
    )
    lines.append(
        "offsets log(true/fitted) over all points: "
        + ", ".join(
            f"{nm} {b:+.3f} (sd {s:.3f})"
            for nm, b, s in zip(NAMES, cal["offset_all"], cal["offset_sd"], strict=True)
        )
    )
    lines.append(
        "slope of log fitted on log true: "
        + ", ".join(
            f"{nm} {a:.2f} ± {e:.2f}"
            for nm, (a, e) in zip(NAMES, cal["slope_fitted_on_true"], strict=True)
        )
    )
    lines.append(
        f"calibrated factors relative to the measured bridge: {cal['factors_relative_to_measured']}"
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--phase", choices=("data", "k0", "bridge", "fit"), required=True)
    ap.add_argument("--data-seeds", type=int, default=16)
    ap.add_argument("--data-seed", type=int, default=800_000)
    ap.add_argument("--data", default=None, help="the data JSON (phase fit)")
    ap.add_argument("--bridges", default="measured", help="assumed,measured or one of them")
    ap.add_argument("--n-cells", type=int, default=64, help="ContinuumSetup.n_cells")
    ap.add_argument("--steps", type=int, default=40, help="L-BFGS step limit per fit")
    ap.add_argument("--points", default=None, help="phase fit: only these points (e.g. 0,1)")
    ap.add_argument(
        "--variant",
        default="default",
        choices=sorted(VARIANTS),
        help="phase bridge: the continuum aggregate whose factors are calibrated; phase fit: "
        "the aggregate fitted (its n_cells wins over --n-cells)",
    )
    ap.add_argument(
        "--truth-variants",
        default=None,
        help="phase bridge: the aggregates evaluated at the truths, ';'-separated (default "
        "all); --steps 0 evaluates without calibrating",
    )
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    if args.phase == "data":
        generate(args)
    elif args.phase == "k0":
        k0_phase(args)
    elif args.phase == "bridge":
        bridge_phase(args)
    else:
        fit_phase(args)


if __name__ == "__main__":
    main()
