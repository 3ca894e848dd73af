"""``jaxnodule bridge``: measure the continuum coefficients of the particle model.

Runs :func:`jaxnodule.internal.measure_bridge` (steady tension at three densities, then
stress relaxation and an anchor mode on the remodelled layer; docs/bridge.md) and prints
each coefficient with its seed error beside the single-chain estimate of
docs/continuum.md, then the continuum's linear predictions (a, the plateau growth rate,
the crossover wavenumber) for the measured and the assumed bridge. ``--out DIR`` writes
``DIR/bridge.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

_ROWS = (
    ("modulus", "E~ (F0)", "k d0"),
    ("relaxation_rate", "C~ (1/T)", "C k d0/F*"),
    ("residual_modulus", "G_inf (F0)", "0 (fluid)"),
    ("drag", "alpha~ (F0 T/d0^2)", "F0 rho/(alpha d0)"),
    ("sigma_star", "sigma*(rho0) (F0)", "F* rho0"),
    ("sigma_slope", "sigma*'(rho0) rho0 (F0)", "F* rho0"),
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule bridge",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--n", type=int, default=144, help="cells per layer (default 144)")
    ap.add_argument("--density", type=float, default=1.0, help="rho0, cells per d0^2")
    ap.add_argument("--seeds", type=int, default=4, help="independent layers (default 4)")
    ap.add_argument("--hours", type=float, default=8.0, help="steady-tension run (default 8)")
    ap.add_argument("--burn-hours", type=float, default=3.0, help="not averaged (default 3)")
    ap.add_argument("--delta", type=float, default=0.15, help="density step of the slope")
    ap.add_argument("--out", default=None, help="folder for bridge.json")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)  # the bridge's accuracy tests use float64
    from .._bridge import measure_bridge
    from .._core import Params

    if args.seeds < 2:
        print("jaxnodule bridge: --seeds must be >= 2 (an error bar needs two)", file=sys.stderr)
        return 2
    say = None if args.quiet else (lambda msg: print(f"  {msg}", file=sys.stderr, flush=True))
    res = measure_bridge(
        Params(),
        density=args.density,
        n=args.n,
        seeds=tuple(range(args.seeds)),
        hours=args.hours,
        burn_hours=args.burn_hours,
        delta=args.delta,
        progress=say,
    )
    print(
        f"bridge at rho0 = {args.density} (N = {args.n}, {args.seeds} seeds, {args.hours} h); "
        "units d0, F0, T = 1/B = 10 min"
    )
    print(f"{'coefficient':26s} {'measured':>18s} {'assumed':>9s}  (estimate)")
    for key, label, formula in _ROWS:
        c = getattr(res, key)
        print(f"{label:26s} {c.value:9.4f} ± {c.se:6.4f} {c.assumed:9.4f}  ({formula})")
    pm, pa = res.predictions(), res.predictions(assumed=True)
    print(f"\n{'continuum prediction':26s} {'measured':>18s} {'assumed':>9s}")
    for key, label in (
        ("a", "a = C~ s*' rho0/alpha~"),
        ("plateau_per_hour", "s+(q->inf) (1/h)"),
        ("diffusivity", "E~/alpha~ (d0^2/T)"),
        ("crossover_q", "(C~ alpha~/E~)^1/2 (1/d0)"),
    ):
        print(f"{label:26s} {pm[key]:18.4f} {pa[key]:9.4f}")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        path = os.path.join(args.out, "bridge.json")
        with open(path, "w") as fh:
            json.dump(res.to_dict(), fh, indent=1)
        print(f"\nwrote {path}")
    return 0
