"""Plain NumPy/SciPy reference implementation of the jaxnodule model: the speed baseline.

This is the code a competent scientist would write in NumPy/SciPy in a day for the same
model and rules as the event loop of :mod:`jaxnodule` (``jaxnodule/_core/_loop.py``), and
it is what the JAX benchmarks compare against (run in the same session, on the same machine):

* energy (Hooke, bending, substrate, soft-core repulsion; fixed boundary band) and its
  hand-written analytic gradient, vectorised over links and repulsion pairs, scattered
  with ``np.bincount``;
* mechanical equilibrium after every step with ``scipy.optimize.minimize(method=
  "L-BFGS-B", jac=True)`` on the free degrees of freedom, warm-started from the previous
  state, asked for max |force|, |torque| <= 1e-8 (the JAX default ``NewtonCG.tol``),
  float64, ``ftol=0``. In float64 L-BFGS-B's energy line search stalls on round-off
  first: measured median residual 1.5e-7 over the first hour, 4e-7 over 16 h (max ~2e-6),
  i.e. the default baseline does *less* work than the JAX tolerance demands. With
  ``precise_energy=True`` (``--precise-energy``) the line search uses an
  extended-precision energy and reaches median ~8e-9 (max ~4e-8) at ~2.5x the cost per
  solve. Repulsion pairs come from ``scipy.spatial.cKDTree.query_pairs`` at the start of
  each solve, within d_core + a skin; if a particle moved more than half the skin during
  the solve the pairs are refreshed and the solve continues, so no overlap is missed;
* Voronoi neighbours from ``scipy.spatial.Delaunay`` on all positions after every
  equilibrium; insertion candidates are Delaunay edges shorter than d_max not yet linked;
* the same Gillespie rules (removal at A exp(F_t/F0), insertion at B (1 - d/d_max),
  waiting time Exp(1)/R cut at frame times), the same exact frozen-geometry rest-length
  adaptation plus noise sqrt(D dt) xi and floor ell_min, the same anchor drift, and the
  same frames (S = density_std, link count, cumulative event counts) every time unit.

The random numbers come from NumPy's PCG64, so a run is statistically, not bitwise, equal
to a JAX run. The initial state is taken from :func:`jaxnodule.init_state` (the only use
of JAX, once, before the clock starts) so both codes start from the identical layer.

Run:  python -m jaxnodule._bench._baseline_numpy --t-end 6        (1 h simulated)
      python -m jaxnodule._bench._baseline_numpy                  (default scene, 16 h = 96 units)
"""

from __future__ import annotations

import argparse
import math
import os
import time

# One BLAS thread: scipy >= 1.15's L-BFGS-B calls BLAS on tiny vectors, and on a shared
# machine OpenBLAS threads contending for the cores made each solve ~15x slower (measured:
# 158 ms instead of 11 ms per solve on 2 busy cores). Set here for script use, and again at
# run time by :func:`limit_blas_threads` in case NumPy/SciPy were imported earlier.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ._np_mechanics import (
    Timer,
    _logsumexp,
    adapt_rest_lengths,
    density_std,
    drift_anchors,
    energy,
    energy_and_grad,
    energy_longdouble,
    equilibrate,
    link_tension,
    repulsion_pairs,
)
from ._np_state import (
    PARAM_NAMES,
    SKIN,
    STALL_TOL,
    TOL,
    NPState,
    as_param_dict,
    delaunay_edges,
    initial_state,
    initial_state_numpy,
    limit_blas_threads,
)

# the baseline's whole API in one module, as before the split
__all__ = [
    "NPState",
    "PARAM_NAMES",
    "SKIN",
    "STALL_TOL",
    "TOL",
    "Timer",
    "_logsumexp",
    "adapt_rest_lengths",
    "as_param_dict",
    "delaunay_edges",
    "density_std",
    "drift_anchors",
    "energy",
    "energy_and_grad",
    "energy_longdouble",
    "equilibrate",
    "initial_state",
    "initial_state_numpy",
    "limit_blas_threads",
    "link_tension",
    "repulsion_pairs",
    "run_baseline",
    "format_table",
    "main",
]


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------


