"""Levers on exact mode's equilibrium solve, measured on the late (16 h) default layer.

Exact mode spends most of a step in the Newton–CG solve after the event (12.6 ms per
step, ~86 evaluations; docs/speed_accuracy.md). This benchmark measures four levers on
the default scene's layer at 16 h (seed 0, leap 0.5 to get there, cached in
``--workdir`` as in ``profile_exact_step.py``; N = 400), after two perturbations: a noise
step on every rest length (sqrt(D Δt) ξ, Δt = 0.012) and one link removed.

1. **The Eisenstat–Walker forcing cap** (``NewtonCG(forcing=...)``): Newton iterations,
   evaluations and ms per solve.
2. **The cost of one operator application** inside a jitted loop: the autodiff
   Hessian-vector product (the default), the assembled block product
   (``hessian_matvec``), a padded-row (ELL) product of the same blocks with gathers
   only, one value-and-gradient, the block assembly, and the conjugate-gradient loop's
   own overhead (60 iterations against 60 bare products).
3. **A frozen Hessian** (the chord method): the blocks assembled once at the start of the
   solve and reused by every Newton step, so that the assembly is paid once.
4. **Preconditioners by iteration count** (SciPy PCG to a relative residual of 1e-8 on
   the dense restricted Hessian after the link removal): Jacobi (the default), exact
   3 x 3 block Jacobi, and two-level methods, Jacobi plus a coarse correction on
   aggregates of a x a d0 cells (two translations and one turn of the angles each), additive and
   symmetric multiplicative (the latter costs two extra products per iteration).

Run:  python benchmarks/solve_levers.py [--repeats 15] [--json OUT]
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from bench_factor import _pcg as _pcg_iterations  # noqa: E402  (this folder, as a script)
from profile_exact_step import late_state, timed  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAIR_MARGIN,
    SimConfig,
    _build,
    assembled_hessian,
    diagonal_estimate,
    energy_fn,
    hessian_blocks,
    hessian_matvec,
    link_trig,
    make_grid,
    pack,
    repulsion_pairs,
    restricted_coo,
    solve_equilibrium,
    steihaug_cg,
)


def _median_ms(fns: dict, repeats: int, per: dict | None = None) -> dict:
    """profile_exact_step's interleaved medians (ms per call), divided by ``per[k]``."""
    return {k: ms / (per or {}).get(k, 1) for k, ms in timed(fns, repeats).items()}


def to_ell(h, n: int, width: int):
    """Padded-row form of the block Hessian: (N,3,3) diagonal blocks, (N,W) columns,
    (N,W,3,3) off-diagonal blocks, and whether a row overflowed W."""
    dt = h.link.dtype
    act = jnp.any(h.link != 0, axis=(1, 2))
    diag = jnp.zeros((n, 3, 3), dt).at[h.li].add(h.link[:, :3, :3]).at[h.lj].add(h.link[:, 3:, 3:])
    src, dst = [h.li, h.lj], [h.lj, h.li]
    blk, ok = [h.link[:, :3, 3:], h.link[:, 3:, :3]], [act, act]
    if h.pair is not None:
        pact = jnp.any(h.pair != 0, axis=(1, 2))

        def pad(b):
            return jnp.pad(b, ((0, 0), (0, 1), (0, 1)))

        diag = diag.at[h.pi].add(pad(h.pair[:, :2, :2])).at[h.pj].add(pad(h.pair[:, 2:, 2:]))
        src, dst = src + [h.pi, h.pj], dst + [h.pj, h.pi]
        blk, ok = blk + [pad(h.pair[:, :2, 2:]), pad(h.pair[:, 2:, :2])], ok + [pact, pact]
    if h.diag is not None:
        diag = diag + jax.vmap(jnp.diag)(h.diag)
    src, dst, blk, ok = (jnp.concatenate(a) for a in (src, dst, blk, ok))
    key = jnp.where(ok, src, n)
    order = jnp.argsort(key, stable=True)
    ks = key[order]
    rank = jnp.arange(ks.shape[0]) - jnp.searchsorted(ks, ks, side="left")
    fits = (ks < n) & (rank < width)
    row, slot = jnp.where(fits, ks, n), jnp.where(fits, rank, 0)
    cols = jnp.zeros((n + 1, width), jnp.int32).at[row, slot].set(dst[order].astype(jnp.int32))
    vals = jnp.zeros((n + 1, width, 3, 3), dt).at[row, slot].set(blk[order])
    return diag, cols[:n], vals[:n], jnp.any((ks < n) & (rank >= width))


