"""Per-call time of ``delaunay_pairs`` after compile (cell list vs brute force vs scipy).

Usage: ``python benchmarks/bench_geometry.py [--n 400 1600] [--repeat 50]``.
Configurations follow the paper's initial condition: density 1, minimum spacing 0.8,
``d_max = 2``; a second row compresses a central disc to half spacing.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxnodule.internal import (  # noqa: E402
    cell_grid,
    certified_delaunay_pairs,
    delaunay_mask,
    neighbor_list,
)


def rsa(n: int, box: float, dmin: float, rng: np.random.Generator) -> np.ndarray:
    """Random sequential adsorption with a cell grid (fast enough for N = 1600)."""
    pts = np.empty((n, 2))
    k = 0
    while k < n:
        cand = rng.uniform(0, box, (4096, 2))
        for p in cand:
            if k == 0 or np.min(np.sum((pts[:k] - p) ** 2, axis=1)) >= dmin**2:
                pts[k] = p
                k += 1
                if k == n:
                    break
    return pts


def compress(p: np.ndarray, centre, radius: float) -> np.ndarray:
    """Squeeze the disc of given radius to half size (cluster at half spacing)."""
    d = np.linalg.norm(p - centre, axis=1)
    inner = d < radius
    return np.concatenate([p[~inner & (d > radius / 2 + 0.4)], centre + (p[inner] - centre) / 2])


def timeit(fn, *args, repeat: int, **kw) -> float:
    """Mean seconds per call after a warm-up (compile) call."""
    jax.block_until_ready(fn(*args, **kw))
    t0 = time.perf_counter()
    for _ in range(repeat):
        jax.block_until_ready(fn(*args, **kw))
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[400, 1600])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--per-sector", type=int, default=3)
    args = ap.parse_args()
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(0)
    dmax = 2.0
    ps = args.per_sector
    # the certified kernel, whose per-call cost the event loop pays (docs/speed_accuracy.md)
    f_pairs = jax.jit(certified_delaunay_pairs, static_argnames=("per_sector", "capacity"))
    f_nl = jax.jit(neighbor_list, static_argnames=("per_sector",))
    f_mask = jax.jit(delaunay_mask)
    print(
        f"{'N':>5} {'config':>8} {'pairs(cells)':>13} {'build list':>11} {'mask/event':>11} "
        f"{'pairs(brute)':>13} {'scipy':>9}"
    )
    for n in args.n:
        box = float(np.sqrt(n))
        base = rsa(n, box, 0.8, rng)
        for name, p in (("uniform", base), ("cluster", compress(base, box / 2, box / 4))):
            # capacity: a 3x3 cell at half spacing holds ~40 particles
            grid = cell_grid((0, 0), (box, box), 1.5 * dmax, capacity=48)
            x = jnp.asarray(p)
            d = jnp.asarray(dmax)
            t_c = timeit(f_pairs, x, d, grid=grid, per_sector=ps, repeat=args.repeat)
            t_n = timeit(f_nl, x, grid, per_sector=ps, repeat=args.repeat)
            nbrs = f_nl(x, grid, per_sector=ps)
            t_m = timeit(f_mask, x, nbrs, d, repeat=args.repeat)
            t_b = timeit(f_pairs, x, d, grid=None, per_sector=ps, repeat=max(3, args.repeat // 10))
            t0 = time.perf_counter()
            for _ in range(args.repeat):
                Delaunay(p)
            t_s = (time.perf_counter() - t0) / args.repeat
            r = f_pairs(x, d, grid=grid, per_sector=ps)
            flag = " (flags!)" if bool(r.overflow) else ""
            print(
                f"{len(p):>5} {name:>8} {t_c * 1e3:>11.2f}ms {t_n * 1e3:>9.2f}ms "
                f"{t_m * 1e3:>9.2f}ms {t_b * 1e3:>11.2f}ms {t_s * 1e3:>7.2f}ms{flag}"
            )


if __name__ == "__main__":
    main()
