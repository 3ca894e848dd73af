"""Coverage of the particle-route fit's 95 % intervals over independent synthetic data sets.

Each data set k is the recovery design of ``particle_fit_recovery.py`` drawn afresh: the
four conditions (control, F*/2, α/3, C×3) at θ = (2, 0.1, 1/6), each measured over the
windows 0–0.5 h and 0.5–2 h, as a user would have them: each condition from its own
``--data-seeds`` simulations (independent experiments; its two windows share them, as two
windows of one movie do), the rate the seed mean and its error the standard error of that
mean (floored at ``--error-floor`` × rate, default 0: the error is the data's real one).
The fit (Levenberg–Marquardt, ``--seeds`` seeds per condition, seeds disjoint from every
data set and from the other fits) starts a factor ``--far`` from the truth in every
parameter. Per data set and parameter it records whether each 95 % interval covers the
truth:

* sandwich (the reported ``ci95``): exp(log θ̂ ± 1.96 s.e.), the weighted least
  squares' covariance with the model rates' shared-seed Monte-Carlo covariance;
* Fisher (``ci95_fisher``): the same with independent errors σ² + s²;
* seed bootstrap, the fit's Jacobian (the default of ``fit_particle``);
* seed bootstrap, resampled Jacobian (``resample_jacobian=True``, the fit's 8 seeds).

The fit ends as ``fit_particle`` does (``finish_fit``): a joint ensemble of
``--jacobian-seeds`` seeds at the best LM point (the fit's own seeds and further ones from
``--jacobian-seed``, disjoint from every fit's and data set's; default 4 × 8 = 32) gives
the Jacobian and the model's covariance, then one Gauss–Newton step, kept if it lowers χ²
on the fit's seeds (``--no-polish``: none). ``--reevaluate`` runs only that last stage
on the fits saved by an earlier run (one with ``--jacobian-seeds 8 --no-polish``, the fit
of 2026-12-24), so its rows equal what a fresh run gives (the LM iterations are
deterministic, and reproduced to the printed digits when rerun).

Printed: coverage with Wilson 95 % intervals, the mean of log(θ̂/θ) with its standard
error (the systematic bias), χ² against its 5 degrees of freedom. The JSON is written after
every data set and a rerun continues where it stopped.

Run:  python benchmarks/particle_fit_coverage.py --sets 20 \
          --out docs/results/particle_fit_coverage.json
      (in two processes: --sets 10 --first-set 0 --out A.json and --sets 10 --first-set 10
      --out B.json, then --merge A.json B.json)
      python benchmarks/particle_fit_coverage.py --leap-tau 0 --dt-cap none \
          --reevaluate OLD_A.json OLD_B.json --out NEW.json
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

from jaxnodule.internal import (  # noqa: E402
    Params,
    PatchSetup,
    finish_fit,
    fit_particle,
    particle_rates,
    percentile_interval,
    rate_data,
    seed_bootstrap,
)

TRUE = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
CONDITIONS = {
    "control": {},
    "F*/2": {"F_star_factor": 0.5},
    "alpha/3": {"alpha_factor": 1 / 3},
    "C x3": {"C_factor": 3.0},
}
WINDOWS = [(0.0, 0.5), (0.5, 2.0)]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def synthetic(k: int, args, setup: PatchSetup):
    """Data set k: each condition from its own seeds."""
    names, overrides, y, err = [], [], [], []
    for c, (cname, ov) in enumerate(CONDITIONS.items()):
        ovs = [{**ov, "t0_h": w0, "t1_h": w1} for w0, w1 in WINDOWS]
        proto = rate_data(
            [f"{cname} [{w0:g}-{w1:g} h]" for w0, w1 in WINDOWS], [1.0] * 2, [1.0] * 2, ovs
        )
        first = args.data_seed + (k * len(CONDITIONS) + c) * args.data_seeds
        r, se, _ = particle_rates(
            TRUE, proto, setup=setup, seeds=range(first, first + args.data_seeds)
        )
        names += list(proto.condition)
        overrides += ovs
        y += r.tolist()
        err += np.maximum(se, args.error_floor * np.abs(r)).tolist()
    return rate_data(names, y, err, overrides)


def design(rates=None, errors=None):
    """The recovery design's 8 conditions as RateData (placeholder rates by default)."""
    names, ovs = [], []
    for cname, ov in CONDITIONS.items():
        for w0, w1 in WINDOWS:
            names.append(f"{cname} [{w0:g}-{w1:g} h]")
            ovs.append({**ov, "t0_h": w0, "t1_h": w1})
    n = len(names)
    return rate_data(names, rates or [1.0] * n, errors or [1.0] * n, ovs)