def run_baseline(
    seed=0,
    n=400,
    box=20.0,
    t_end=96.0,
    params=None,
    progress=False,
    state: NPState | None = None,
    save_every: float = 1.0,
    tol: float = TOL,
    precise_energy: bool = False,
    blas_threads: int | None = 1,
    init: str = "jax",
):
    """Run the event-driven model in plain NumPy/SciPy and time it.

    Args:
        seed: seed of the initial state (``jaxnodule.init_state``) and of NumPy's RNG.
        n, box: N particles in an L x L square.
        t_end: end time, units of 1/B (96 = 16 h).
        params: ``jaxnodule.Params``, a dict of overrides, or None (defaults).
        progress: print one line per frame.
        state: optional initial :class:`NPState` (default: see ``init``). A state at a
            frame time t > 0, such as the ``final`` of an earlier call, continues the run
            from there to ``t_end``; ``seed`` then seeds the continuation's random numbers
            (pass a new one per segment: the same seed repeats the same draws). Its first
            frame repeats the given state (re-equilibrated, one extra solve), and its
            counts start again at 0, so consecutive segments share their boundary frame.
        init: "jax" (:func:`initial_state`, from ``jaxnodule.init_state``, identical to
            the JAX run's start) or "numpy" (:func:`initial_state_numpy`, no compilation).
        save_every: frame interval, time units.
        tol: equilibrium tolerance on max |force|, |torque|.
        precise_energy: line search on the extended-precision energy (see
            :func:`equilibrate`).
        blas_threads: OpenBLAS threads during the run (None: leave as is).

    Returns:
        dict with ``frames`` (dict of arrays t, S, n_links, removals, insertions,
        refreshes, residual), ``final`` (NPState), ``links_initial`` and timing stats:
        wall_s, n_events, n_steps, events_per_s, solve_ms_mean, solve_ms_median,
        lbfgs_iter_mean, nfev_mean, eval_ms_mean, frac_energy_grad, delaunay_ms_per_step,
        delaunay_ms_per_event, frac_delaunay, max_residual, n_unconverged, ...
    """
    p = as_param_dict(params)
    if blas_threads is not None:
        limit_blas_threads(blas_threads)
    if state is not None:
        st = state.copy()
    elif init == "jax":
        st = initial_state(seed, n, box, params)
    elif init == "numpy":
        st = initial_state_numpy(seed, n, box, params)
    else:
        raise ValueError(f"init must be 'jax' or 'numpy', got {init!r}")
    rng = np.random.default_rng(seed)
    timer = Timer()
    solve_ms, solve_iters, solve_nfev, solve_res = [], [], [], []
    n_unconverged = n_restart = n_pair_refresh = 0
    max_res = 0.0
    t_delaunay = 0.0
    log_a, log_b = math.log(p["A"]), math.log(p["B"])
    links_initial = st.n_links

    def solve():
        nonlocal n_unconverged, n_restart, n_pair_refresh, max_res
        t0 = time.perf_counter()
        info = equilibrate(st, p, tol, timer, precise_energy=precise_energy)
        solve_ms.append(1e3 * (time.perf_counter() - t0))
        solve_iters.append(info["nit"])
        solve_nfev.append(info["nfev"])
        solve_res.append(info["residual"])
        n_unconverged += info["residual"] > STALL_TOL
        n_restart += info["restarts"]
        n_pair_refresh += info["refreshes"]
        max_res = max(max_res, info["residual"])
        return info["residual"]

    frames = {k: [] for k in "t S n_links removals insertions refreshes residual".split()}
    removals = insertions = refreshes = 0

    def save(residual):
        frames["t"].append(st.t)
        frames["S"].append(density_std(st.r, box))
        frames["n_links"].append(st.n_links)
        frames["removals"].append(removals)
        frames["insertions"].append(insertions)
        frames["refreshes"].append(refreshes)
        frames["residual"].append(residual)
        if progress:
            print(
                f"t={st.t:7.2f}  S={frames['S'][-1]:.3f}  links={st.n_links:5d}  "
                f"rem={removals:6d}  ins={insertions:6d}  "
                f"wall={time.perf_counter() - wall0:8.1f}s",
                flush=True,
            )

    n_frames = int(math.floor(t_end / save_every + 1e-9)) + 1
    # a state at a frame time t > 0 (the final state of an earlier call) continues from
    # the next frame, so that a run can be timed in segments (`jaxnodule bench`,
    # jaxnodule/_bench/_interleaved.py); the first frame is the given state, re-equilibrated
    k = int(round(st.t / save_every)) + 1
    if abs(st.t - (k - 1) * save_every) > 1e-9 * max(1.0, st.t):
        raise ValueError(
            f"run_baseline(state=...) starts at t = {st.t}, not a frame time (a multiple "
            f"of save_every = {save_every}); pass the final state of an earlier run"
        )
    if st.t > t_end + 1e-9:
        raise ValueError(
            f"run_baseline(t_end={t_end}) ends before its state's time t = {st.t}; pass "
            "a later t_end"
        )
    wall0 = time.perf_counter()
    residual = solve()  # initial equilibrium (as initial_carry)
    tension = link_tension(st, p)
    save(residual)
    while k < n_frames:
        t_frame = k * save_every
        # --- geometry: Delaunay neighbours at the current equilibrium ---
        t0 = time.perf_counter()
        edges = delaunay_edges(st.r)
        t_delaunay += time.perf_counter() - t0
        ev = st.r[edges[:, 1]] - st.r[edges[:, 0]]
        de = np.sqrt(np.einsum("ij,ij->i", ev, ev))
        keys_links = np.minimum(st.li, st.lj) * n + np.maximum(st.li, st.lj)
        keys_edges = edges[:, 0] * n + edges[:, 1]
        ok = (de < p["d_max"]) & ~np.isin(keys_edges, keys_links)
        cand, dc = edges[ok], de[ok]

        # --- rates (log space) ---
        log_rem = log_a + np.maximum(tension, 0.0) / p["F0"]
        log_ins = log_b + np.log1p(-dc / p["d_max"])
        all_log = np.concatenate([log_rem, log_ins])
        log_total = _logsumexp(all_log)
        tau = rng.exponential() * math.exp(-log_total) if np.isfinite(log_total) else np.inf
        dt_limit = t_frame - st.t
        event = tau < dt_limit
        dt = tau if event else dt_limit

        # --- deterministic parts over dt, geometry frozen ---
        dl = st.r[st.lj] - st.r[st.li]
        d_links = np.sqrt(np.einsum("ij,ij->i", dl, dl))
        ell = adapt_rest_lengths(st.ell, d_links, p, dt)
        ell = ell + math.sqrt(p["D"] * dt) * rng.standard_normal(ell.shape)
        st.ell = np.maximum(ell, p["ell_min"])
        drift_anchors(st, p, dt)

        # --- the event ---
        if event:
            prob = np.exp(all_log - log_total)
            choice = int(np.searchsorted(np.cumsum(prob), rng.uniform() * prob.sum()))
            choice = min(choice, all_log.size - 1)
            m = st.n_links
            if choice < m:
                keep = np.ones(m, bool)
                keep[choice] = False
                for f in ("li", "lj", "ell", "thi", "thj"):
                    setattr(st, f, getattr(st, f)[keep])
                removals += 1
            else:
                a, b = cand[choice - m]
                dv = st.r[b] - st.r[a]
                ang = math.atan2(dv[1], dv[0])
                st.li = np.append(st.li, a)
                st.lj = np.append(st.lj, b)
                st.ell = np.append(st.ell, math.hypot(dv[0], dv[1]))
                st.thi = np.append(st.thi, ang - st.phi[a])
                st.thj = np.append(st.thj, ang + math.pi - st.phi[b])
                insertions += 1
            st.t = st.t + dt
        else:
            refreshes += 1
            st.t = t_frame

        residual = solve()
        tension = link_tension(st, p)
        if not (np.all(np.isfinite(st.r)) and np.all(np.isfinite(tension))):
            raise FloatingPointError(f"non-finite state at t = {st.t}")
        if not event:
            save(residual)
            k += 1
    wall = time.perf_counter() - wall0

    n_events = removals + insertions
    n_steps = len(solve_ms) - 1
    solve_total = sum(solve_ms) / 1e3
    return dict(
        frames={k_: np.asarray(v) for k_, v in frames.items()},
        final=st,
        links_initial=links_initial,
        links_final=st.n_links,
        removals=removals,
        insertions=insertions,
        refreshes=refreshes,
        wall_s=wall,
        n_events=n_events,
        n_steps=n_steps,
        n_solves=len(solve_ms),
        events_per_s=n_events / wall,
        solve_ms_mean=float(np.mean(solve_ms)),
        solve_ms_median=float(np.median(solve_ms)),
        solve_s_total=solve_total,
        frac_solve=solve_total / wall,
        lbfgs_iter_mean=float(np.mean(solve_iters)),
        lbfgs_iter_median=float(np.median(solve_iters)),
        nfev_mean=float(np.mean(solve_nfev)),
        eval_ms_mean=1e3 * timer.t_eval / max(timer.n_eval, 1),
        n_eval=timer.n_eval,
        frac_energy_grad=timer.t_eval / wall,
        frac_energy_grad_of_solve=timer.t_eval / solve_total,
        delaunay_s_total=t_delaunay,
        delaunay_ms_per_step=1e3 * t_delaunay / max(n_steps, 1),
        delaunay_ms_per_event=1e3 * t_delaunay / max(n_events, 1),
        frac_delaunay=t_delaunay / wall,
        max_residual=max_res,
        median_residual=float(np.median(solve_res)),
        frac_residual_below_tol=float(np.mean(np.asarray(solve_res) <= tol)),
        final_residual=float(frames["residual"][-1]),
        n_unconverged=n_unconverged,
        n_lbfgs_restarts=n_restart,
        n_pair_refreshes=n_pair_refresh,
    )


