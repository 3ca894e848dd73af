"""What each mechanism costs: compile time, time per loop step, energy + gradient time.

A switched-off mechanism is removed at trace time (``tests/test_scene_compile.py``), so a
scene that needs less should compile and run faster. This measures, side by side in one
run and from the same initial state (float64, default parameters):

* compile: AOT ``lower(...).compile()`` of the initial equilibrium and of the jitted loop
  (``jax.clear_caches()`` before each, so no compilation is reused; ``--compile-repeats``,
  default 1, as each takes 20-60 s on a shared 2-core machine);
* run: wall time of the whole simulated interval in one jitted call, and per loop step
  (wall / equilibrium solves); the variants take different numbers of steps (no
  insertion means fewer events), so the per-step time is the comparable figure;
* E+grad: one jitted ``value_and_grad`` of the energy at the initial state (with the soft
  core's neighbour list when repulsion is on).

Run and E+grad times are medians of ``--repeats`` repeats (the run is deterministic: the
same seed gives the same steps); ratios are to the full model. The pure-mechanics variant
keeps noise and anchor drift, so its state still changes at every frame.

Run:  python benchmarks/mechanism_cost.py [--n 400 --box 20 --hours 0.5 --repeats 3]
      (3.5 minutes on a shared 2-core machine at the defaults: 6 compilations dominate)
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jaxnodule as jn  # noqa: E402
from jaxnodule import internal as sim  # noqa: E402

M = jn.Mechanisms
VARIANTS = {
    "full model": M(),
    "no bending": M(bending=False),
    "no anchor drift": M(anchor_drift=False),
    "no bending, no drift": M(bending=False, anchor_drift=False),
    "no insertion": M(insertion=False),
    "pure mechanics": M(removal=False, insertion=False, rest_length_adaptation=False),
}


def _block(tree):
    return jax.tree_util.tree_map(lambda a: a.block_until_ready(), tree)


def measure(mech, state, params, args):
    cfg = sim.SimConfig(box=args.box, mechanisms=mech, save_every=1.0)
    n_frames = sim.n_frames_for(args.hours * jn.PER_HOUR, cfg.save_every)

    def init(s, p):
        return sim.initial_carry(s, p, cfg)

    def run(c, p):
        return sim.run_frames(c, p, cfg, n_frames, 0)

    compile_s, run_s, step_s, egrad_s = [], [], [], []
    steps = events = 0
    energy = jax.jit(jax.value_and_grad(jn.energy_fn(mech)))
    x = jn.pack(state.particles.r, state.particles.phi)
    grid = sim.make_grid(cfg)
    nbrs = jn.neighbor_list(state.particles.r, grid).idx if mech.repulsion else None
    e_args = (x, state.particles, state.links, params, nbrs)
    for _ in range(args.compile_repeats):
        jax.clear_caches()
        t0 = time.perf_counter()
        init_c = jax.jit(init).lower(state, params).compile()
        carry_shape = jax.eval_shape(init, state, params)
        run_c = jax.jit(run).lower(carry_shape, params).compile()
        compile_s.append(time.perf_counter() - t0)
    carry = _block(init_c(state, params))
    _block(energy(*e_args))  # compile
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out, _ = _block(run_c(carry, params))
        wall = time.perf_counter() - t0
        sim.check_status(out)
        steps = int(out.counters.solves) - 1  # minus the initial solve
        events = int(out.counters.removals) + int(out.counters.insertions)
        run_s.append(wall)
        step_s.append(wall / max(steps, 1))

        t0 = time.perf_counter()
        for _ in range(args.energy_calls):
            res = energy(*e_args)
        _block(res)
        egrad_s.append((time.perf_counter() - t0) / args.energy_calls)
    med = statistics.median
    return {
        "compile": med(compile_s),
        "run": med(run_s),
        "step": med(step_s),
        "egrad": med(egrad_s),
        "steps": steps,
        "events": events,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=400, help="particles (default 400)")
    ap.add_argument("--box", type=float, default=20.0, help="box side L, d0 (default 20)")
    ap.add_argument("--hours", type=float, default=0.5, help="simulated hours (default 0.5)")
    ap.add_argument(
        "--repeats", type=int, default=3, help="timed runs and E+grad batches per variant"
    )
    ap.add_argument(
        "--compile-repeats",
        type=int,
        default=1,
        help="compilations per variant (each 20-60 s on 2 cores; default 1)",
    )
    ap.add_argument("--energy-calls", type=int, default=200, help="E+grad calls per repeat")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    p = jn.Params()
    state = jn.init_state(args.seed, args.n, args.box, p)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, state.particles.r.dtype), p)
    print(
        f"N={args.n}, L={args.box}, {args.hours} h = {args.hours * jn.PER_HOUR:g} time units, "
        f"float64, medians of {args.repeats} runs and {args.compile_repeats} compilations; "
        "ratios to the full model; "
        f"device {jax.devices()[0].device_kind}",
        flush=True,
    )
    rows = {}
    t_start = time.perf_counter()
    for name, mech in VARIANTS.items():
        rows[name] = measure(mech, state, params, args)
        print(f"  measured {name!r} ({time.perf_counter() - t_start:.0f} s so far)", flush=True)
    full = rows["full model"]
    print()
    print("| variant | compile s | × | run s | steps | events | ms/step | × | E+grad µs | × |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, r in rows.items():
        print(
            f"| {name} | {r['compile']:.1f} | {r['compile'] / full['compile']:.2f} | "
            f"{r['run']:.2f} | {r['steps']} | {r['events']} | {1e3 * r['step']:.2f} | "
            f"{r['step'] / full['step']:.2f} | {1e6 * r['egrad']:.0f} | "
            f"{r['egrad'] / full['egrad']:.2f} |"
        )
    print(f"\ntotal {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