def jacobian_first_seed(k: int, args) -> int:
    """First further Jacobian seed of data set k (a block of its own per set)."""
    return args.jacobian_seed + k * max(args.jacobian_seeds - args.seeds, 0)


def covers(ci, truth) -> bool:
    return bool(ci[0] <= truth <= ci[1])


LABELS = {
    "sandwich": "sandwich (reported)",
    "fisher": "Fisher",
    "boot": "bootstrap (fit's J)",
    "boot_rj": "bootstrap (resampled J)",
}


def summarise(rows: list[dict]) -> str:
    n = len(rows)
    keys = [k for k in LABELS if k in rows[0]["covers"]]
    out = [f"{n} data sets"]
    out.append(
        "| parameter | "
        + " | ".join(LABELS[k] for k in keys)
        + " | mean log(θ̂/θ) ± s.e. | sd log θ̂ | mean reported s.e. |"
    )
    out.append("|---" * (len(keys) + 4) + "|")
    for k in TRUE:
        cells = []
        for key in keys:
            c = sum(r["covers"][key][k] for r in rows)
            lo, hi = wilson(c, n)
            cells.append(f"{c}/{n} = {c / n:.2f} [{lo:.2f}, {hi:.2f}]")
        lr = np.array([np.log(r["values"][k] / TRUE[k]) for r in rows])
        se = np.array([r["stderr_log"][k] for r in rows])
        sd = lr.std(ddof=1) if n > 1 else float("nan")
        out.append(
            f"| {k} | {' | '.join(cells)} | {lr.mean():+.4f} ± {sd / np.sqrt(n):.4f} "
            f"| {sd:.4f} | {se.mean():.4f} |"
        )
    joint = {key: sum(all(r["covers"][key].values()) for r in rows) for key in keys}
    out.append("all three covered: " + ", ".join(f"{k} {v}/{n}" for k, v in joint.items()))
    chi2 = np.array([r["chi2"] for r in rows])
    out.append(
        f"chi2 at the fit: mean {chi2.mean():.2f} "
        f"± {chi2.std(ddof=1) / np.sqrt(n) if n > 1 else 0:.2f} "
        f"(8 rates − 3 parameters = 5 dof); converged {sum(r['converged'] for r in rows)}/{n}"
        + (
            f"; final Gauss-Newton step kept in {sum(r['polished'] for r in rows)}/{n}"
            if "polished" in rows[0]
            else ""
        )
    )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--data-seeds", type=int, default=32)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--far", type=float, default=1.5)
    ap.add_argument("--error-floor", type=float, default=0.0)
    ap.add_argument("--data-seed", type=int, default=100_000)
    ap.add_argument("--fit-seed", type=int, default=300_000)
    ap.add_argument("--boot", type=int, default=4000)
    ap.add_argument("--leap-tau", type=float, default=None, help="default: PatchSetup's")
    ap.add_argument("--first-set", type=int, default=0, help="index of the first data set")
    ap.add_argument("--jacobian-seeds", type=int, default=32, help="fit_particle's")
    ap.add_argument("--jacobian-seed", type=int, default=500_000)
    ap.add_argument("--no-polish", action="store_true", help="no final Gauss-Newton step")
    ap.add_argument(
        "--reevaluate",
        nargs="+",
        default=None,
        help="recompute the intervals of these JSON files' fits with --jacobian-seeds",
    )
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--merge", nargs="+", default=None, help="print the summary of these JSON files' rows"
    )
    ap.add_argument(
        "--dt-cap",
        type=lambda v: math.inf if v.lower() == "none" else float(v),
        default=None,
        help="PatchSetup.dt_cap (default: its default, 0.025 in exact mode; 'none': no cap, "
        "as every particle-route result before 2026-12-24 (late))",
    )
    args = ap.parse_args()
    if args.merge:
        rows = [r for f in args.merge for r in json.load(open(f))["rows"]]
        assert len({r["set"] for r in rows}) == len(rows), "a data set appears twice"
        print(summarise(rows))
        return
    setup = PatchSetup(dt_cap=args.dt_cap)
    if args.leap_tau is not None:
        setup = setup._replace(leap_tau=args.leap_tau)
    if args.reevaluate:
        reevaluate(args, setup)
        return
    rows = []
    if args.out and os.path.exists(args.out):
        with open(args.out) as fh:
            rows = json.load(fh)["rows"]
        print(f"continuing: {len(rows)} data sets already in {args.out}")
    init = {
        "F_star": TRUE["F_star"] * args.far,
        "alpha": TRUE["alpha"] / args.far,
        "C": TRUE["C"] * args.far,
    }
    for k in range(args.first_set + len(rows), args.first_set + args.sets):
        t0 = time.perf_counter()
        data = synthetic(k, args, setup)
        res = fit_particle(
            data,
            init=init,
            setup=setup,
            n_seeds=args.seeds,
            seed=args.fit_seed + k * args.seeds,
            steps=args.steps,
            progress=False,
            n_bootstrap=args.boot,
            jacobian_seeds=args.jacobian_seeds,
            jacobian_seed=jacobian_first_seed(k, args),
            polish=not args.no_polish,
        )
        z = np.log([res.values[n] for n in res.names])
        good = res.fisher_eigvals > res.fisher_eigvals.max() * 1e-10
        d = seed_bootstrap(
            np.asarray(data.error),
            res.seed_rates,
            res.seed_grads,
            n_boot=args.boot,
            seed=k,
            identified=res.fisher_eigvecs[:, good],
            resample_jacobian=True,
        )
        lo, hi, sd_rj = percentile_interval(z, d)
        ci_rj = {n: (float(lo[i]), float(hi[i])) for i, n in enumerate(res.names)}
        row = {
            "set": k,
            "values": res.values,
            "stderr_log": res.stderr_log,
            "stderr_log_bootstrap": res.stderr_log_bootstrap,
            "stderr_log_bootstrap_rj": dict(zip(res.names, sd_rj.tolist(), strict=True)),
            "ci95": {n: list(v) for n, v in res.ci95.items()},
            "ci95_bootstrap": {n: list(v) for n, v in res.ci95_bootstrap.items()},
            "ci95_bootstrap_rj": {n: list(v) for n, v in ci_rj.items()},
            "covers": {
                "sandwich": {n: covers(res.ci95[n], TRUE[n]) for n in res.names},
                "fisher": {n: covers(res.ci95_fisher[n], TRUE[n]) for n in res.names},
                "boot": {n: covers(res.ci95_bootstrap[n], TRUE[n]) for n in res.names},
                "boot_rj": {n: covers(ci_rj[n], TRUE[n]) for n in res.names},
            },
            "polished": res.polished,
            "stderr_log_fisher": res.stderr_log_fisher,
            "jacobian_rates": res.jacobian_rates.tolist(),
            "chi2": res.chi2,
            "converged": res.converged,
            "n_evals": len(res.loss_history),
            "loss_history": list(map(float, res.loss_history)),
            # everything another interval needs, without rerunning the fit
            "seed_rates": res.seed_rates.tolist(),
            "seed_grads": res.seed_grads.tolist(),
            "jacobian_seeds": list(res.jacobian_seeds),
            "jacobian_grads": res.jacobian_grads.tolist(),
            "predictions": res.predictions.tolist(),
            "data_rate": list(map(float, data.rate)),
            "data_error": list(map(float, data.error)),
            "wall_s": time.perf_counter() - t0,
        }
        rows.append(row)
        vals = ", ".join(f"{n}={v:.4g}" for n, v in res.values.items())
        print(
            f"set {k}: {vals}  chi2={res.chi2:.2f}  covers S/F/B/Bj "
            + " ".join(
                "".join("1" if row["covers"][key][n] else "0" for n in res.names)
                for key in ("sandwich", "fisher", "boot", "boot_rj")
            )
            + f"  {row['wall_s']:.0f} s",
            flush=True,
        )
        if args.out:
            with open(args.out + ".tmp", "w") as fh:
                json.dump({"args": vars(args), "true": TRUE, "rows": rows}, fh, indent=1)
            os.replace(args.out + ".tmp", args.out)
    print()
    print(summarise(rows))


