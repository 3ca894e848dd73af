"""Parameter recovery and identifiability of the continuum fitting route (jaxnodule.fit).

Truth: the particle-model defaults F* = 2 F0, α = 0.1, C = 1/6 per unit (k = 10 fixed).
Start: a factor 3 away in every parameter (F* = 6, α = 0.0333, C = 0.5). Forward model:
``PAPER_BAND_SETUP._replace(n_cells=64, width_um=100, t0_h=0, t1_h=4)`` (64 cells on 200 µm --
PAPER_BAND_SETUP has 128; 64 keeps the benchmark to minutes on 2 cores --, tsit5 with
stability-limited constant steps, a 100 µm band with 10 µm tanh edges contracting over
0-4 h, saturating stress law ρ_sat = ρ0). The band and window are named because the
design below was written for them; the shared default aggregate (``DEFAULT_AGGREGATE``,
since 2026-12-24) is 60 µm over 0.5-2 h.

Sections:
    laws      extent of the band against time, linear vs saturating stress law;
    grid      rate at the truth against grid size (discretisation error);
    gradient  smoothness of the rate in α (jitter about a cubic fit over ±0.3 %) and the
              adjoint gradient against the fitted trend and central differences, for
              constant (default), coarser constant and adaptive steps;
    designs   Hessian eigen-analysis (identified combinations) for rate-only data:
              one condition, control + inhibitor, the 8-condition design; and kymograph
              data (ρ(x, t), pixel noise 0.02 cells/d0; control, control + Y27632);
    fits      fits from the far start: 8-condition rates (noise-free and with 2 % noise)
              and the control + Y27632 kymographs; table true / init / fitted ± se /
              relative error, wall time, evaluations.

Usage: ``python benchmarks/fit_recovery.py [--sections laws,grid,gradient,designs,fits]
[--n-cells 64]``. Wall times are for the whole call including compilation (jit), on
whatever machine runs it (the numbers in docs/fitting.md: the shared 2-core
development machine).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import continuum  # noqa: E402
from jaxnodule import internal as F  # noqa: E402
from jaxnodule.internal import continuum_kymograph  # noqa: E402

continuum.limit_blas_threads(1)

TRUE = {"F_star": 2.0, "alpha": 0.1, "C": 1.0 / 6.0}
FAR = {"F_star": 6.0, "alpha": 0.1 / 3.0, "C": 0.5}
NAMES = ("F_star", "alpha", "C")
DESIGN = {
    "control": {},
    "Y27632": {"F_star_factor": 0.25},
    "small": {"width_um": 40.0},
    "small_Y27632": {"width_um": 40.0, "F_star_factor": 0.25},
    "early": {"t1_h": 1.0},
    "early_Y27632": {"t1_h": 1.0, "F_star_factor": 0.25},
    "onset": {"t1_h": 0.5},
    "late": {"t0_h": 2.0, "t1_h": 6.0},
}
REL_ERR = 0.02
KYMO_NOISE = 0.02


def header(title):
    print(f"\n== {title} ==", flush=True)


def section_laws(setup):
    header("why a saturating stress law: soft extent (µm) of a 100 µm band against time")
    times = np.arange(0, 7)  # hours
    for label, s in (("linear σ* = F*ρ", setup._replace(rho_sat=None)), ("saturating", setup)):
        sol = F.simulate_condition(TRUE, {}, s, times_h=times)
        x = np.asarray(sol.x)
        rho = np.asarray(sol.rho)
        ext = (1 / (1 + np.exp(-s.sharpness * (rho - 0.5)))).sum(1) * (x[1] - x[0]) * 10
        slope, icpt = np.polyfit(times, ext, 1)
        r2 = 1 - np.sum((ext - (slope * times + icpt)) ** 2) / np.sum((ext - ext.mean()) ** 2)
        print(
            f"  {label:16s} extent {' '.join(f'{e:6.1f}' for e in ext)}  max ρ(6 h) "
            f"{rho[-1].max():5.2f}  linear-fit R² {r2:.4f}"
        )


def section_grid(setup):
    header("rate at the truth (µm/h) against grid size (dx = 200 µm / N)")
    rows = []
    for n in (32, 64, 128, 256):
        t = time.perf_counter()
        r = np.asarray(
            F.continuum_rates(TRUE, [DESIGN["control"], DESIGN["late"]], setup._replace(n_cells=n))
        )
        rows.append((n, r, time.perf_counter() - t))
    ref = rows[-1][1]
    for n, r, w in rows:
        print(
            f"  N = {n:4d}: control (0-4 h) {r[0]:7.4f} µm/h ({r[0] / ref[0] - 1:+.2%} vs N = 256)"
            f"   late (2-6 h) {r[1]:7.4f} µm/h ({r[1] / ref[1] - 1:+.2%})  [{w:.1f} s]"
        )


def section_gradient(setup):
    header(
        "smoothness of the rate in α and its adjoint gradient (control; α = 0.1 (1 + e), "
        "61 values of e in ±3e-3)"
    )
    e = np.linspace(-3e-3, 3e-3, 61)
    for label, s in (
        ("constant steps, dt='auto', cfl=1 (default)", setup),
        ("constant steps, dt='auto', cfl=2", setup._replace(cfl=2.0)),
        ("constant steps, dt=0.02", setup._replace(dt=0.02)),
        ("adaptive PID, rtol 1e-6", setup._replace(dt=None)),
    ):
        t = time.perf_counter()
        r = np.asarray(F.continuum_rates(TRUE, [{"alpha": 0.1 * (1 + v)} for v in e], s))
        p = np.polyfit(e, r, 3)
        jitter = np.max(np.abs(r - np.polyval(p, e))) / r[30]

        def rate(z, s=s):
            return F.continuum_rate({**TRUE, "alpha": jnp.exp(z)}, {}, s)

        vg = jax.jit(jax.value_and_grad(rate))
        z = jnp.log(0.1)
        g = float(vg(z)[1])
        h = 1e-4
        fd = (float(vg(z + h)[0]) - float(vg(z - h)[0])) / (2 * h)
        trend = p[-2]  # d r / d e at e = 0 = d r / d log α
        print(
            f"  {label:44s} jitter {jitter:.1e}  AD {g:.6f}  trend {trend:.6f} "
            f"(AD/trend - 1 = {g / trend - 1:+.1e})  FD(h=1e-4) {fd:.6f}  "
            f"[{time.perf_counter() - t:.0f} s]"
        )


def design_data(names, setup, rel=REL_ERR, noise_rng=None):
    ovs = [DESIGN[n] for n in names]
    r = np.asarray(F.continuum_rates(TRUE, ovs, setup))
    y = r if noise_rng is None else r + rel * r * noise_rng.normal(size=r.shape)
    return F.rate_data(list(names), y, rel * r, ovs)


def print_ident(ident):
    for c in ident.combinations:
        print(f"    {c}")


def kymo_data(setup, rng, overrides=None):
    times = np.linspace(0.0, 4.0, 25)
    sol = F.simulate_condition(TRUE, overrides or {}, setup, times_h=times)
    k = continuum_kymograph(sol)
    noisy = np.asarray(k.data) + KYMO_NOISE * rng.normal(size=k.data.shape)
    return k._replace(data=noisy)


def section_designs(setup):
    header(f"identified combinations (Hessian of chi²/2 at the truth; rate errors {REL_ERR:.0%})")
    for title, names in (
        ("rate only, one condition (control)", ["control"]),
        ("rates, control + Y27632 (F*/4)", ["control", "Y27632"]),
        ("rates, 8-condition design", list(DESIGN)),
    ):
        t = time.perf_counter()
        d = design_data(names, setup)
        ident = F.identifiability(d, TRUE, setup=setup)
        print(f"  {title} [{time.perf_counter() - t:.1f} s]:")
        print_ident(ident)
    times = np.linspace(0.0, 4.0, 25)
    x_um = (np.arange(setup.n_cells) + 0.5) * setup.domain_um / setup.n_cells
    for title, ovs in (
        ("control", [{}]),
        ("control + Y27632 (F*/4)", [{}, DESIGN["Y27632"]]),
    ):
        t = time.perf_counter()
        ident = F.kymograph_identifiability(
            times,
            x_um - setup.domain_um / 2,
            TRUE,
            noise=KYMO_NOISE,
            setup=setup,
            condition_overrides=ovs,
        )
        print(
            f"  kymograph ρ(x, t), {title}: 25 frames (10 min) × {setup.n_cells} pixels, "
            f"noise {KYMO_NOISE} cells/d0 [{time.perf_counter() - t:.1f} s]:"
        )
        print_ident(ident)
        se = np.sqrt(np.diag(np.linalg.inv(ident.hessian)))
        print(
            "    parameter s.e. (log): "
            + ", ".join(f"{n} {s:.3g}" for n, s in zip(NAMES, se, strict=True))
        )


def table(res, init):
    print(
        f"    {'param':>8s} {'true':>9s} {'init':>9s} {'fitted':>10s} {'± se':>9s} "
        f"{'(se/value)':>10s} {'rel.err':>8s}"
    )
    for n in NAMES:
        v, s = res.values[n], res.stderr[n]
        print(
            f"    {n:>8s} {TRUE[n]:9.4f} {init[n]:9.4f} {v:10.5f} {s:9.3g} "
            f"{res.stderr_log[n]:10.1%} {v / TRUE[n] - 1:+8.2%}"
        )
    print(
        f"    {res.message}; chi2 {res.chi2:.3g} (dof {res.dof}); {res.n_steps} steps, "
        f"{res.n_evals} loss+gradient evaluations, {res.wall_s:.1f} s wall (incl. compile)"
    )
    print(
        "    correlations: "
        + "; ".join(
            f"{NAMES[i]}-{NAMES[j]} {res.corr[i, j]:+.2f}"
            for i in range(3)
            for j in range(i + 1, 3)
        )
    )
    print("    identified combinations:")
    for c in res.identifiability.combinations:
        print(f"      {c}")


def section_fits(setup):
    rng = np.random.default_rng(0)
    for title, d in (
        ("8-condition rates, noise-free", design_data(list(DESIGN), setup)),
        (
            f"8-condition rates with {REL_ERR:.0%} Gaussian noise (seed 0)",
            design_data(list(DESIGN), setup, noise_rng=rng),
        ),
    ):
        header(f"fit from a factor 3 away: {title}")
        res = F.fit(d, init=FAR, setup=setup, progress=False)
        table(res, FAR)
    header(
        f"fit_kymograph from a factor 3 away: control + Y27632 kymographs, pixel noise "
        f"{KYMO_NOISE} cells/d0"
    )
    rng = np.random.default_rng(1)
    kymos = [kymo_data(setup, rng, ov) for ov in ({}, DESIGN["Y27632"])]
    res = F.fit_kymograph(
        kymos,
        init=FAR,
        setup=setup,
        condition_overrides=[{}, DESIGN["Y27632"]],
        center_um=setup.domain_um / 2,
        progress=False,
    )
    table(res, FAR)
    resid = np.concatenate(
        [np.ravel(p - k.data) for p, k in zip(res.predictions, kymos, strict=True)]
    )
    print(f"    estimated pixel noise {np.sqrt(np.mean(resid**2)):.4f} (true {KYMO_NOISE})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sections", default="laws,grid,gradient,designs,fits")
    ap.add_argument("--n-cells", type=int, default=64)
    args = ap.parse_args(argv)
    setup = F.PAPER_BAND_SETUP._replace(n_cells=args.n_cells, width_um=100.0, t0_h=0.0, t1_h=4.0)
    print(f"setup: {setup}")
    print(f"devices: {jax.devices()}")
    t0 = time.perf_counter()
    funcs = {
        "laws": section_laws,
        "grid": section_grid,
        "gradient": section_gradient,
        "designs": section_designs,
        "fits": section_fits,
    }
    for name in args.sections.split(","):
        funcs[name.strip()](setup)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
