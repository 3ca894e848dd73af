"""The LU preconditioner of exact mode, measured on the late (16 h) default layer.

Two parts, both from the default scene's layer at 16 h (seed 0, leap 0.5 to get there,
cached in ``--workdir``; N = 400):

1. **How fast an old factor goes stale.** The layer is advanced event by event with
   synthetic events (a noise step on every rest length, sqrt(D Δt) ξ with Δt = 0.012,
   the mean waiting time there, and every second event a random link removed), each
   followed by an equilibrium solve. At k = 1, 2, 5, 10, 20, 50, 100 and 200 events the
   linear system H p = −g of the next solve is solved by preconditioned CG to a relative
   residual of 1e-8 (SciPy, dense H from the assembled blocks) with the Jacobi scaling,
   the LU of the layer at k = 0, and a fresh LU: iterations of each.
2. **The cost of one application inside a jitted loop** (``--klujax``, needs
   ``pip install klujax``, not a dependency): 1,000 solves with the layer's LU in a
   ``fori_loop``, through ``pure_callback`` into SciPy's SuperLU (what the package
   does) and through klujax's XLA custom call (KLU), against the bare SuperLU solve.
3. **The refresh threshold.** Exact mode runs ``--hours`` from the layer with the
   Jacobi scaling and with the LU at each ``--refresh-evals``, one after the other in
   this process: ms per step, evaluations per solve, and the ratio to Jacobi.

Run:  python benchmarks/bench_factor.py [--hours 0.5] [--refresh-evals 20 30 45]
      [--klujax] [--json OUT]
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from exact_late_layer import run_variants  # noqa: E402  (this folder, run as a script)
from profile_exact_step import late_state  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAIR_MARGIN,
    SimConfig,
    _build,
    _equilibrate,
    diagonal_estimate,
    energy_fn,
    hessian_blocks,
    link_trig,
    make_grid,
    pack,
    repulsion_pairs,
    restricted_coo,
)


def _pcg(h, b, psolve, tol=1e-8, max_iter=3000):
    x = np.zeros_like(b)
    r = b.copy()
    z = psolve(r)
    p = z.copy()
    rz = r @ z
    nb = np.linalg.norm(b)
    for k in range(max_iter):
        if np.linalg.norm(r) <= tol * nb:
            return k
        hp = h @ p
        a = rz / (p @ hp)
        x += a * p
        r -= a * hp
        z = psolve(r)
        rz, rz_old = r @ z, rz
        p = z + (rz / rz_old) * p
    return max_iter


def staleness(st, params, checkpoints):
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    cfg = SimConfig()
    mech = cfg.mechanisms
    n = st.particles.r.shape[0]
    build = jax.jit(lambda r: _build(r, cfg, make_grid(SimConfig(geometry="certified"))))
    energy = energy_fn(mech)
    blocks = hessian_blocks(mech)
    diag = diagonal_estimate(mech)

    @jax.jit
    def pieces(s, nb):
        x = pack(s.particles.r, s.particles.phi)
        pairs, _ = repulsion_pairs(s.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
        free = ~s.particles.fixed
        fd = jnp.repeat(free, 3).astype(x.dtype)
        args = (s.particles, s.links, params, pairs, link_trig(s.links))
        g = jax.grad(energy)(x, *args).reshape(-1) * fd
        coo = restricted_coo(blocks(x, *args[:4]), free)
        d = diag(x, *args).reshape(-1) * fd + (1 - fd)
        return coo, g, d

    def matrix(coo):
        r, c, v = (np.asarray(a) for a in coo)
        return sp.csc_matrix((v, (r, c)), shape=(3 * n, 3 * n))

    def lu_of(h):
        return splu(
            h, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True)
        )

    solve = jax.jit(lambda s, nb: _equilibrate(s, params, cfg, nb)[0])
    nb = build(st.particles.r)
    coo0, _, _ = pieces(st, nb)
    lu0 = lu_of(matrix(coo0))
    rng = np.random.default_rng(0)
    key = jax.random.PRNGKey(5)
    s, rows = st, []
    for ev in range(1, max(checkpoints) + 1):
        key, k1 = jax.random.split(key)
        xi = jax.random.normal(k1, s.links.ell.shape)
        ell = jnp.where(s.links.active, s.links.ell + jnp.sqrt(params.D * 0.012) * xi, s.links.ell)
        act = np.asarray(s.links.active).copy()
        if ev % 2:
            act[rng.choice(np.nonzero(act)[0])] = False
        s = s._replace(links=s.links._replace(ell=ell, active=jnp.asarray(act)))
        if ev in checkpoints:
            coo, g, d = (jax.tree_util.tree_map(np.asarray, a) for a in pieces(s, nb))
            h = matrix(coo)
            fresh = lu_of(h)
            row = dict(
                events=ev,
                max_force=float(np.abs(g).max()),
                jacobi=_pcg(h, -g, lambda v, d=d: v / d),
                stale_lu=_pcg(h, -g, lu0.solve),
                fresh_lu=_pcg(h, -g, fresh.solve),
            )
            rows.append(row)
            print(
                f"{ev:6d} {row['max_force']:10.3g} {row['jacobi']:7d} {row['stale_lu']:9d} "
                f"{row['fresh_lu']:9d}",
                flush=True,
            )
        s = s._replace(particles=solve(s, nb))
        if ev % 20 == 0:
            nb = build(s.particles.r)
    return rows


def application_cost(st, params, repeats=1000):
    """ms per M⁻¹v inside a jitted loop: pure_callback to SuperLU, klujax, bare SuperLU."""
    import time

    import klujax
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    cfg = SimConfig()
    n = st.particles.r.shape[0]
    nb = _build(st.particles.r, cfg, make_grid(SimConfig(geometry="certified")))
    pairs, _ = repulsion_pairs(st.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
    x = pack(st.particles.r, st.particles.phi)
    h = hessian_blocks(cfg.mechanisms)(x, st.particles, st.links, params, pairs)
    r, c, v = (np.asarray(a) for a in restricted_coo(h, ~st.particles.fixed))
    a = sp.coo_matrix((v, (r, c)), shape=(3 * n, 3 * n)).tocsc()
    a.eliminate_zeros()
    lu = splu(
        a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True)
    )
    coo = a.tocoo()  # duplicate-free, as KLU needs
    ai, aj = jnp.asarray(coo.row, jnp.int32), jnp.asarray(coo.col, jnp.int32)
    sym = klujax.analyze(ai, aj, 3 * n)
    num = klujax.factor(ai, aj, jnp.asarray(coo.data), sym)
    b = jnp.asarray(np.random.default_rng(0).normal(size=3 * n))

    def host(w):
        return lu.solve(np.asarray(w))

    def cb(w):
        return jax.pure_callback(host, jax.ShapeDtypeStruct(w.shape, w.dtype), w)

    def kl(w):
        return klujax.solve_with_numeric(num, w, sym)

    out = {}
    for name, f in (("pure_callback to SuperLU", cb), ("klujax custom call", kl)):
        loop = jax.jit(
            lambda w, f=f: jax.lax.fori_loop(0, repeats, lambda i, w: 0.5 * (f(w) + w), w)
        )
        jax.block_until_ready(loop(b))
        t0 = time.perf_counter()
        jax.block_until_ready(loop(b))
        out[name] = 1e3 * (time.perf_counter() - t0) / repeats
    bn = np.asarray(b)
    t0 = time.perf_counter()
    for _ in range(repeats):
        lu.solve(bn)
    out["bare SuperLU solve (NumPy)"] = 1e3 * (time.perf_counter() - t0) / repeats
    np.testing.assert_allclose(np.asarray(kl(b)), lu.solve(bn), rtol=1e-8, atol=1e-12)
    for k, v in out.items():
        print(f"{k:30s} {v:8.4f} ms")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--refresh-evals", type=int, nargs="*", default=[20, 30, 45, 60])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default="/tmp/jaxnodule_profile")
    ap.add_argument(
        "--n",
        type=int,
        default=None,
        help="another layer size: N cells at density 1 (box sqrt(N)), made by --prep-hours of "
        "leap 0.5 from the default initial state (default: the cached 16 h N = 400 layer)",
    )
    ap.add_argument("--prep-hours", type=float, default=8.0)
    ap.add_argument("--skip-staleness", action="store_true")
    ap.add_argument("--klujax", action="store_true", help="time klujax too (pip install klujax)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    params = jn.Params()
    box = 20.0
    if args.n is None:
        st = late_state(args.workdir, args.seed)
    else:
        box = float(np.sqrt(args.n))
        st = jn.simulate(
            params,
            seed=args.seed,
            n=args.n,
            t_end_h=args.prep_hours,
            config=SimConfig(box=box, leap_tau=0.5),
        ).final.state
        if not args.skip_staleness:
            raise SystemExit("--n: pass --skip-staleness (part 1 is for the N = 400 layer)")
    out = dict(seed=args.seed, hours=args.hours, n=int(st.particles.r.shape[0]), box=box)
    if not args.skip_staleness:
        print("1. PCG iterations to 1e-8 on the next solve's linear system, k events on")
        print(f"{'events':>6s} {'max |g|':>10s} {'jacobi':>7s} {'stale LU':>9s} {'fresh LU':>9s}")
        out["staleness"] = staleness(st, params, (1, 2, 5, 10, 20, 50, 100, 200))
    if args.klujax:
        print("\n2. one application of the LU inside a jitted loop")
        out["application_ms"] = application_cost(st, params)
    print(f"\n3. exact mode, {args.hours} h from the late layer")
    print(
        f"{'preconditioner':18s} {'wall s':>7s} {'events':>7s} {'ms/step':>8s} "
        f"{'evals/solve':>12s} {'vs jacobi':>10s}"
    )
    variants = {"jacobi": jn.NewtonCG()}
    for r in args.refresh_evals:
        variants[f"lu, refresh > {r}"] = jn.NewtonCG(preconditioner="lu", refresh_evals=r)
    out["runs"] = run_variants(st, params, variants, args.hours, box)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
