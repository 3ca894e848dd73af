"""Gradients of particle-model contraction rates: a pathwise + score-function estimator.

The particle model's events are discrete, so the expected contraction rate
R̄(θ) = E[rate(θ, ω)] is smooth in the parameters θ = log(F*, α, C) while a single sampled
rate is not. We estimate ∂R̄/∂θ with the likelihood-ratio decomposition

    ∂θ E[rate] = E[ ∂θ rate |events fixed ]  +  E[ (rate − b) ∂θ log P(events | θ) ],

* the **pathwise** term differentiates everything between events with the sampled event
  history held fixed (common random numbers): rest-length adaptation, anchor drift, the
  noise (reparametrised), the equilibrium solves (implicit differentiation) and the
  stress-free rest lengths of inserted links. It is computed in forward mode (``jacfwd``
  through the jitted event loop; ``lax.while_loop`` has no reverse mode);
* the **score** term corrects for the parameters changing the event probabilities.
  ``Counters.log_path`` accumulates log P of the sampled history (leap mode: Σ over
  windows and slots of log p or log(1 − p), p = 1 − exp(−Rτ); exact mode: Σ log R_chosen −
  ∫ R_total dt, with the waiting times treated as samples); its forward derivative is
  ∂θ log P. The baseline b is the leave-one-out ensemble mean (it keeps the estimator
  unbiased and removes most of the score term's variance).

The pathwise term alone is biased (it misses how F*, α and C change which links break);
the sum is unbiased for E[rate] up to the leap-window approximation, which both the model
and the finite-difference reference share. ``tests/test_particle_grad.py`` validates it
against ensemble central differences with common random numbers, and
``benchmarks/particle_gradient.py`` reports its bias and variance against the ensemble
size. This is the REINFORCE / likelihood-ratio construction (Glynn 1990); the relaxed
alternatives discussed in the issue (Rijal & Mehta's differentiable Gillespie, StochasticAD)
were not available offline and are not used.

The observable is the contraction rate of a free square patch of cells (no fixed band)
centred in a larger box: the patch width w(t) = sqrt(12 Var x) (equal to the side of a
uniform square), in µm, fitted by least squares against time in hours over a window;
the rate is −dw/dt (µm/h, positive when the patch contracts). This is the extent of one
aggregate along a kymograph line through its centre, the quantity users measure.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import (
    D0_UM,
    PER_HOUR,
    Mechanisms,
    Params,
    SimConfig,
    check_status,
    init_state,
    initial_carry,
    run_frames,
)
from .._errors import SimulationError
from ._data import DEFAULT_AGGREGATE

__all__ = [
    "FITTABLE",
    "PatchSetup",
    "GradientEstimate",
    "patch_state",
    "patch_width",
    "patch_rate",
    "window_weights",
    "rate_and_gradient",
    "rates_and_gradients",
    "finite_difference_gradient",
]

#: Parameters the estimator differentiates (in log space).
FITTABLE = ("F_star", "alpha", "C")


#: Exact mode's default step cap on the patch, time units. The paper's scheme freezes the
#: rest lengths' lengths and the rates over each waiting time. In a 400-cell layer that
#: time is about 1/60 unit, far below the rest-length relaxation time F*/(C d0 k) ≈ 1.2
#: units. A 36-cell patch waits about 9 times longer, and longer still at the start,
#: before the links are loaded. Measured over 16 paired seeds on the fit design's 8 rates
#: (docs/fitting.md, "Step size"): with no cap the rates are 12.9 % below those at a cap
#: of 0.0125 on average (up to 26 % for an onset rate); at caps of 0.1, 0.05 and 0.025,
#: 2.6, 0.7 and 0.2 % below. 0.025 costs 2.3 times the uncapped run.
PATCH_DT_CAP = 0.025


class PatchSetup(NamedTuple):
    """A free square patch of cells contracting on the substrate (static).

    Attributes:
        n: number of cells.
        patch: initial side of the patch, d0 (density n/patch², as the paper's 1/d0²).
            The defaults of ``n``, ``patch``, ``box`` and ``window_h`` are the shared
            :data:`~._data.DEFAULT_AGGREGATE` (60 µm, 0.5–2 h), which the continuum
            route's :class:`~._model.ContinuumSetup` uses too.
        box: side of the simulation box, d0; the patch is centred with room to move.
        hours: simulated time, h.
        window_h: (start, end) of the rate fit, h.
        leap_tau: leap window, time units. Default 0: exact mode, the paper's model (one
            event, then equilibrium). Leap τ = 0.5 costs about half as much but biases
            the fit design's rates by −6.5 % to +7.9 % against exact mode (z up to 9.6
            over 64 paired seeds; τ = 0.25 is worse, up to +20 %), more than their
            Fisher errors: ``benchmarks/particle_leap_bias.py``, ``docs/fitting.md``.
        mechanisms: switches (default: everything on except the fixed boundary band).
        dt_cap: largest step between equilibria, time units (``SimConfig.dt_cap``; a
            step cut by it has no event and refreshes the rates). ``None`` (default):
            :data:`PATCH_DT_CAP` = 0.025 in exact mode, none in leap mode (the window is
            the step); ``math.inf``: no cap, the paper's literal scheme (rest lengths
            and rates frozen over each waiting time), which on a 36-cell patch lowers
            the fit design's rates by 13 % on average against the converged limit
            (``benchmarks/particle_leap_bias.py --dt-cap``, docs/fitting.md).
    """

    # the shared default aggregate: a 60 µm patch at the paper's density, 0.5-2 h
    n: int = round((DEFAULT_AGGREGATE.width_um / D0_UM) ** 2)
    patch: float = DEFAULT_AGGREGATE.width_um / D0_UM
    box: float = DEFAULT_AGGREGATE.width_um / D0_UM + 6.0
    hours: float = max(2.0, DEFAULT_AGGREGATE.t1_h)
    window_h: tuple[float, float] = (DEFAULT_AGGREGATE.t0_h, DEFAULT_AGGREGATE.t1_h)
    leap_tau: float = 0.0
    mechanisms: Mechanisms = Mechanisms(fixed_boundary=False)
    dt_cap: float | None = None

    def step_cap(self) -> float | None:
        """The ``SimConfig.dt_cap`` this setup runs with (``None``: no cap)."""
        if self.dt_cap is None:
            return PATCH_DT_CAP if self.leap_tau == 0 else None
        if not self.dt_cap > 0:
            raise ValueError(f"PatchSetup.dt_cap={self.dt_cap} must be > 0, None or math.inf")
        return None if math.isinf(self.dt_cap) else float(self.dt_cap)

    def config(self) -> SimConfig:
        # a patch can compact far beyond the layer's density (measured: at F* = 7.9 F0 and
        # C = 0.62 the default 4 soft-core pairs per cell overflowed), so 8 pair slots
        return SimConfig(
            box=self.box,
            mechanisms=self.mechanisms,
            leap_tau=self.leap_tau,
            pair_capacity=8,
            dt_cap=self.step_cap(),
        )

    def n_frames(self) -> int:
        return int(round(self.hours * PER_HOUR)) + 1

    def with_patch(self, side: float, n: int | None = None) -> PatchSetup:
        """This setup with a patch of side ``side`` d0 and ``n`` cells (default: the
        paper's density 1/d0², at least 4), in a box 6 d0 wider: 3 d0 of free substrate
        on each side, room for the edge cells to move out while the patch compacts. The
        one place this rule lives (the CLI's ``--patch-size`` and a condition's
        ``width_um`` both use it)."""
        if n is None:
            n = max(4, int(round(side * side)))
        return self._replace(n=int(n), patch=float(side), box=float(side) + 6.0)


class GradientEstimate(NamedTuple):
    """Ensemble estimate of E[rate] and its gradient with respect to log θ.

    Attributes:
        names: the differentiated parameters (order of the gradient components).
        rate: ensemble mean contraction rate, µm/h.
        rate_se: its standard error.
        grad: (P,) estimate of ∂E[rate]/∂log θ (pathwise + score), µm/h.
        grad_se: (P,) standard errors (from the per-seed terms).
        pathwise: (P,) the pathwise term alone (biased: events held fixed).
        score: (P,) the score term alone.
        rates: (M,) per-seed rates; per_seed: (M, P) per-seed estimator terms.
        d_rate: (M, P) per-seed pathwise derivatives ∂rate/∂log θ (events fixed).
        d_log_p: (M, P) per-seed scores ∂log P(events)/∂log θ (mean zero in expectation).
    """

    names: tuple[str, ...]
    rate: float
    rate_se: float
    grad: np.ndarray
    grad_se: np.ndarray
    pathwise: np.ndarray
    score: np.ndarray
    rates: np.ndarray
    per_seed: np.ndarray
    d_rate: np.ndarray
    d_log_p: np.ndarray


def patch_state(seed: int, setup: PatchSetup, params: Params = Params()):
    """Initial state: a stress-free random packing of ``setup.n`` cells in a square of side
    ``setup.patch``, centred in the box (anchors at the initial positions)."""
    if setup.patch + 2.0 > setup.box:
        raise ValueError(
            f"PatchSetup.box={setup.box} must exceed patch + 2 d0 = {setup.patch + 2.0} so the "
            "patch is inside the neighbour grid; use a larger box"
        )
    s = init_state(seed, n=setup.n, box=setup.patch, params=params)
    shift = 0.5 * (setup.box - setup.patch)
    r = s.particles.r + shift
    fixed = jnp.zeros_like(s.particles.fixed)
    return s._replace(particles=s.particles._replace(r=r, r0=r, fixed=fixed))


def patch_width(r):
    """Patch width along x, sqrt(12 Var x), d0; r: (..., N, 2)."""
    x = r[..., 0]
    var = jnp.mean((x - jnp.mean(x, axis=-1, keepdims=True)) ** 2, axis=-1)
    return jnp.sqrt(12.0 * var)


def window_weights(t, window_h):
    """Weights a (F,) with −dw/dt = a · w for the least-squares slope over the window.

    The least-squares slope is linear in the widths, so rates of several windows (and
    their derivatives) follow from one width series.

    Args:
        t: (F,) frame times, time units.
        window_h: (start, end), h.
    """
    th = t / PER_HOUR
    sel = ((th >= window_h[0] - 1e-9) & (th <= window_h[1] + 1e-9)).astype(th.dtype)
    n = jnp.sum(sel)
    tm = jnp.sum(sel * th) / n
    return -sel * (th - tm) / jnp.sum(sel * (th - tm) ** 2)


def patch_rate(frames_r, t, window_h):
    """Contraction rate −dw/dt (µm/h) by least squares over the frames in the window.

    Args:
        frames_r: (F, N, 2) positions, d0.
        t: (F,) frame times, time units.
        window_h: (start, end), h.
    """
    return window_weights(t, window_h) @ (patch_width(frames_r) * D0_UM)


def _with(params: Params, names, z):
    return params._replace(**{k: jnp.exp(z[i]) for i, k in enumerate(names)})


def _compiled(setup: PatchSetup):
    return _compiled_widths(setup._replace(window_h=(0.0, setup.hours)))


@lru_cache(maxsize=4)
def _compiled_widths(setup: PatchSetup):
    """One compiled forward-mode pass per setup (the window is not part of it): the width
    series w (F,) in µm, log P, and their derivatives with respect to log θ of all of
    :data:`FITTABLE` (callers select components and windows), so that fits of different
    parameter subsets and windows and the finite-difference reference share one compile
    and, for one parameter set, one simulation."""
    config = setup.config()
    n_frames = setup.n_frames()

    def run(z, state, base):
        p = _with(base, FITTABLE, z)
        carry = initial_carry(state, p, config)
        carry, frames = run_frames(carry, p, config, n_frames, jnp.asarray(0, jnp.int32))
        w = patch_width(frames.r) * D0_UM
        return (w, carry.counters.log_path), (w, frames.t, carry)

    def grad(z, state, base):
        # forward mode: one primal pass carrying P tangents (jacfwd = vmap of jvp)
        (d_w, d_logp), (w, t, carry) = jax.jacfwd(run, has_aux=True)(z, state, base)
        return w, d_w, d_logp, t, carry

    return jax.jit(grad)


def _z(theta: dict, base: Params):
    """log θ of all FITTABLE names: the given values, the others from ``base``."""
    return jnp.log(jnp.asarray([float(theta.get(k, getattr(base, k))) for k in FITTABLE]))


def _check(carry, seed):
    try:
        check_status(carry)
    except SimulationError as e:
        raise SimulationError(f"seed {seed}: {e}") from None


def rate_and_gradient(
    theta: dict,
    seeds,
    setup: PatchSetup = PatchSetup(),
    base: Params = Params(),
) -> GradientEstimate:
    """Ensemble mean contraction rate and its gradient with respect to log θ.

    Args:
        theta: ``{name: value}`` of the differentiated parameters (a subset of
            :data:`FITTABLE`), in physical units (F* in F0, α and C per time unit).
        seeds: the ensemble (≥ 2 seeds; the leave-one-out baseline needs two).
        setup: the patch scene (its ``window_h`` is the rate window).
        base: the other parameters.

    Returns:
        :class:`GradientEstimate`.
    """
    return rates_and_gradients(theta, seeds, setup, base, [setup.window_h])[0]


class SeedTask(NamedTuple):
    """One seed of a gradient ensemble, as plain data that pickles to a Dask worker.

    Attributes:
        z: (len(FITTABLE),) log θ of every fittable name (NumPy, float64).
        seed: the patch seed.
        setup: the :class:`PatchSetup`.
        base: the other parameters (:class:`jaxnodule.Params`).
    """

    z: np.ndarray
    seed: int
    setup: PatchSetup
    base: Params


def run_seed_task(task: SeedTask):
    """One seed's width series and its forward-mode derivatives (what the estimator combines).

    Runs wherever the executor puts it; on a fresh worker it first enables float64 when
    ``z`` is float64, so the numbers are the in-process ones.

    Returns:
        ``(w, d_w, d_logp, t)`` as NumPy arrays: widths (F,) µm, their derivatives (F, P)
        and those of the path log-probability (P,) with respect to log θ of every
        fittable name, and the frame times (F,).

    Raises:
        SimulationError: the run stopped on a flag (named with the seed).
    """
    if np.asarray(task.z).dtype == np.float64:
        jax.config.update("jax_enable_x64", True)
    grad = _compiled(task.setup)
    st = patch_state(int(task.seed), task.setup, task.base)
    w, d_w, d_logp, t, carry = grad(jnp.asarray(task.z), st, task.base)
    _check(carry, task.seed)
    return np.asarray(w), np.asarray(d_w), np.asarray(d_logp), np.asarray(t)


def _per_seed(z, seeds, setup, base, executor):
    """``run_seed_task`` for every seed: here in a loop, or as tasks on ``executor``."""
    if executor is None or getattr(executor, "name", "") == "inprocess":
        return [run_seed_task(SeedTask(z, int(s), setup, base)) for s in seeds]
    # base travels as it is (jax arrays pickle), so a worker traces the in-process types
    tasks = [SeedTask(np.asarray(z), int(s), setup, base) for s in seeds]
    out = executor.map(
        run_seed_task, tasks, names=[f"gradient seed {s}" for s in seeds], quiet=True
    )
    lost = [r for r in out if isinstance(r, dict)]
    if lost:
        raise SimulationError(
            f"{len(lost)} of {len(out)} gradient seeds failed on the executor: "
            + "; ".join(f"{r['name']}: {r['error']}" for r in lost)
        )
    return out


def rates_and_gradients(
    theta: dict,
    seeds,
    setup: PatchSetup = PatchSetup(),
    base: Params = Params(),
    windows=((0.5, 2.0),),
    *,
    executor=None,
) -> list[GradientEstimate]:
    """:func:`rate_and_gradient` for several rate windows of the same simulations.

    One simulation per seed gives the width series; each window's rate and derivatives
    are linear in it (:func:`window_weights`), so extra windows cost nothing. Rates of
    different windows share their seeds and are correlated.

    Args:
        theta, seeds, setup, base: as :func:`rate_and_gradient`.
        windows: rate windows (t0_h, t1_h) within ``setup.hours``.
        executor: where the seeds run: ``None`` (a loop in this process) or an entered
            :class:`jaxnodule.DaskExecutor` (one task per seed, :func:`run_seed_task`).
            The estimate is the same either way.

    Returns:
        One :class:`GradientEstimate` per window, in order.
    """
    names = tuple(theta)
    bad = [k for k in names if k not in FITTABLE]
    if bad:
        raise ValueError(f"cannot differentiate {bad}; choose from {', '.join(FITTABLE)}")
    seeds = list(seeds)
    if len(seeds) < 2:
        raise ValueError(f"seeds={seeds}: the estimator needs at least 2 seeds (baseline)")
    for w in windows:
        if not (0 <= w[0] < w[1] <= setup.hours):
            raise ValueError(
                f"rate window {w} must satisfy 0 <= start < end <= {setup.hours} h "
                "(PatchSetup.hours)"
            )
    z = _z(theta, base)
    sel = np.asarray([FITTABLE.index(k) for k in names])
    ws, d_ws, d_logps = [], [], []
    runs = _per_seed(z, seeds, setup, base, executor)
    t = runs[0][3]  # the frame times: the same for every seed
    for w, d_w, d_logp, _ in runs:
        ws.append(w)
        d_ws.append(d_w[:, sel])
        d_logps.append(d_logp[sel])
    ws, d_ws, d_logps = np.asarray(ws), np.asarray(d_ws), np.asarray(d_logps)
    out = []
    m = len(seeds)
    for window in windows:
        a = np.asarray(window_weights(jnp.asarray(t), window))
        rates = ws @ a
        d_rates = np.einsum("f,sfp->sp", a, d_ws)
        baseline = (rates.sum() - rates) / (m - 1)  # leave-one-out: independent of seed i
        score_terms = (rates - baseline)[:, None] * d_logps
        per_seed = d_rates + score_terms
        out.append(
            GradientEstimate(
                names=names,
                rate=float(rates.mean()),
                rate_se=float(rates.std(ddof=1) / np.sqrt(m)),
                grad=per_seed.mean(0),
                grad_se=per_seed.std(0, ddof=1) / np.sqrt(m),
                pathwise=d_rates.mean(0),
                score=score_terms.mean(0),
                rates=rates,
                per_seed=per_seed,
                d_rate=d_rates,
                d_log_p=d_logps,
            )
        )
    return out


def finite_difference_gradient(
    theta: dict,
    seeds,
    setup: PatchSetup = PatchSetup(),
    base: Params = Params(),
    h: float = 0.1,
    per_seed: bool = False,
):
    """Central differences of the ensemble mean rate in log θ with common random numbers.

    Every seed runs at θ·e^{±h} for each parameter in turn, so the per-seed differences
    share their random numbers (CRN) and the ensemble mean difference estimates
    E[rate(θ e^h)] − E[rate(θ e^{−h})] with much less variance than independent runs.

    Returns:
        ``(grad, grad_se)``: (P,) arrays, µm/h per unit log θ; with ``per_seed=True`` the
        (len(seeds), P) per-seed differences instead (for Richardson extrapolation over
        two steps on the same seeds, ``benchmarks/particle_gradient_reference.py``).
    """
    names = tuple(theta)
    grad = _compiled(setup)  # its primal output is the plain width series (no extra compile)
    z = _z(theta, base)
    diffs = np.zeros((len(seeds), len(names)))
    for a, s in enumerate(seeds):
        st = patch_state(int(s), setup, base)
        for k, name in enumerate(names):
            e = jnp.zeros(len(FITTABLE)).at[FITTABLE.index(name)].set(h)
            wp, _, _, t, cp = grad(z + e, st, base)
            wm, _, _, _, cm = grad(z - e, st, base)
            _check(cp, s)
            _check(cm, s)
            wt = window_weights(t, setup.window_h)
            diffs[a, k] = float(wt @ (wp - wm)) / (2 * h)
    if per_seed:
        return diffs
    m = len(seeds)
    return diffs.mean(0), diffs.std(0, ddof=1) / np.sqrt(m)
