"""Courant steps against constant and error-controlled steps on the default aggregate.

The continuum route's default aggregate (``ContinuumSetup()``: substrate spring,
density-scaled coefficients, 2 µm edge on 256 cells) steps with
``continuum.CourantController`` when ``dt="auto"``. This measures, side by side:

1. **Smoothness of the loss**: the control condition's rate (0.5–2 h) over a scan of α by
   ±0.3 % (61 values); jitter = the largest deviation from a cubic fit, relative to the
   rate, and AD/trend − 1 = the reverse-mode derivative at the centre against the cubic's
   slope (the docs' earlier table for the old default used the same scan).
2. **The hard truth**: cross-validation point 6 (F* = 4, α = 0.05, C = 1/3) under C×3,
   both windows: rates, accepted and rejected steps, wall time (warm), for Courant
   numbers 0.25, 0.5 and 1, constant steps of 0.01 and PID at rtol 1e-6 and 1e-9.
3. **Derivatives**: the reverse-mode Jacobian of point 0's control rates (F* = 1,
   α = 0.05, C = 1/12) in log (F*, α, C), each entry relative to central differences of
   PID solves at rtol 1e-9, for dt_max = 0.02 (default), 0.05 and 0.25; and point 6's
   under C×3 (default), where the band's edges pile up.

Run: ``python benchmarks/courant_steps.py [--json docs/results/courant_steps.json]``
(about 5 min on one core). All with ``CALIBRATED_BRIDGE``.
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import continuum  # noqa: E402
from jaxnodule import internal as F  # noqa: E402

continuum.limit_blas_threads(1)
BASE = F.ContinuumSetup()._replace(bridge=F.CALIBRATED_BRIDGE)
NAMES = ("F_star", "alpha", "C")
HARD = {"F_star": 4.0, "alpha": 0.05, "C": 1.0 / 3.0}
EASY = {"F_star": 1.0, "alpha": 0.05, "C": 1.0 / 12.0}
WINDOWS = ({"t0_h": 0.0, "t1_h": 0.5}, {"t0_h": 0.5, "t1_h": 2.0})
SOLVES = {
    "courant 0.5 (default)": {},
    "courant 0.25": {"courant": 0.25},
    "courant 0.5, dt_max 0.05": {"courant_dt_max": 0.05},
    "courant 0.5, dt_max 0.01": {"courant_dt_max": 0.01},
    "courant 1.0": {"courant": 1.0},
    "constant dt 0.01": {"dt": 0.01},
    "PID rtol 1e-6": {"dt": None},
    "PID rtol 1e-9": {"dt": None, "rtol": 1e-9, "atol": 1e-12},
}


def smoothness(kw):
    setup = BASE._replace(**kw)
    ov = [{"t0_h": 0.5, "t1_h": 2.0}]

    def rate(la):
        return F.continuum_rates({"alpha": jnp.exp(la)}, ov, setup, throw=False)[0]

    la0 = float(np.log(0.1))
    s = np.linspace(-0.003, 0.003, 61)
    f = jax.jit(rate)
    r = np.asarray([float(f(la0 + d)) for d in s])
    c = np.polyfit(s, r, 3)
    jitter = float(np.max(np.abs(r - np.polyval(c, s))) / np.mean(r))
    ad = float(jax.grad(rate)(la0))
    return {"jitter": jitter, "ad_over_trend_minus_1": ad / c[2] - 1.0}


def hard(kw):
    setup = BASE._replace(**kw)
    ovs = [{"C_factor": 3.0, **w} for w in WINDOWS]
    try:
        F.continuum_rates(HARD, ovs, setup)  # compile
        t = time.perf_counter()
        r = [float(v) for v in F.continuum_rates(HARD, ovs, setup)]
        wall = time.perf_counter() - t
    except F.FitError as e:
        return {"error": str(e).split(";")[0]}
    sol = F.simulate_condition(HARD, ovs[1], setup)
    return {
        "rates": r,
        "accepted": int(sol.stats["num_accepted_steps"]),
        "rejected": int(sol.stats["num_rejected_steps"]),
        "wall_s": wall,
    }


def jacobian_error(kw, theta=EASY, condition=None):
    lv = jnp.log(jnp.asarray([theta[n] for n in NAMES]))
    ovs = [{**(condition or {}), **w} for w in WINDOWS]

    def rates(z, setup):
        th = {n: jnp.exp(z[i]) for i, n in enumerate(NAMES)}
        return F.continuum_rates(th, ovs, setup, throw=False)

    jac = np.asarray(jax.jacrev(lambda z: rates(z, BASE._replace(**kw)))(lv))
    ref = BASE._replace(**SOLVES["PID rtol 1e-9"])
    h = 1e-4
    fd = np.stack(
        [
            (np.asarray(rates(lv.at[i].add(h), ref)) - np.asarray(rates(lv.at[i].add(-h), ref)))
            / (2 * h)
            for i in range(3)
        ],
        axis=1,
    )
    return {
        "jac": jac.tolist(),
        "fd_pid": fd.tolist(),
        "max_rel": float(np.max(np.abs(jac / fd - 1))),
    }


SMOOTH = (
    "courant 0.5 (default)",
    "courant 0.25",
    "courant 0.5, dt_max 0.05",
    "courant 0.5, dt_max 0.01",
    "constant dt 0.01",
    "PID rtol 1e-6",
)
HARD_SOLVES = tuple(n for n in SOLVES if "dt_max" not in n)


def part1(out):
    print("1. smoothness of the control rate over alpha +- 0.3 % (61 values)")
    for name in SMOOTH:
        out[name] = m = smoothness(SOLVES[name])
        print(
            f"  {name:26s} jitter {m['jitter']:.1e}"
            f"  AD/trend - 1 = {m['ad_over_trend_minus_1']:+.1e}"
        )


def part2(out):
    print("2. point 6 under C x3: rates (0-0.5 h, 0.5-2 h), steps, warm wall")
    for name in HARD_SOLVES:
        out[name] = m = hard(SOLVES[name])
        if "error" in m:
            print(f"  {name:26s} {m['error']}")
        else:
            print(
                f"  {name:26s} {m['rates'][0]:.6f} {m['rates'][1]:.6f}  accepted {m['accepted']}"
                f"  rejected {m['rejected']}  {m['wall_s']:.2f} s"
            )


def part3(out):
    print("3. point 0 Jacobian against central differences of PID rtol 1e-9")
    for name, kw in (
        ("dt_max 0.02 (default)", {}),
        ("dt_max 0.05", {"courant_dt_max": 0.05}),
        ("dt_max 0.25", {"courant_dt_max": 0.25}),
    ):
        out[name] = m = jacobian_error(kw)
        print(f"  {name:26s} max |AD/FD - 1| = {m['max_rel']:.1e}")
    name = "point 6 under C x3, dt_max 0.02"
    out[name] = m = jacobian_error({}, HARD, {"C_factor": 3.0})
    print(f"  {name:26s} max |AD/FD - 1| = {m['max_rel']:.1e}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--parts", default="123", help="which parts to run (default 123)")
    args = ap.parse_args()
    out = {}
    for k, (key, part) in enumerate(
        (("smoothness", part1), ("hard", part2), ("jacobian", part3)), start=1
    ):
        if str(k) in args.parts:
            out[key] = {}
            part(out[key])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
