"""Equilibrium solver comparison (issue: choose the solver by measurement).

Times one equilibrium solve on the default N = 400 layer after
  (a) a single-link change (one rest length shortened by 20 %), warm-started from the
      previous equilibrium, and
  (b) a global 1 % rest-length change, warm-started from the previous equilibrium,
for Newton–CG (several forcing caps), FIRE and L-BFGS (optax), float64, tol 1e-8 F0.

Run:  python benchmarks/bench_equilibrium.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxnodule.internal import (  # noqa: E402  # noqa: E402  # noqa: E402  # noqa: E402
    FIRE,
    LBFGS,
    Mechanisms,
    NewtonCG,
    Params,  # noqa: E402
    Particles,
    boundary_mask,
    energy_fn,
    equilibrate,  # noqa: E402
    make_links,
    pack,
    random_packing,
)


def layer(seed=0, n=400, box=20.0):
    from jaxnodule.internal import delaunay_pairs

    r = random_packing(n, box, 0.8, seed)
    pairs = delaunay_pairs(jnp.asarray(r), 2.0)
    m = np.asarray(pairs.mask)
    i, j = np.asarray(pairs.i)[m], np.asarray(pairs.j)[m]
    rj = jnp.asarray(r)
    phi = jnp.zeros(n)
    links, _ = make_links(rj, phi, i, j, len(i) + 50)
    return Particles(rj, phi, rj, phi, jnp.asarray(boundary_mask(r, box, 1.0))), links


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    p = Params()
    mech = Mechanisms(repulsion=False)
    particles, links = layer()
    # a pre-strained reference state: rest lengths 10 % short, at equilibrium
    links = links._replace(ell=links.ell * 0.9)
    base, _ = equilibrate(particles, links, p, mech, solver=NewtonCG(tol=1e-12))
    rng = np.random.default_rng(0)
    n_active = int(jnp.sum(links.active))
    solvers = {
        "NewtonCG(forcing=0.5)": NewtonCG(forcing=0.5),
        "NewtonCG(forcing=0.1)": NewtonCG(forcing=0.1),
        "NewtonCG(forcing=0.01)": NewtonCG(forcing=0.01),
        "FIRE": FIRE(),
        "LBFGS(m=10)": LBFGS(),
    }
    energy = energy_fn(mech)
    eg = jax.jit(jax.value_and_grad(lambda x, P, L: energy(x, P, L, p)))
    x = pack(base.r, base.phi)
    jax.block_until_ready(eg(x, base, links))
    t = []
    for _ in range(200):
        t0 = time.perf_counter()
        jax.block_until_ready(eg(x, base, links))
        t.append(time.perf_counter() - t0)
    t_eg = statistics.median(t)
    print(f"energy+gradient evaluation (N=400, M={links.i.shape[0]}): {t_eg * 1e6:.1f} us")
    print()
    header = (
        f"{'solver':24s} {'case':12s} {'median ms':>10s} {'iters':>6s} {'evals':>6s} {'resid':>9s}"
    )
    print(header)
    print("-" * len(header))
    for name, solver in solvers.items():
        solve = jax.jit(lambda P, L, s=solver: equilibrate(P, L, p, mech, solver=s))
        for case in ("single-link", "global-1%"):
            times, iters, evals, res = [], [], [], []
            for rep in range(args.repeats + 1):
                if case == "single-link":
                    l = int(rng.integers(n_active))
                    new = links._replace(ell=links.ell.at[l].multiply(0.8))
                else:
                    new = links._replace(ell=links.ell * 0.99)
                t0 = time.perf_counter()
                out, info = solve(base, new)
                jax.block_until_ready(out)
                dt = time.perf_counter() - t0
                if rep == 0:
                    continue  # compile
                times.append(dt)
                iters.append(int(info.iterations))
                evals.append(int(info.evaluations))
                res.append(float(info.residual))
            print(
                f"{name:24s} {case:12s} {statistics.median(times) * 1e3:10.2f} "
                f"{statistics.median(iters):6.0f} {statistics.median(evals):6.0f} "
                f"{max(res):9.1e}"
            )


if __name__ == "__main__":
    main()