def ell_matvec(e, v):
    diag, cols, vals, _ = e
    return jnp.einsum("nab,nb->na", diag, v) + jnp.einsum("nkab,nkb->na", vals, v[cols])


def perturbations(st, params) -> dict:
    """The two perturbed layers the solve benchmarks share: a noise step on every rest
    length (sqrt(D Δt) ξ, Δt = 0.012) and the first active link removed."""
    noise = jnp.sqrt(params.D * 0.012) * jax.random.normal(
        jax.random.PRNGKey(1), st.links.ell.shape, st.links.ell.dtype
    )
    act = st.links.active
    return {
        "noise step": st._replace(
            links=st.links._replace(ell=jnp.where(act, st.links.ell + noise, st.links.ell))
        ),
        "link removed": st._replace(
            links=st.links._replace(active=act.at[int(jnp.argmax(act))].set(False))
        ),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default="/tmp/jaxnodule_profile")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import scipy.linalg as sla
    import scipy.sparse as sp

    params, cfg = jn.Params(), SimConfig()
    mech = cfg.mechanisms
    st = late_state(args.workdir, args.seed)
    n = st.particles.r.shape[0]
    nb = _build(st.particles.r, cfg, make_grid(SimConfig(geometry="certified")))
    energy, blocks, diag = energy_fn(mech), hessian_blocks(mech), diagonal_estimate(mech)
    pairs, _ = repulsion_pairs(st.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
    cases = perturbations(st, params)
    act = st.links.active
    out: dict = {"n": n, "links": int(act.sum())}

    def solver_fn(forcing=0.01, hessian="autodiff"):
        def solve(s):
            x0 = pack(s.particles.r, s.particles.phi)
            a = (s.particles, s.links, params, pairs, link_trig(s.links))
            free = ~s.particles.fixed
            if hessian == "autodiff":
                return solve_equilibrium(
                    energy, x0, free, a, jn.NewtonCG(forcing=forcing), diag=diag
                )
            if hessian == "assembled":
                hess = assembled_hessian(mech)
            else:  # frozen: the blocks at the start, reused by every Newton step
                h0 = blocks(x0, *a[:4])

                def hess(x, *rest):
                    return lambda v: hessian_matvec(h0, v)

            newton = jn.NewtonCG(hessian="assembled", forcing=forcing)
            return solve_equilibrium(energy, x0, free, a, newton, diag=diag, hess=hess)

        return jax.jit(solve)

    # 1 and 3: the forcing cap, the assembled and the frozen Hessian
    variants = {f"forcing {f:g}": solver_fn(f) for f in (0.001, 0.01, 0.05, 0.1, 0.3)}
    variants["assembled per Newton step"] = solver_fn(hessian="assembled")
    variants["frozen (chord)"] = solver_fn(hessian="frozen")
    fns, rows = {}, []
    for name, f in variants.items():
        for case, s in cases.items():
            _, info = f(s)
            rows.append(
                dict(
                    variant=name,
                    case=case,
                    newton=int(info.iterations),
                    evaluations=int(info.evaluations),
                    residual=float(info.residual),
                    converged=bool(info.converged),
                )
            )
            fns[name, case] = lambda f=f, s=s: f(s)
    ms = _median_ms(fns, args.repeats)
    print(f"{'solve':28s} {'case':13s} {'Newton':>6s} {'evals':>6s} {'residual':>9s} {'ms':>7s}")
    for r in rows:
        r["ms"] = ms[r["variant"], r["case"]]
        print(
            f"{r['variant']:28s} {r['case']:13s} {r['newton']:6d} {r['evaluations']:6d} "
            f"{r['residual']:9.1e} {r['ms']:7.2f}"
        )
    out["solves"] = rows

    # 2: operator costs inside a loop
    s = cases["link removed"]
    a = (s.particles, s.links, params, pairs, link_trig(s.links))
    x = pack(s.particles.r, s.particles.phi)
    mask = (~s.particles.fixed)[:, None].astype(x.dtype)

    def fun(y):
        return energy(mask * y + (1 - mask) * x, *a)

    g = jax.grad(fun)(x)
    inv = 1.0 / diag(x, *a)
    h = blocks(x, *a[:4])
    e = to_ell(h, n, 16)
    fill = int(jnp.max(jnp.sum(jnp.any(e[2] != 0, axis=(2, 3)), axis=1)))
    _, hvp = jax.linearize(jax.grad(lambda y: energy(y, *a)), x)
    v = jax.random.normal(jax.random.PRNGKey(0), x.shape)
    err_block = float(jnp.abs(hessian_matvec(h, v) - hvp(v)).max())
    err_ell = float(jnp.abs(ell_matvec(e, v) - hvp(v)).max())
    reps = 300

    def loop(op, k=reps):
        return jax.jit(lambda: jax.lax.fori_loop(0, k, lambda i, w: 1e-3 * op(w) + w, v))

    ops = {
        "autodiff product": loop(hvp),
        "block product": loop(lambda w: hessian_matvec(h, w)),
        "ELL product (gathers only)": loop(lambda w: ell_matvec(e, w)),
        "value and gradient": loop(lambda w: jax.value_and_grad(fun)(x + 1e-9 * w)[1]),
        "block assembly": loop(lambda w: blocks(x + 1e-9 * w, *a[:4]).link[:n, :3, 0], 20),
        "CG, 60 iterations": jax.jit(
            lambda: steihaug_cg(jax.linearize(jax.grad(fun), x)[1], g, 1e-30, 60, lambda w: inv * w)
        ),
        "60 bare autodiff products": loop(jax.linearize(jax.grad(fun), x)[1], 60),
    }
    per = {k: reps for k in ops}
    per.update({"block assembly": 20, "CG, 60 iterations": 1, "60 bare autodiff products": 1})
    costs = _median_ms(ops, args.repeats, per)
    print(f"\noperator costs inside a loop (ELL width 16, fullest row {fill}; errors against")
    print(f"autodiff: block {err_block:.1e}, ELL {err_ell:.1e})")
    for k, c in costs.items():
        print(f"  {k:28s} {1e3 * c:9.1f} µs")
    out["operator_us"] = {k: 1e3 * c for k, c in costs.items()}
    out["ell_fullest_row"] = fill

    # 4: preconditioners by PCG iterations (dense restricted Hessian)
    free = np.asarray(~s.particles.fixed)
    rr, cc, vv = (np.asarray(t) for t in restricted_coo(h, jnp.asarray(free)))
    hd = sp.csr_matrix((vv, (rr, cc)), shape=(3 * n, 3 * n)).toarray()
    fd = np.repeat(free, 3)
    b = -np.asarray(g).reshape(-1) * fd
    d = np.where(fd, np.asarray(diag(x, *a)).reshape(-1), 1.0)
    its = {"Jacobi (default)": _pcg_iterations(hd, b, lambda w: w / d)}
    bj = np.linalg.inv(np.stack([hd[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n)]))
    its["block Jacobi 3x3"] = _pcg_iterations(
        hd, b, lambda w: np.einsum("nij,nj->ni", bj, w.reshape(n, 3)).reshape(-1)
    )
    r = np.asarray(s.particles.r)
    box = float(cfg.box)
    for size in (1.5, 2.0, 3.0, 4.0):
        m = int(np.ceil(box / size))
        cell = np.clip(r[:, 0] // size, 0, m - 1) * m + np.clip(r[:, 1] // size, 0, m - 1)
        ids = {c: t for t, c in enumerate(np.unique(cell[free]))}
        # per aggregate: the two translations and the turn of every angle (a rigid
        # rotation as a fourth vector duplicates the angle on one-cell aggregates)
        prol = np.zeros((3 * n, 3 * len(ids)))
        for i in np.nonzero(free)[0]:
            t = ids[cell[i]]
            prol[3 * i : 3 * i + 3, 3 * t : 3 * t + 3] = np.eye(3)
        try:
            cf = sla.cho_factor(prol.T @ hd @ prol)
        except np.linalg.LinAlgError:
            its[f"two-level, {size:g} d0 aggregates"] = "coarse matrix not SPD"
            continue

        def q(w, cf=cf, prol=prol):
            return prol @ sla.cho_solve(cf, prol.T @ w)

        def mult(w, q=q):
            y = q(w)
            z = (w - hd @ y) / d
            return y + z - q(hd @ z)

        name = f"two-level, {size:g} d0 aggregates ({prol.shape[1]} coarse dofs)"
        its[name + ", additive"] = _pcg_iterations(hd, b, lambda w, q=q: w / d + q(w))
        its[name + ", multiplicative (+2 products/it)"] = _pcg_iterations(hd, b, mult)
    print("\nPCG iterations to 1e-8 after the link removal:")
    for k, v2 in its.items():
        print(f"  {k:70s} {v2}")
    out["pcg_iterations"] = its
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
