"""Command-line interface: ``jaxnodule run | scenes | kymograph | rate | fit | bench | ...``."""

from __future__ import annotations

import sys


def _run(argv: list[str]) -> int:
    from ._run import main as run_main

    return run_main(argv)


def _dispersion(argv: list[str]) -> int:
    from ._dispersion import main as dispersion_main

    return dispersion_main(argv)


def _scenes(argv: list[str]) -> int:
    import argparse

    from .._scenes import list_scenes, load_scene, scene_to_toml

    ap = argparse.ArgumentParser(
        prog="jaxnodule scenes", description="List the built-in scenes, or show one as TOML."
    )
    ap.add_argument("name", nargs="?", help="a scene to print in full")
    args = ap.parse_args(argv)
    if args.name:
        print(scene_to_toml(load_scene(args.name)))
        return 0
    rows = list_scenes()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:{width}s}  {desc}")
    print("\nrun one with `jaxnodule run NAME`; show it with `jaxnodule scenes NAME`")
    return 0


def _bench(argv: list[str]) -> int:
    from ._bench import main as bench_main

    return bench_main(argv)


def _fit(argv: list[str]) -> int:
    from ._fit import main as fit_main

    return fit_main(argv)


def _kymograph(argv: list[str]) -> int:
    from ._kymograph import main as kymograph_main

    return kymograph_main(argv)


def _bridge(argv: list[str]) -> int:
    from ._bridge import main as bridge_main

    return bridge_main(argv)


def _rate(argv: list[str]) -> int:
    from ._rate import main as rate_main

    return rate_main(argv)


COMMANDS = {
    "run": (_run, "run the default paper scene (N=400, L=20, 16 h) or a scene file"),
    "scenes": (_scenes, "list the built-in scenes (or print one as TOML)"),
    "kymograph": (_kymograph, "a kymograph from a time-lapse movie along a line (Fiji style)"),
    "rate": (_rate, "contraction rate (µm/h) of aggregates in a kymograph image or a movie"),
    "fit": (_fit, "fit F*, alpha, C to measured contraction rates (continuum model)"),
    "bench": (_bench, "time the default scene against the NumPy/SciPy baseline"),
    "dispersion": (_dispersion, "continuum model: analytic and numeric growth rates s±(q)"),
    "bridge": (_bridge, "measure the continuum coefficients (E~, C~, alpha~, sigma*) of the model"),
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jaxnodule`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        lines = [f"  {name:12s} {help_}" for name, (_, help_) in COMMANDS.items()]
        print("usage: jaxnodule COMMAND [options]\n\ncommands:\n" + "\n".join(lines))
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(
            f"jaxnodule: unknown command {cmd!r}; choose one of {', '.join(COMMANDS)}",
            file=sys.stderr,
        )
        return 2
    try:
        return int(COMMANDS[cmd][0](rest) or 0)
    except (ValueError, RuntimeError) as exc:  # documented, user-facing errors
        print(f"jaxnodule {cmd}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
