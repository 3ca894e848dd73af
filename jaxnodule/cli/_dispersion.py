"""``jaxnodule dispersion``: plot analytic s±(q) with measured points and print the table."""

from __future__ import annotations

import argparse
import sys

from continuum import PARAM_NAMES

from ._args import parse_assignments

__all__ = ["main", "build_parser"]

_Q_ANALYTIC = (1e-3, 1e3, 400)
_Q_NUMERIC = (1e-2, 1e-1, 1.0, 1e1, 1e2)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule dispersion",
        description=(
            "Dispersion relation of the 1D self-tensioned Maxwell fluid: analytic s±(q) "
            "curves with growth rates measured from diffrax simulations."
        ),
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a parameter (repeatable); names: {', '.join(PARAM_NAMES)}",
    )
    ap.add_argument("--out", required=True, metavar="FILE.png", help="output figure")
    return ap


def _parse_sets(ap, items):
    try:
        return parse_assignments(items, names=PARAM_NAMES)
    except ValueError as err:
        ap.error(str(err))


def main(argv: list[str] | None = None) -> int:
    """Entry point. Returns 0 on success, 2 on invalid parameter values."""
    ap = build_parser()
    args = ap.parse_args(argv)
    overrides = _parse_sets(ap, args.set)

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from continuum import (
        MaxwellParams,
        dispersion_relation,
        limit_blas_threads,
        measure_growth_rates,
    )

    limit_blas_threads(1)
    try:
        params = MaxwellParams(**overrides)
    except ValueError as err:
        print(f"jaxnodule dispersion: error: {err}", file=sys.stderr)
        return 2

    qa = np.logspace(np.log10(_Q_ANALYTIC[0]), np.log10(_Q_ANALYTIC[1]), _Q_ANALYTIC[2])
    sp_a, sm_a = (np.asarray(a) for a in dispersion_relation(qa, params))
    qn = np.asarray(_Q_NUMERIC)
    sp_n, sm_n = (np.asarray(a) for a in measure_growth_rates(qn, params))
    sp_c, sm_c = (np.asarray(a) for a in dispersion_relation(qn, params))

    desc = ", ".join(f"{k}={float(getattr(params, k)):g}" for k in PARAM_NAMES[:5])
    if params.D_rho is not None:
        desc += f", D_rho={float(params.D_rho):g}"
    print(f"# dispersion relation ({desc})")
    print(
        f"{'q':>10} {'s+ analytic':>14} {'s+ numeric':>14} {'s- analytic':>14} {'s- numeric':>14}"
    )
    for row in zip(qn, sp_c, sp_n, sm_c, sm_n, strict=True):
        print(" ".join(f"{v:>14.6e}" if i else f"{v:>10.3e}" for i, v in enumerate(row)))

    from .._plot import save_dispersion_figure

    save_dispersion_figure(
        args.out,
        (qa, sp_a, sm_a),
        (qn, sp_n, sm_n),
        title="Maxwell fluid: " + desc,
        xlabel="wavenumber q",
        ylabel="|growth rate|",
        title_size=8,
    )
    print(f"# wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
