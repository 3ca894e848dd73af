"""The block preconditioner of exact mode (``NewtonCG(preconditioner="blocks")``), measured.

From the default scene's layer at 16 h (seed 0, leap 0.5 to get there, cached in
``--workdir`` as in ``profile_exact_step.py``; N = 400):

1. **Iterations.** SciPy PCG to a relative residual of 1e-8 on the dense restricted
   Hessian after one link removal, preconditioned by the Jacobi scaling and by the
   inverse blocks of Z-order groups of m particles (``build_blocks``), built from the
   same matrix ("fresh") and from the layer with 30 links removed ("stale").
2. **Cost per application and per build** inside jitted code, at each m.
3. **Exact mode** for ``--hours`` from the layer with the Jacobi scaling and with the
   blocks at each ``--variants m:refresh_evals``, one after the other in this process:
   ms per step, evaluations per solve, and the ratio to Jacobi.

Run:  python benchmarks/bench_blocks.py [--hours 1] [--variants 32:80 64:80 32:100000]
      [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from bench_factor import _pcg  # noqa: E402  (this folder, run as a script)
from exact_late_layer import run_variants  # noqa: E402
from profile_exact_step import late_state  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAIR_MARGIN,
    SimConfig,
    _build,
    apply_blocks,
    build_blocks,
    diagonal_estimate,
    energy_fn,
    hessian_blocks,
    link_trig,
    make_grid,
    pack,
    repulsion_pairs,
    restricted_coo,
)

REPS = 200  # applications per timed loop


def _median_ms(fn, repeats=15, per=1):
    jax.block_until_ready(fn())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts) / per


def iterations_and_costs(st, params, sizes):
    import scipy.sparse as sp

    mech = SimConfig().mechanisms
    n = st.particles.r.shape[0]
    nb = _build(st.particles.r, SimConfig(), make_grid(SimConfig(geometry="certified")))
    energy, blocks, diag = energy_fn(mech), hessian_blocks(mech), diagonal_estimate(mech)
    pairs, _ = repulsion_pairs(st.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
    act = st.links.active
    free = ~st.particles.fixed

    def system(s):
        a = (s.particles, s.links, params, pairs, link_trig(s.links))
        x = pack(s.particles.r, s.particles.phi)
        mask = free[:, None].astype(x.dtype)
        g = jax.grad(lambda y: energy(mask * y + (1 - mask) * x, *a))(x)
        coo = restricted_coo(blocks(x, *a[:4]), free)
        rr, cc, vv = (np.asarray(t) for t in coo)
        hd = sp.csr_matrix((vv, (rr, cc)), shape=(3 * n, 3 * n))
        fd = np.repeat(np.asarray(free), 3)
        b = -np.asarray(g).reshape(-1) * fd
        d = np.where(fd, np.asarray(diag(x, *a)).reshape(-1), 1.0)
        return coo, hd, b, d

    removed = st._replace(links=st.links._replace(active=act.at[int(jnp.argmax(act))].set(False)))
    coo, hd, b, d = system(removed)
    older = np.nonzero(np.asarray(act))[0][::30][:30]
    coo_old, _, _, _ = system(st._replace(links=st.links._replace(active=act.at[older].set(False))))
    its = {"jacobi": _pcg(hd, b, lambda w: w / d)}
    costs = {}
    r = st.particles.r
    zero = jnp.zeros((), jnp.int32)
    v = jax.random.normal(jax.random.PRNGKey(0), (n, 3))
    inv = jnp.asarray(1.0 / d).reshape(n, 3)
    print("1. PCG iterations to 1e-8 after a link removal; 2. costs inside jit")
    print(f"{'m':>4s} {'fresh':>6s} {'stale':>6s} {'apply µs':>9s} {'build ms':>9s}")
    print(f"{'jac':>4s} {its['jacobi']:6d}")
    for m in sizes:
        row = {}
        for name, c in (("fresh", coo), ("stale", coo_old)):
            blk = build_blocks(*c, r, m, zero)

            def ps(w, blk=blk):
                return np.asarray(apply_blocks(blk, jnp.asarray(w).reshape(n, 3), inv)).reshape(-1)

            row[name] = _pcg(hd, b, ps)
        build = jax.jit(lambda rows, cols, vals, r, m=m: build_blocks(rows, cols, vals, r, m, zero))
        blk = build(*coo, r)
        loop = jax.jit(
            lambda blk=blk: jax.lax.fori_loop(
                0, REPS, lambda i, w: 1e-3 * apply_blocks(blk, w, inv) + w, v
            )
        )
        row["apply_us"] = 1e3 * _median_ms(loop, per=REPS)
        row["build_ms"] = _median_ms(lambda build=build: build(*coo, r), repeats=7)
        its[f"blocks m={m}"] = row
        print(
            f"{m:4d} {row['fresh']:6d} {row['stale']:6d} {row['apply_us']:9.1f} "
            f"{row['build_ms']:9.2f}",
            flush=True,
        )
    costs["pcg"] = its
    return costs


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 16, 32, 64, 128])
    ap.add_argument("--variants", nargs="*", default=["32:80", "64:80", "32:100000"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default="/tmp/jaxnodule_profile")
    ap.add_argument("--skip-iterations", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    st = late_state(args.workdir, args.seed)
    out = dict(seed=args.seed, hours=args.hours, n=int(st.particles.r.shape[0]))
    if not args.skip_iterations:
        out.update(iterations_and_costs(st, params, args.sizes))
    print(f"\n3. exact mode, {args.hours} h from the late layer")
    print(
        f"{'preconditioner':24s} {'wall s':>7s} {'events':>7s} {'ms/step':>8s} "
        f"{'evals/solve':>12s} {'vs jacobi':>10s}"
    )
    variants = {"jacobi": jn.NewtonCG()}
    for spec in args.variants:
        m, r = (int(t) for t in spec.split(":"))
        variants[f"blocks m={m}, refresh > {r}"] = jn.NewtonCG(
            preconditioner="blocks", block_size=m, refresh_evals=r
        )
    out["runs"] = run_variants(st, params, variants, args.hours, width=24)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
