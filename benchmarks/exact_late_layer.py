"""Exact mode on a late (16 h) layer: the two per-event levers side by side.

The default scene (N = 400, L = 20, seed 0) is run to 16 h in leap mode (τ = 0.5, fast),
and from that state exact mode (one event, then equilibrium) runs for ``--hours`` more
with each variant, one after the other in the same process:

* ``NewtonCG(precondition=False)`` (plain CG) against the default ``NewtonCG()``
  (Jacobi scaling from :func:`jaxnodule.diagonal_estimate`);
* one equilibrium solve after a noise step (all rest lengths perturbed by sqrt(D Δt) ξ,
  Δt = 0.012, the mean waiting time there), timed alone: median of ``--repeats``, the
  variants timed in turn so that machine noise hits both alike.

It prints wall time, events, ms per event, evaluations per solve and list rebuilds.

Run:  python benchmarks/exact_late_layer.py [--hours 1] [--repeats 20] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import SimConfig, _build, _equilibrate, initial_carry, make_grid  # noqa: E402


def late_state(seed: int = 0):
    tr = jn.simulate(jn.Params(), seed=seed, t_end_h=16.0, config=SimConfig(leap_tau=0.5))
    return tr.final.state


def time_solves(state, params, configs, repeats):
    """Median ms of one solve per config, the configs timed in turn (interleaved)."""
    nbrs = _build(state.particles.r, configs[0], make_grid(configs[0]))
    ell = state.links.ell + jnp.sqrt(params.D * 0.012) * jax.random.normal(
        jax.random.PRNGKey(1), state.links.ell.shape, state.links.ell.dtype
    )
    links = state.links._replace(ell=jnp.where(state.links.active, ell, state.links.ell))
    st = state._replace(links=links)
    solves, infos, times = [], [], []
    for cfg in configs:
        solve = jax.jit(lambda s, p, nb, cfg=cfg: _equilibrate(s, p, cfg, nb))
        out = solve(st, params, nbrs)
        jax.block_until_ready(out)
        solves.append(solve)
        infos.append(out[1])
        times.append([])
    for _ in range(repeats):
        for solve, ts in zip(solves, times, strict=True):
            t0 = time.perf_counter()
            jax.block_until_ready(solve(st, params, nbrs))
            ts.append(time.perf_counter() - t0)
    return [
        (statistics.median(ts) * 1e3, int(info.evaluations), float(info.residual))
        for ts, info in zip(times, infos, strict=True)
    ]


def run_exact(state, params, config, hours):
    frame0 = int(round(float(state.t)))
    c0 = initial_carry(state, params, config)
    # first chunk (compiles), then the timed part
    tr = jn.simulate(
        params,
        t_end_h=(float(state.t) + 1) / jn.PER_HOUR,
        config=config,
        chunk_frames=1,
        resume=(c0, frame0),
    )
    c1 = tr.final
    t0 = time.perf_counter()
    tr = jn.simulate(
        params,
        t_end_h=(float(state.t) + 1 + 6 * hours) / jn.PER_HOUR,
        config=config,
        chunk_frames=1,
        resume=(c1, frame0 + 1),
    )
    wall = time.perf_counter() - t0
    a, b = c1.counters, tr.final.counters
    events = int(b.removals + b.insertions - a.removals - a.insertions)
    solves = int(b.solves - a.solves)
    return dict(
        wall_s=wall,
        events=events,
        ms_per_event=1e3 * wall / max(events, 1),
        ms_per_step=1e3 * wall / max(solves, 1),
        evals_per_solve=int(b.solver_evaluations - a.solver_evaluations) / max(solves, 1),
        rebuilds=int(b.refreshes - a.refreshes),
        uncertain=int(b.geometry_uncertain - a.geometry_uncertain),
    )


def run_variants(state, params, variants: dict, hours: float, box: float = 20.0, width=18):
    """:func:`run_exact` for each named solver in turn; prints a row each, the ratio to the
    first. Returns {name: row}."""
    runs = {}
    for name, solver in variants.items():
        row = run_exact(state, params, SimConfig(box=box, solver=solver), hours)
        runs[name] = row
        ratio = next(iter(runs.values()))["ms_per_step"] / row["ms_per_step"]
        print(
            f"{name:{width}s} {row['wall_s']:7.2f} {row['events']:7d} {row['ms_per_step']:8.2f} "
            f"{row['evals_per_solve']:12.1f} {ratio:9.2f}x",
            flush=True,
        )
    return runs


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    state = late_state(args.seed)
    variants = {
        "NewtonCG(precondition=False)": SimConfig(solver=jn.NewtonCG(precondition=False)),
        "NewtonCG() (Jacobi, default)": SimConfig(),
    }
    rows = {}
    print(f"late layer: default scene, seed {args.seed}, 16 h (leap 0.5), then exact mode")
    cols = ("solve ms", 9), ("evals", 6), ("run s", 7), ("events", 7), ("ms/event", 9)
    cols += ("evals/solve", 12), ("rebuilds", 9)
    hdr = f"{'solver':30s} " + " ".join(f"{c:>{w}s}" for c, w in cols)
    print(hdr)
    print("-" * len(hdr))
    solves = time_solves(state, params, list(variants.values()), args.repeats)
    for (name, cfg), (ms, ev, res) in zip(variants.items(), solves, strict=True):
        run = run_exact(state, params, cfg, args.hours)
        rows[name] = dict(solve_ms=ms, solve_evals=ev, solve_residual=res, **run)
        print(
            f"{name:30s} {ms:9.2f} {ev:6d} {run['wall_s']:7.2f} {run['events']:7d} "
            f"{run['ms_per_event']:9.2f} {run['evals_per_solve']:12.1f} {run['rebuilds']:9d}"
        )
    a, b = rows.values()
    print(
        f"ratio (first / second): solve {a['solve_ms'] / b['solve_ms']:.2f}x, "
        f"ms/event {a['ms_per_event'] / b['ms_per_event']:.2f}x"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(hours=args.hours, seed=args.seed, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