def format_table(out: dict, args=None) -> str:
    rows = [
        (
            "scene",
            f"N={args.n} L={args.box} t_end={args.t_end} seed={args.seed} "
            f"precise_energy={args.precise_energy}"
            if args
            else "",
        ),
        ("wall time", f"{out['wall_s']:.2f} s"),
        (
            "events (removals + insertions)",
            f"{out['n_events']} ({out['removals']} + {out['insertions']})",
        ),
        ("steps (events + frame refreshes)", f"{out['n_steps']}"),
        ("events / s", f"{out['events_per_s']:.2f}"),
        ("equilibrium solve, mean", f"{out['solve_ms_mean']:.2f} ms"),
        ("equilibrium solve, median", f"{out['solve_ms_median']:.2f} ms"),
        (
            "L-BFGS iterations / solve, mean (median)",
            f"{out['lbfgs_iter_mean']:.1f} ({out['lbfgs_iter_median']:.0f})",
        ),
        ("energy+grad evaluations / solve, mean", f"{out['nfev_mean']:.1f}"),
        ("energy+grad evaluation, mean", f"{out['eval_ms_mean']:.3f} ms"),
        ("fraction of wall in energy+grad", f"{out['frac_energy_grad']:.3f}"),
        ("fraction of solve time in energy+grad", f"{out['frac_energy_grad_of_solve']:.3f}"),
        ("fraction of wall in solves", f"{out['frac_solve']:.3f}"),
        (
            "Delaunay per step (per event)",
            f"{out['delaunay_ms_per_step']:.3f} ms ({out['delaunay_ms_per_event']:.3f} ms)",
        ),
        ("fraction of wall in Delaunay", f"{out['frac_delaunay']:.3f}"),
        (
            "equilibrium residual max / median / last",
            f"{out['max_residual']:.2e} / {out['median_residual']:.2e} / "
            f"{out['final_residual']:.2e}",
        ),
        ("solves with residual <= 1e-8", f"{100 * out['frac_residual_below_tol']:.1f} %"),
        (
            f"solves > {STALL_TOL:g} / L-BFGS restarts / pair refreshes",
            f"{out['n_unconverged']} / {out['n_lbfgs_restarts']} / {out['n_pair_refreshes']}",
        ),
        ("links initial -> final", f"{out['links_initial']} -> {out['links_final']}"),
        ("S initial -> final", f"{out['frames']['S'][0]:.3f} -> {out['frames']['S'][-1]:.3f}"),
    ]
    w = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=96.0, help="end time, units of 1/B")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--box", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--progress", action="store_true", help="print one line per frame")
    ap.add_argument(
        "--precise-energy",
        action="store_true",
        help="line search on the extended-precision energy (reaches max |g| <= 1e-8)",
    )
    ap.add_argument(
        "--init",
        choices=("jax", "numpy"),
        default="jax",
        help="initial state from jaxnodule.init_state (default) or the NumPy rebuild",
    )
    args = ap.parse_args(argv)
    out = run_baseline(
        args.seed,
        args.n,
        args.box,
        args.t_end,
        progress=args.progress,
        precise_energy=args.precise_energy,
        init=args.init,
    )
    print(format_table(out, args))
    return out


if __name__ == "__main__":
    main()