def reevaluate(args, setup: PatchSetup) -> None:
    """The intervals of saved fits with a Jacobian from ``--jacobian-seeds`` seeds."""
    old = [r for f in args.reevaluate for r in json.load(open(f))["rows"]]
    rows = []
    if args.out and os.path.exists(args.out):
        with open(args.out) as fh:
            rows = json.load(fh)["rows"]
        print(f"continuing: {len(rows)} data sets already in {args.out}")
    done = {r["set"] for r in rows}
    names = tuple(TRUE)
    for r in old:
        k = r["set"]
        if k in done:
            continue
        t0 = time.perf_counter()
        data = design(r["data_rate"], r["data_error"])
        rs, gs = np.asarray(r["seed_rates"]), np.asarray(r["seed_grads"])
        n_fit = rs.shape[1]
        assert n_fit == args.seeds, f"set {k} was fitted with {n_fit} seeds, not --seeds"
        fit_seeds = tuple(range(args.fit_seed + k * n_fit, args.fit_seed + (k + 1) * n_fit))
        pred, pred_se = rs.mean(1), rs.std(1, ddof=1) / np.sqrt(n_fit)
        e = finish_fit(
            data,
            names,
            np.log([r["values"][n] for n in names]),
            (pred, pred_se, rs, gs),
            fit_seeds,
            fixed=Params(),
            setup=setup,
            jacobian_seeds=args.jacobian_seeds,
            jacobian_seed=jacobian_first_seed(k, args),
            polish=not args.no_polish,
            n_bootstrap=args.boot,
            seed=args.fit_seed + k * args.seeds,
        )
        row = {
            "set": k,
            "values": e["values"],
            "values_lm": r["values"],
            "data_rate": r["data_rate"],
            "data_error": r["data_error"],
            "polished": e["polished"],
            "stderr_log": e["stderr_log"],
            "stderr_log_fisher": e["stderr_log_fisher"],
            "stderr_log_bootstrap": e["stderr_log_bootstrap"],
            "ci95": {n: list(v) for n, v in e["ci95"].items()},
            "ci95_fisher": {n: list(v) for n, v in e["ci95_fisher"].items()},
            "ci95_bootstrap": {n: list(v) for n, v in e["ci95_bootstrap"].items()},
            "covers": {
                "sandwich": {n: covers(e["ci95"][n], TRUE[n]) for n in names},
                "fisher": {n: covers(e["ci95_fisher"][n], TRUE[n]) for n in names},
                "boot": {n: covers(e["ci95_bootstrap"][n], TRUE[n]) for n in names},
            },
            "chi2": e["chi2"],
            "converged": e["converged"],
            "message": e["message"],
            "seed_rates": e["seed_rates"].tolist(),
            "seed_grads": e["seed_grads"].tolist(),
            "jacobian_seeds": list(e["jacobian_seeds"]),
            "jacobian_grads": e["jacobian_grads"].tolist(),
            "jacobian_rates": e["jacobian_rates"].tolist(),
            "wall_s": time.perf_counter() - t0,
        }
        rows.append(row)
        print(
            f"set {k}: log s.e. Fisher(8 seeds) -> sandwich "
            + " ".join(f"{r['stderr_log'][n]:.4f}->{e['stderr_log'][n]:.4f}" for n in names)
            + f"  {'polished' if e['polished'] else 'not polished'}  covers S/F/B "
            + " ".join(
                "".join("1" if row["covers"][key][n] else "0" for n in names)
                for key in ("sandwich", "fisher", "boot")
            )
            + f"  {row['wall_s']:.0f} s",
            flush=True,
        )
        if args.out:
            with open(args.out + ".tmp", "w") as fh:
                json.dump({"args": vars(args), "true": TRUE, "rows": rows}, fh, indent=1)
            os.replace(args.out + ".tmp", args.out)
    print()
    print(summarise(rows))


if __name__ == "__main__":
    main()
