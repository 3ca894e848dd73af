"""Why an exact-mode solve takes 4–5 Newton iterations: a trace on the late default layer.

The layer is the default scene's at 16 h (seed 0, leap 0.5 to get there, cached in
``--workdir`` as in ``profile_exact_step.py``; N = 400). Two perturbations, as in
``solve_levers.py``: a noise step on every rest length (sqrt(D Δt) ξ, Δt = 0.012) and
one link removed. Printed:

1. **The Newton iterations** of the default ``NewtonCG``: evaluations and the residual
   max |∇E| after each.
2. **The first step with an exact linear solve.** The CG tolerance η is lowered from
   0.01 to 1e-8 and the full step taken: if the residual after it stays far above the
   quadratic estimate, the energy is not smooth on the scale of the step.
3. **The soft core's contact set.** The pairs whose state (overlapping or not) changes
   along that step, and the residual at the new point with the contact set frozen at the
   start (the soft core's energy kept quadratic in the overlaps that existed), against
   the true residual. The difference is the part of the residual due to contacts
   switching on or off.

Run:  python benchmarks/newton_trace.py [--workdir DIR]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

from profile_exact_step import late_state  # noqa: E402  (this folder, as a script)
from solve_levers import perturbations  # noqa: E402

import jaxnodule as jn  # noqa: E402
from jaxnodule.internal import (  # noqa: E402
    PAIR_MARGIN,
    SimConfig,
    _build,
    diagonal_estimate,
    energy_fn,
    link_trig,
    make_grid,
    pack,
    pair_ends,
    repulsion_pairs,
    steihaug_cg,
)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", default="/tmp/jaxnodule_profile")
    args = ap.parse_args(argv)
    params, cfg = jn.Params(), SimConfig()
    st = late_state(args.workdir, args.seed)
    n = st.particles.r.shape[0]
    nb = _build(st.particles.r, cfg, make_grid(SimConfig(geometry="certified")))
    energy, diag = energy_fn(cfg.mechanisms), diagonal_estimate(cfg.mechanisms)
    pairs, _ = repulsion_pairs(st.particles.r, nb.idx, params.d_core + 2 * PAIR_MARGIN, 4 * n)
    cases = perturbations(st, params)
    i, j, valid = pair_ends(pairs, n)
    solver = jn.NewtonCG()
    for name, s in cases.items():
        x0 = pack(s.particles.r, s.particles.phi)
        a = (s.particles, s.links, params, pairs, link_trig(s.links))
        free = (~s.particles.fixed)[:, None].astype(x0.dtype)

        def fun(y, x0=x0, a=a, free=free):
            return energy(free * y + (1 - free) * x0, *a)

        def d(y, a=a):
            return diag(y, *a)

        # 1. the Newton iterations
        step = jax.jit(lambda state, fun=fun, d=d: solver.step(fun, state, d))
        state = solver.init(fun, x0)
        print(f"\n{name}: start residual {float(jnp.max(jnp.abs(state.g))):.2e}")
        while float(jnp.max(jnp.abs(state.g))) > solver.tol and int(state.it) < 30:
            nev = int(state.nev)
            state = step(state)
            print(
                f"  Newton {int(state.it)}: {int(state.nev) - nev:3d} evaluations, "
                f"residual {float(jnp.max(jnp.abs(state.g))):.2e}"
            )
        # 2. the first step with an exact linear solve
        g = jax.grad(fun)(x0)
        inv = 1.0 / diag(x0, *a)
        _, hvp = jax.linearize(jax.grad(fun), x0)
        for eta in (0.01, 1e-8):
            p, k = steihaug_cg(hvp, g, eta, 400, lambda v, inv=inv: inv * v)
            res = float(jnp.max(jnp.abs(jax.grad(fun)(x0 + p))))
            print(
                f"  first step, CG to {eta:g} ({int(k)} iterations): residual {res:.2e}, "
                f"largest move {float(jnp.max(jnp.abs(p))):.1e} d0"
            )
        # 3. the contact set along that (exact) step
        x1 = x0 + p

        def dist(x):
            r = x[:, :2]
            dv = jnp.where(valid[:, None], r[j] - r[i], 1.0)
            return jnp.sqrt(jnp.sum(dv**2, axis=1))

        c0 = valid & (dist(x0) < params.d_core)
        c1 = valid & (dist(x1) < params.d_core)

        def frozen(y, x0=x0, free=free, c0=c0, fun=fun):
            dd = dist(free * y + (1 - free) * x0)
            true = (
                0.5
                * params.k_rep
                * jnp.sum(jnp.where(valid, jnp.maximum(params.d_core - dd, 0) ** 2, 0))
            )
            quad = 0.5 * params.k_rep * jnp.sum(jnp.where(c0, (params.d_core - dd) ** 2, 0.0))
            return fun(y) - true + quad

        print(
            f"  contacts {int(c0.sum())} -> {int(c1.sum())}, {int((c0 != c1).sum())} switched; "
            f"residual after the exact step {res:.2e}, with the contact set frozen "
            f"{float(jnp.max(jnp.abs(jax.grad(frozen)(x1)))):.2e}"
        )


if __name__ == "__main__":
    main()
