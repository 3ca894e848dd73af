"""``jaxnodule fit``: fit F*, α, C of the particle model to measured contraction rates."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .._fit import FitError
from ._args import add_executor_args, executor_from_args, parse_assignments

IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="jaxnodule fit",
        description="Fit the particle-model parameters F* (target tension), alpha (anchor "
        "drift) and C (rest-length feedback) to measured aggregate contraction rates "
        "(µm/h) by gradient descent through the continuum model (route a), with Laplace "
        "uncertainties and the identified parameter combinations. Inputs: CSV files "
        "'condition,rate,error[,overrides...]' and/or kymograph images (PNG/TIFF; each "
        "image is measured like 'jaxnodule rate' and becomes one condition).",
    )
    ap.add_argument("inputs", nargs="+", metavar="DATA.csv|IMAGE", help="rates CSV or images")
    ap.add_argument(
        "--route",
        default="continuum",
        choices=("continuum", "particle"),
        help="forward model: continuum (default; the 1D Maxwell fluid) or particle (the "
        "particle model on a contracting patch, gradient by a pathwise + score-function "
        "estimator over 8 seeds per condition; slow: minutes per step)",
    )
    ap.add_argument(
        "--init",
        action="append",
        default=[],
        metavar="NAME=V[,NAME=V]",
        help="starting values, e.g. F_star=2,alpha=0.1,C=0.1667 (default: Params defaults)",
    )
    ap.add_argument(
        "--fit",
        default="F_star,alpha,C",
        metavar="NAMES",
        help="comma-separated fitted parameters (default F_star,alpha,C; k may be added)",
    )
    ap.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=V[,NAME=V]",
        help="values of parameters that are not fitted (default: Params defaults, k=10)",
    )
    ap.add_argument(
        "--optimizer",
        default="lbfgs",
        choices=("lbfgs", "adam", "lm"),
        help="continuum: lbfgs (default) or adam; particle: lm (Levenberg-Marquardt, also "
        "for the default) or adam",
    )
    ap.add_argument("--steps", type=int, default=None, help="iteration limit")
    ap.add_argument("--lr", type=float, default=None, help="learning rate (adam; lbfgs: none)")
    ap.add_argument(
        "--starts",
        type=int,
        default=1,
        help="particle route: Levenberg-Marquardt multi-start from this many points",
    )
    ap.add_argument("--gtol", type=float, default=1e-3, help="gradient tolerance (log space)")
    ap.add_argument("--json", action="store_true", help="print a JSON object on stdout")
    ap.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    img = ap.add_argument_group("images")
    img.add_argument("--pixel-size", type=float, metavar="UM", help="pixel size, µm")
    img.add_argument("--frame-interval", type=float, metavar="MIN", help="time between rows, min")
    img.add_argument(
        "--dark", action="store_true", default=None, help="aggregate darker than background"
    )
    agg = ap.add_argument_group(
        "the aggregate of a row whose width_um, t0_h, t1_h are empty (both routes)"
    )
    agg.add_argument(
        "--width-um",
        type=float,
        default=None,
        help="initial aggregate width, µm (60; --route particle: the patch side)",
    )
    agg.add_argument(
        "--window",
        nargs=2,
        type=float,
        default=None,
        metavar=("T0_H", "T1_H"),
        help="rate window, hours after formation (0.5 2)",
    )
    mod = ap.add_argument_group("continuum model (ContinuumSetup)")
    mod.add_argument(
        "--aggregate",
        choices=("matched", "paper-band"),
        default=None,
        help="'matched' (default: ContinuumSetup(), the aggregate that contracts like the "
        "particle patch) or 'paper-band' (PAPER_BAND_SETUP, the earlier default: no "
        "substrate spring, constant coefficients, soft 10 µm edges, threshold width)",
    )
    mod.add_argument("--n-cells", type=int, default=None, help="grid cells (default 256)")
    mod.add_argument("--n-frames", type=int, default=None, help="frames per rate window (25)")
    mod.add_argument("--domain-um", type=float, default=None, help="domain length, µm (200)")
    mod.add_argument(
        "--cfl", type=float, default=None, help="time step / stability limit factor (1)"
    )
    mod.add_argument(
        "--linear-stress",
        action="store_true",
        help="the paper's sigma* = F* rho instead of the saturating law (see docs/fitting.md)",
    )
    par = ap.add_argument_group("particle model (PatchSetup; --route particle)")
    par.add_argument(
        "--hours",
        type=float,
        default=None,
        help="simulated time, h (default: 2, or the longest rate window of the data and "
        "--window, whichever is longer)",
    )
    par.add_argument(
        "--leap-tau",
        type=float,
        default=None,
        help="leap window (default 0 = exact mode; 0.5 biases the rates by up to 8 %%, "
        "docs/fitting.md)",
    )
    par.add_argument(
        "--dt-cap",
        default=None,
        help="largest step between equilibria, time units (default 0.025 in exact mode: "
        "'none' is the paper's literal scheme, 13 %% slower rates on the patch; "
        "docs/fitting.md)",
    )
    par.add_argument(
        "--patch-cells",
        type=int,
        default=None,
        help="cells in the patch (36; with --patch-size alone: side², density 1/d0²)",
    )
    par.add_argument(
        "--patch-size", type=float, default=None, help="patch side, d0 (6); the box is 6 d0 wider"
    )
    add_executor_args(
        ap,
        "--route particle only: where each iteration's seed ensemble runs (docs/distributed.md): "
        "in this process (default), or one task per seed on Dask (pip install "
        "'jaxnodule[dask]'); the fit is the same either way",
    )
    return ap


# fitted values are positive (fitted in log space); names are checked by fit() itself
_FIT_VALUES = {"positive": True, "commas": True, "error": FitError}


def load_inputs(paths, *, pixel_size_um=None, frame_interval_min=None, dark=None):
    """CSV files and kymograph images -> one RateData."""
    from .._fit import concat_rate_data, rates_from_images, read_rates_csv

    datasets, images = [], []
    for p in paths:
        if Path(p).suffix.lower() in IMAGE_SUFFIXES:
            images.append(p)
        else:
            datasets.append(read_rates_csv(p))
    if images:
        datasets.append(
            rates_from_images(
                images,
                pixel_size_um=pixel_size_um,
                frame_interval_min=frame_interval_min,
                dark=dark,
            )
        )
    return datasets[0] if len(datasets) == 1 else concat_rate_data(*datasets)


def _setup(args):
    from .._fit import PAPER_BAND_SETUP, ContinuumSetup

    base = PAPER_BAND_SETUP if args.aggregate == "paper-band" else ContinuumSetup()
    kw = {}
    if args.n_cells is not None:
        kw["n_cells"] = args.n_cells
    if args.n_frames is not None:
        kw["n_frames"] = args.n_frames
    if args.domain_um is not None:
        kw["domain_um"] = args.domain_um
    if args.width_um is not None:
        kw["width_um"] = args.width_um
    if args.window is not None:
        kw["t0_h"], kw["t1_h"] = args.window
    if args.cfl is not None:
        kw["cfl"] = args.cfl
    if args.linear_stress:
        kw["rho_sat"] = None
    return base._replace(**kw).validate()


# options that only one route reads: given with the other route they would be ignored
_CONTINUUM_ONLY = ("aggregate", "n_cells", "n_frames", "domain_um", "cfl")
_PARTICLE_ONLY = ("hours", "leap_tau", "dt_cap", "patch_cells", "patch_size")


def _check_route_options(args) -> None:
    """A route-specific option given with the other route is an error, not ignored."""
    other = _PARTICLE_ONLY if args.route == "continuum" else _CONTINUUM_ONLY
    given = [n for n in other if getattr(args, n) is not None]
    if args.route == "particle" and args.linear_stress:
        given.append("linear_stress")
    if given:
        opts = ", ".join("--" + n.replace("_", "-") for n in given)
        want = "continuum" if args.route == "particle" else "particle"
        raise FitError(
            f"{opts} set(s) the {want} model, but --route is {args.route}; drop "
            f"{'it' if len(given) == 1 else 'them'} or use --route {want}"
        )


def patch_setup(args, data):
    """The particle route's :class:`PatchSetup` from the options and the data.

    The simulation must cover every condition's rate window, so without ``--hours`` it
    lasts the default 2 h or up to the latest ``t1_h`` of the data and ``--window``,
    whichever is longer (before, a window past 2 h failed with "lengthen the simulation"
    and there was no option to do so).
    """
    from .._core import D0_UM
    from .._fit import PatchSetup

    base = PatchSetup()
    kw = {}
    window = tuple(args.window) if args.window is not None else base.window_h
    kw["window_h"] = window
    t1 = [float(o["t1_h"]) for o in data.overrides if "t1_h" in o]
    kw["hours"] = float(args.hours) if args.hours is not None else max([base.hours, window[1], *t1])
    if args.leap_tau is not None:
        kw["leap_tau"] = float(args.leap_tau)
    if args.patch_cells is not None:
        kw["n"] = int(args.patch_cells)
    for name, value in (("hours", kw["hours"]), ("patch_size", args.patch_size)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise FitError(f"--{name.replace('_', '-')} {value} must be a finite number > 0")
    tau = kw.get("leap_tau", 0.0)
    if not (math.isfinite(tau) and tau >= 0):  # NaN fails this, as it must
        raise FitError(f"--leap-tau {tau} must be a finite number >= 0 (0 = exact mode)")
    if kw.get("n", 4) < 4:
        raise FitError(f"--patch-cells {kw['n']} must be >= 4")
    if args.dt_cap is not None:
        text = str(args.dt_cap).strip().lower()
        try:
            cap = math.inf if text == "none" else float(text)
        except ValueError:
            cap = math.nan
        if not cap > 0:  # NaN fails this too
            raise FitError(
                f"--dt-cap {args.dt_cap!r} must be a number > 0 (time units) or 'none' (no cap)"
            )
        kw["dt_cap"] = cap
    setup = base._replace(**kw)
    if args.width_um is not None and args.patch_size is not None:
        raise FitError(
            f"--width-um {args.width_um} and --patch-size {args.patch_size} both set the "
            "patch; give one (--width-um in µm, --patch-size in d0 = 10 µm)"
        )
    side = args.patch_size
    if args.width_um is not None:
        if not (math.isfinite(args.width_um) and args.width_um > 0):
            raise FitError(f"--width-um {args.width_um} must be a finite number > 0")
        side = float(args.width_um) / D0_UM
    if side is not None:
        setup = setup.with_patch(float(side), n=kw.get("n"))
    return setup


def main(argv: list[str] | None = None) -> int:
    """Runs ``jaxnodule fit``; returns the exit status.

    Raises:
        FitError: (a ``ValueError``) for unreadable data and bad options;
            the ``jaxnodule`` dispatcher prints them as ``jaxnodule fit: error: ...``.
    """
    args = build_parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from .._fit import fit

    init = parse_assignments(args.init, option="--init", **_FIT_VALUES)
    fixed = parse_assignments(args.fix, option="--fix", **_FIT_VALUES)
    _check_route_options(args)
    setup = _setup(args) if args.route == "continuum" else None
    remote = args.executor == "dask" or args.scheduler or args.scheduler_file or args.jobqueue
    if remote and args.route != "particle":
        raise FitError(
            "--executor/--scheduler/--jobqueue apply to --route particle only (the continuum "
            "route runs in one process)"
        )
    executor = executor_from_args(args)  # in process: enables the compile cache
    executor = None if executor.name == "inprocess" else executor
    data = load_inputs(
        args.inputs,
        pixel_size_um=args.pixel_size,
        frame_interval_min=args.frame_interval,
        dark=args.dark,
    )
    if args.route == "particle":
        setup = patch_setup(args, data)
        if not args.quiet:
            print(
                f"jaxnodule fit: particle route on a {setup.n}-cell patch, {setup.hours:g} h "
                f"simulated, leap tau {setup.leap_tau:g}",
                file=sys.stderr,
            )
    res = fit(
        data,
        route=args.route,
        init=init or None,
        fit=args.fit,
        fixed=fixed or None,
        setup=setup,
        optimizer=args.optimizer,
        steps=args.steps,
        lr=args.lr,
        gtol=args.gtol,
        progress=not args.quiet,
        n_starts=args.starts,
        executor=executor,
    )
    if args.json:
        out = res.to_dict()
        out["data"] = {
            "source": data.source,
            "conditions": list(data.condition),
            "rate_um_per_h": [float(v) for v in data.rate],
            "error_um_per_h": [float(v) for v in data.error],
            "overrides": [dict(o) for o in data.overrides],
        }
        if setup is not None:
            out["setup"] = {k: v for k, v in setup._asdict().items()}
        print(json.dumps(out, indent=2))
        return 0
    print(res.summary())
    print("conditions (rates in µm/h):")
    print(f"  {'condition':>16s} {'rate':>9s} {'± error':>9s} {'model':>9s} {'resid':>7s}")
    for c, r, e, m, z in zip(
        data.condition, data.rate, data.error, res.predictions, res.residuals, strict=True
    ):
        print(f"  {c:>16s} {r:9.4g} {e:9.3g} {m:9.4g} {z:7.2f}")
    return 0
