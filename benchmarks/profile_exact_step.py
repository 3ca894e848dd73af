"""Profile of one exact-mode step on a late (16 h) layer: where the milliseconds go.

The default scene (N = 400, L = 20) is run to 16 h in leap mode (τ = 0.5, fast; the state
is cached in ``--workdir``). On that state each part of a step is jitted alone and timed
(median of ``--repeats``, the parts timed in turn so that machine noise hits all alike):

* geometry, kinetic: the triangulation check and flip repair (after a realistic move:
  one exact step's solve displacement), its edges, and the linked-pair lookup;
* geometry, certified: the witness-list search with its exact completion, with a list
  built at the current positions (fresh) and at the positions 20 steps earlier (stale,
  as in a run where the list is reused until a particle moved ``skin``);
* the witness-list build itself, and Qhull through ``pure_callback``;
* the equilibrium solve after one noise step (all rest lengths perturbed by
  sqrt(D Δt) ξ, Δt = 0.012, the mean waiting time there), with its evaluation count,
  with autodiff Hessian products (the default) and with the assembled block Hessian,
  and one gradient and one Hessian-vector product;

then exact mode runs ``--hours`` from that state with each geometry, one after the other
in this process, and prints ms per event and the ratio.

Run:  python benchmarks/profile_exact_step.py [--hours 0.5] [--repeats 30] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from exact_late_layer import run_exact  # noqa: E402  (this folder, run as a script)

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAIR_MARGIN,
    SimConfig,
    _build,
    _equilibrate,
    _linked,
    delaunay_triangulation,
    energy_fn,
    make_grid,
    pack,
    repair_triangulation,
    repulsion_pairs,
    step_geometry,
    triangulation_edges,
)


def late_state(workdir: str, seed: int):
    path = os.path.join(workdir, f"late_state_seed{seed}.pkl")
    if os.path.exists(path):
        with open(path, "rb") as f:
            return jax.tree_util.tree_map(jnp.asarray, pickle.load(f))
    tr = jn.simulate(jn.Params(), seed=seed, t_end_h=16.0, config=SimConfig(leap_tau=0.5))
    st = tr.final.state
    os.makedirs(workdir, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(jax.tree_util.tree_map(np.asarray, st), f)
    return st


def timed(parts: dict, repeats: int) -> dict:
    """Median ms per call of each zero-argument jitted callable, timed in turn."""
    for fn in parts.values():
        jax.block_until_ready(fn())
    times = {k: [] for k in parts}
    for _ in range(repeats):
        for k, fn in parts.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default="/tmp/jaxnodule_profile")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    st = late_state(args.workdir, args.seed)
    n = st.particles.r.shape[0]
    cert, kin = SimConfig(geometry="certified"), SimConfig()
    grid = make_grid(cert)
    build = jax.jit(lambda r: _build(r, cert, grid))

    # a realistic step: one solve after a noise step moves the particles by this much
    ell = st.links.ell + jnp.sqrt(params.D * 0.012) * jax.random.normal(
        jax.random.PRNGKey(1), st.links.ell.shape, st.links.ell.dtype
    )
    st_noise = st._replace(
        links=st.links._replace(ell=jnp.where(st.links.active, ell, st.links.ell))
    )
    nb = build(st.particles.r)
    asm = SimConfig(solver=jn.NewtonCG(hessian="assembled"))
    solve = jax.jit(lambda s, nb: _equilibrate(s, params, asm, nb))
    auto = SimConfig(solver=jn.NewtonCG(hessian="autodiff"))  # the default
    solve_auto = jax.jit(lambda s, nb: _equilibrate(s, params, auto, nb))
    p_after, info, _, _ = solve(st_noise, nb)
    st_after = st_noise._replace(particles=p_after)
    move = float(jnp.max(jnp.linalg.norm(p_after.r - st.particles.r, axis=1)))

    tri0 = jax.jit(delaunay_triangulation)(st.particles.r)
    geo_kin = jax.jit(lambda s, nb, t: step_geometry(s, nb, t, params, kin, make_grid(kin)))
    geo_cert = jax.jit(lambda s, nb: step_geometry(s, nb, None, params, cert, grid))
    repair = jax.jit(lambda r, t: repair_triangulation(r, t, 256))
    edges = jax.jit(lambda r, t, links: _linked(*triangulation_edges(t)[0].T, links, n))
    # stale list: built 20 steps' displacement ago
    r_stale = st_after.particles.r - 20 * (p_after.r - st.particles.r)
    nb_stale = build(r_stale)
    x = pack(st.particles.r, st.particles.phi)
    pairs, _ = repulsion_pairs(st.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
    energy = energy_fn(kin.mechanisms)
    grad = jax.jit(jax.grad(energy))
    hvp = jax.jit(
        lambda x, v: jax.jvp(
            lambda y: jax.grad(energy)(y, st.particles, st.links, params, pairs), (x,), (v,)
        )[1]
    )
    r1 = st_after.particles.r
    parts = {
        "geometry kinetic (whole step)": lambda: geo_kin(st_after, nb, tri0),
        "  repair (check + flips)": lambda: repair(r1, tri0),
        "  edges + linked lookup": lambda: edges(r1, tri0, st.links),
        "geometry certified, fresh list": lambda: geo_cert(st_after, build(r1)),
        "geometry certified, stale list": lambda: geo_cert(st_after, nb_stale),
        "witness-list build": lambda: build(r1),
        "Qhull via pure_callback": lambda: delaunay_triangulation(r1),
        "equilibrium solve (assembled Hessian)": lambda: solve(st_noise, nb),
        "equilibrium solve (autodiff Hessian)": lambda: solve_auto(st_noise, nb),
        "one gradient": lambda: grad(x, st.particles, st.links, params, pairs),
        "one Hessian-vector product": lambda: hvp(x, x),
    }
    ms = timed(parts, args.repeats)
    flips = int(repair(r1, tri0)[0].flips - tri0.flips)
    print(
        f"late layer: default scene, seed {args.seed}, 16 h (leap 0.5), N = {n}, "
        f"{int(jnp.sum(st.links.active))} links; one step moves particles by up to {move:.3g} d0 "
        f"({flips} flips), the solve takes {int(info.evaluations)} evaluations"
    )
    print(f"{'part':40s} {'median ms':>10s}")
    for k, v in ms.items():
        print(f"{k:40s} {v:10.3f}")
    print(
        f"ratio certified (stale) / kinetic geometry: "
        f"{ms['geometry certified, stale list'] / ms['geometry kinetic (whole step)']:.1f}x"
    )
    runs = {}
    solve_ratio = (
        ms["equilibrium solve (autodiff Hessian)"] / ms["equilibrium solve (assembled Hessian)"]
    )
    print(f"ratio autodiff / assembled solve: {solve_ratio:.2f}x")
    if args.hours > 0:
        print(f"\nexact mode, {args.hours} h from the late layer")
        print(
            f"{'geometry':12s} {'wall s':>7s} {'events':>7s} {'ms/event':>9s} {'ms/step':>8s} "
            f"{'evals/solve':>12s} {'uncertain':>10s}"
        )
        for name, cfg in (("kinetic", kin), ("kinetic, assembled", asm), ("certified", cert)):
            row = run_exact(st, params, cfg, args.hours)
            runs[name] = row
            print(
                f"{name:12s} {row['wall_s']:7.2f} {row['events']:7d} {row['ms_per_event']:9.2f} "
                f"{row['ms_per_step']:8.2f} {row['evals_per_solve']:12.1f} {row['uncertain']:10d}"
            )
        print(
            f"ratio ms/event certified / kinetic: "
            f"{runs['certified']['ms_per_event'] / runs['kinetic']['ms_per_event']:.2f}x"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                dict(
                    seed=args.seed,
                    hours=args.hours,
                    parts_ms=ms,
                    runs=runs,
                    solve_evaluations=int(info.evaluations),
                    step_move=move,
                ),
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
