"""Statistical and exact checks of the stochastic rule set (DSMTS-style tolerances).

Tolerances: means and proportions are compared with Z-scores |Z| < 4 (a false alarm
probability of 6e-5 per check for a correct implementation); exact deterministic
solutions to 1e-9 relative.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import scipy_pairs

from jaxnodule import PER_HOUR, Mechanisms, Params, simulate
from jaxnodule.internal import Particles, SimConfig, SimulationError, State, make_links

Z = 4.0
QUIET = Mechanisms(
    bending=True,
    substrate=True,
    anchor_drift=False,
    rest_length_adaptation=False,
    noise=False,
    removal=False,
    insertion=False,
    fixed_boundary=True,
    repulsion=False,
)


def pair_state(
    dists, ells=None, linked=True, fixed_second=True, seed=0, spacing=5.0, capacity=None
):
    """Isolated pairs (i=2p, j=2p+1) on a jittered lattice, pair separation ``dists``.

    Lattice spacing 5 > d_max + max(d) + jitter: only pair partners can be Voronoi neighbours
    closer than d_max.
    """
    dists = np.asarray(dists, float)
    npair = dists.size
    side = int(np.ceil(np.sqrt(npair)))
    rng = np.random.default_rng(seed)
    a, b = np.divmod(np.arange(npair), side)
    centre = spacing * np.stack([a, b], 1) + 2.0 + rng.uniform(-0.3, 0.3, (npair, 2))
    r = np.empty((2 * npair, 2))
    r[0::2] = centre - np.stack([dists / 2, 0 * dists], 1)
    r[1::2] = centre + np.stack([dists / 2, 0 * dists], 1)
    box = spacing * side + 2.0
    rj = jnp.asarray(r)
    phi = jnp.zeros(2 * npair)
    i = np.arange(0, 2 * npair, 2)
    cap = capacity or npair + 8
    if linked:
        links, _ = make_links(rj, phi, i, i + 1, cap)
        if ells is not None:
            links = links._replace(ell=links.ell.at[:npair].set(jnp.asarray(ells, float)))
    else:
        links, _ = make_links(rj, phi, i[:0], i[:0], cap)
    fixed = np.ones(2 * npair, bool)
    if not fixed_second:
        fixed[1::2] = False
    particles = Particles(rj, phi, rj, phi, jnp.asarray(fixed))
    state = State(particles, links, jnp.zeros(()), jax.random.PRNGKey(seed), jnp.array(False))
    return state, box


LEAP = pytest.mark.parametrize("leap_tau", [0.0, 0.05], ids=["exact", "leap"])


@LEAP
def test_unloaded_link_lifetime_is_exponential_with_mean_one_over_A(leap_tau):
    # leap mode: survival over each window is exactly exp(−A τ), so the frame-time
    # survival is exp(−A t) for any τ dividing the frame interval
    n, a = 600, 0.5
    state, box = pair_state(np.ones(n))
    p = Params(A=a)
    cfg = SimConfig(
        box=box, mechanisms=QUIET._replace(removal=True), save_every=0.1, leap_tau=leap_tau
    )
    traj = simulate(p, state, t_end_h=16.0 / PER_HOUR, config=cfg)
    alive = traj.frames.active[:, :n].mean(axis=1)  # survival S(t)
    t = traj.frames.t
    assert np.all(traj.frames.tension == 0)  # links stay unloaded
    # mean = ∫S dt, E[T²] = 2∫ t S dt (trapezoid; the tail beyond t_end is e^{-8})
    mean = np.trapezoid(alive, t)
    m2 = 2 * np.trapezoid(t * alive, t)
    var = m2 - mean**2
    assert abs(mean - 1 / a) < Z * (1 / a) / np.sqrt(n)
    assert abs(var - 1 / a**2) < Z * np.sqrt(8 / n) / a**2
    # exponential shape: survival at 1/A and 2/A
    for tk, expect in ((1 / a, np.exp(-1)), (2 / a, np.exp(-2))):
        s = alive[np.argmin(np.abs(t - tk))]
        assert abs(s - expect) < Z * np.sqrt(expect * (1 - expect) / n)


def test_every_failing_check_sets_its_status_bit():
    """The step's status bits over all 32 combinations of its five checks, against the
    RESULTS flags: each failing check sets its bit whatever the others do (a geometry
    and a pair-list problem in the same step too: an XOR of the two would clear it)."""
    import itertools

    from jaxnodule import RESULTS
    from jaxnodule.internal import error_bits

    for over, geom, pairs, conv, fin in itertools.product([False, True], repeat=5):
        want = (
            (RESULTS.link_capacity if over else 0)
            | (RESULTS.geometry if geom or pairs else 0)
            | (RESULTS.equilibrium if not conv else 0)
            | (RESULTS.nonfinite if not fin else 0)
        )
        got = error_bits(
            overflow=jnp.array(over),
            geometry=jnp.array(geom),
            pairs=jnp.array(pairs),
            converged=jnp.array(conv),
            finite=jnp.array(fin),
        )
        assert got.dtype == jnp.int32 and int(got) == int(want), (over, geom, pairs, conv, fin)


def test_exact_mode_bookkeeping_one_event_per_step_and_the_path_likelihood():
    """Exact mode's contract, counted: every step either applies exactly one event or is
    cut at a frame time (refreshes = frames − 1: the first frame is saved without a step),
    and the path log-likelihood is Σ log R_chosen − ∫ R_total dt. With unloaded links on
    fixed pairs every rate is A, so log_path = n log A − ∫R dt, and ∫R dt = A Σ_l (time l
    was alive) is bracketed by the frames. Catches the leap update run in exact mode
    (several removals in one step: statistically close, since E[R τ] = 1, so the count
    tests pass it), a survival term (r_rem · r_ins) Δt, and a first frame that takes a
    step of zero length."""
    n, a = 200, 0.5
    state, box = pair_state(np.ones(n))
    p = Params(A=a)
    cfg = SimConfig(box=box, mechanisms=QUIET._replace(removal=True), save_every=0.5)
    traj = simulate(p, state, t_end_h=4.0 / PER_HOUR, config=cfg)
    c = traj.final.counters
    n_frames = traj.frames.t.size
    assert n_frames == 9 and int(c.removals) > 100
    assert int(c.refreshes) == n_frames - 1
    assert int(c.removals) + int(c.insertions) == int(c.solves) - 1 - int(c.refreshes)
    comp = float(c.removal_rate_integral)
    assert float(c.log_path) == pytest.approx(int(c.removals) * np.log(a) - comp, rel=1e-12)
    alive = np.asarray(traj.frames.active[:, :n], bool)  # (frames, links)
    t = np.asarray(traj.frames.t)
    last_alive = np.array([t[alive[:, l]].max() for l in range(n)])
    first_dead = np.array(
        [t[~alive[:, l]].min() if (~alive[:, l]).any() else t[-1] for l in range(n)]
    )
    assert a * last_alive.sum() <= comp <= a * first_dead.sum()


@LEAP
def test_removal_rate_under_constant_tension_is_bell_rule(leap_tau):
    groups = [0.0, 1.0, 2.0]  # F/F0
    per, a, t_end = 300, 0.2, 1.0
    p = Params(A=a)
    f = np.repeat(groups, per)
    ells = 1.0 - f / p.k  # k (d − ℓ) = F with d = 1
    state, box = pair_state(np.ones(f.size), ells=ells)
    mech = QUIET._replace(removal=True)
    cfg = SimConfig(box=box, mechanisms=mech, save_every=t_end, leap_tau=leap_tau)
    traj = simulate(p, state, t_end_h=t_end / PER_HOUR, config=cfg)
    np.testing.assert_allclose(traj.frames.tension[0, : f.size], f, atol=1e-12)
    gone = ~traj.frames.active[-1, : f.size]
    for g, force in enumerate(groups):
        frac = gone[g * per : (g + 1) * per].mean()
        expect = 1 - np.exp(-a * np.exp(force / p.F0) * t_end)
        assert abs(frac - expect) < Z * np.sqrt(expect * (1 - expect) / per), (force, frac)


@LEAP
def test_insertion_rate_follows_linear_distance_law(leap_tau):
    groups = [0.5, 1.0, 1.5, 2.5]  # the last is beyond d_max = 2
    per, t_end = 200, 0.5
    p = Params(B=1.0)
    d = np.repeat(groups, per)
    state, box = pair_state(d, linked=False, capacity=d.size + 8)
    mech = QUIET._replace(insertion=True)
    cfg = SimConfig(box=box, mechanisms=mech, save_every=t_end, leap_tau=leap_tau)
    traj = simulate(p, state, t_end_h=t_end / PER_HOUR, config=cfg)
    fr = traj.frames
    act = fr.active[-1]
    # which pairs got linked (links are created with i < j)
    linked_pair = np.zeros(d.size, bool)
    pairs = fr.link_i[-1][act] // 2
    assert np.all(fr.link_j[-1][act] == fr.link_i[-1][act] + 1)  # only partners link
    linked_pair[pairs] = True
    assert np.all(np.abs(fr.tension[-1][act]) < 1e-12)  # new links are stress-free
    for g, dist in enumerate(groups):
        frac = linked_pair[g * per : (g + 1) * per].mean()
        rate = max(p.B * (1 - dist / p.d_max), 0.0)
        expect = 1 - np.exp(-rate * t_end)
        if rate == 0:
            assert frac == 0.0
        else:
            assert abs(frac - expect) < Z * np.sqrt(expect * (1 - expect) / per), (dist, frac)


def test_rest_length_relaxes_to_target_tension_exactly():
    """Frozen geometry (both ends fixed): tension → F* at rate λ = C d0 k / F*."""
    p = Params(C=0.3, F_star=2.0)
    f0 = np.array([0.0, 0.5, 1.0, 4.0, -1.0])  # the last is compressed
    ells = 1.0 - f0 / p.k
    state, box = pair_state(np.ones(f0.size), ells=ells)
    cfg = SimConfig(box=box, mechanisms=QUIET._replace(rest_length_adaptation=True), save_every=0.5)
    traj = simulate(p, state, t_end_h=5.0 / PER_HOUR, config=cfg)
    t = traj.frames.t[:, None]
    lam = p.C * p.k / p.F_star
    # tensile links: exponential relaxation of the tension
    expect = p.F_star + (f0[None, :4] - p.F_star) * np.exp(-lam * t)
    np.testing.assert_allclose(traj.frames.tension[:, :4], expect, rtol=1e-9, atol=1e-12)
    # compressed link: ℓ shrinks at C d0 until tension-free (t1 = 0.1/C/10·k...), then relaxes
    t1 = (ells[4] - 1.0) / p.C
    f = np.where(
        t[:, 0] < t1,
        -p.k * (ells[4] - p.C * t[:, 0] - 1.0),
        p.F_star * (1 - np.exp(-lam * (t[:, 0] - t1))),
    )
    np.testing.assert_allclose(traj.frames.tension[:, 4], f, rtol=1e-9, atol=1e-12)
    # the paper's rate at t = 0 for the tensile links: dℓ/dt = C d0 (F_t − F*)/F*
    h = 1e-4
    short = simulate(p, state, t_end_h=h / PER_HOUR, config=cfg._replace(save_every=h))
    dl = -(short.frames.tension[1, :4] - short.frames.tension[0, :4]) / p.k / h
    np.testing.assert_allclose(dl, p.C * (f0[:4] - p.F_star) / p.F_star, rtol=1e-3)


def test_rest_length_noise_has_variance_D_t():
    n, d_noise, t_end = 1000, 0.01, 2.0
    p = Params(D=d_noise)
    state, box = pair_state(np.ones(n))
    cfg = SimConfig(box=box, mechanisms=QUIET._replace(noise=True), save_every=t_end, dt_cap=0.1)
    traj = simulate(p, state, t_end_h=t_end / PER_HOUR, config=cfg)
    dl = -(traj.frames.tension[-1, :n] - traj.frames.tension[0, :n]) / p.k
    var = d_noise * t_end
    assert abs(dl.mean()) < Z * np.sqrt(var / n)
    assert abs(dl.var() - var) < Z * var * np.sqrt(2 / n)


def test_anchor_drift_under_a_pulling_link():
    """A free particle pulled by a stretched link to a fixed one; anchors follow.

    In 1D (link along x, fixed end at 0, rest length ℓ): equilibrium x = (kℓ + k0 x0)/(k+k0)
    and eq. (alpha) gives dx0/dt = α k0 (x − x0) = α k0 k (ℓ − x0)/(k + k0).
    """
    p = Params(alpha=0.2)
    n = 20
    ell = 0.7
    state, box = pair_state(np.ones(n), ells=np.full(n, ell), fixed_second=False)
    cfg = SimConfig(
        box=box,
        mechanisms=QUIET._replace(anchor_drift=True),
        save_every=0.5,
        dt_cap=0.005,
    )
    traj = simulate(p, state, t_end_h=5.0 / PER_HOUR, config=cfg)
    x = traj.frames.r[:, 1::2, 0] - traj.frames.r[:, 0::2, 0]
    t = traj.frames.t[:, None]
    rate = p.alpha * p.k0 * p.k / (p.k + p.k0)
    x0 = ell + (1.0 - ell) * np.exp(-rate * t)  # anchor offset from the fixed partner
    x_expect = (p.k * ell + p.k0 * x0) / (p.k + p.k0)
    # frozen-geometry steps of 0.005 give O(rate * dt) = 0.2 % relative error
    np.testing.assert_allclose(x, np.broadcast_to(x_expect, x.shape), rtol=3e-3)


# The remodelling-layer tests share three configurations (N = 64, L = 8), so that each
# compiles once per test worker: a compiled event loop costs ~40 s here, a 2 h run ~2 s.
LAYER_EXACT = SimConfig(box=8.0, save_every=0.25)
LAYER_LEAP = SimConfig(box=8.0, save_every=0.5, leap_tau=0.5)
LAYER_LEAP_SMALL_TAU = SimConfig(box=8.0, save_every=0.25, leap_tau=0.05)


def paper_total_rates(frames, params, tau=0.0):
    """Total removal and insertion rate of every saved frame, from the paper's formulas alone.

    Removal, eqs. (link_removal), (fl): A exp(F^t/F0) per active link, F^t = max(F, 0) the
    frame's Hooke tension. Insertion, eq. (link_insert): B (1 − d/d_max) per unlinked
    Voronoi pair closer than d_max, the pairs from scipy's Delaunay triangulation of the
    frame's positions (not jaxnodule's geometry). With ``tau > 0`` (leap mode) each rate R
    becomes (1 − exp(−R τ))/τ: the window's firing probability per unit time.

    Returns:
        (F,) removal and (F,) insertion totals, units of B.
    """
    g = (lambda x: x) if tau == 0 else (lambda x: -np.expm1(-x * tau) / tau)
    rem, ins = [], []
    for k in range(len(frames.t)):
        act = np.asarray(frames.active[k])
        f = np.asarray(frames.tension[k])[act]
        rem.append(g(params.A * np.exp(np.maximum(f, 0.0) / params.F0)).sum())
        r = np.asarray(frames.r[k])
        linked = {
            tuple(sorted(e))
            for e in zip(
                np.asarray(frames.link_i[k])[act].tolist(),
                np.asarray(frames.link_j[k])[act].tolist(),
                strict=True,
            )
        }
        pairs = map(tuple, scipy_pairs(r, params.d_max).tolist())
        e = np.array([x for x in pairs if x not in linked], int).reshape(-1, 2)
        d = np.linalg.norm(r[e[:, 0]] - r[e[:, 1]], axis=1)
        ins.append(g(params.B * (1.0 - d / params.d_max)).sum())
    return np.array(rem), np.array(ins)


@pytest.mark.parametrize("cfg", [LAYER_EXACT, LAYER_LEAP], ids=["exact", "leap"])
def test_event_counts_follow_the_paper_rates_in_a_remodelling_layer(cfg):
    """A whole layer remodelling for 2 h: counts against ∫R dt written from the paper.

    The expected count Λ is computed by :func:`paper_total_rates` from the saved frames
    (tensions, positions, links), independently of the code's rate kernels. Two checks:

    * the code's own compensator (``Counters.*_rate_integral``, built from its kernels)
      equals Λ: exactly in leap mode (frames sit at the window starts, where its rates are
      frozen), to 3 % in exact mode (Λ is a trapezoid over 0.25-unit frames, ~1 event each;
      measured 0.8 % and 0.2 %). Mutant it catches: Bell's exp(F/F0) with F0 doubled in
      `log_removal_rates` (run once: the leap case fails). On the correct run's frames
      that mutant's rate integral is 0.46 Λ, and a threshold exp((F − F*)/F0) gives 0.24 Λ.
    * the event counts are Poisson around Λ, |N − Λ| < Z √Λ + the trapezoid's error bound
      (half the left–right Riemann spread); leap mode's Bernoulli variance is smaller, so
      the bound is conservative there.
    """
    from jaxnodule import init_state

    p = Params(A=1 / 30)  # more removals per unit time in a short test
    leap_tau = cfg.leap_tau
    state = init_state(1, n=64, box=8.0, params=p)
    traj = simulate(p, state, t_end_h=2.0, config=cfg)
    fr, c = traj.frames, traj.final.counters
    t = np.asarray(fr.t)
    dt = np.diff(t)
    rem, ins = paper_total_rates(fr, p, tau=leap_tau)
    for rate, counts, code in (
        (rem, fr.removals, c.removal_rate_integral),
        (ins, fr.insertions, c.insertion_rate_integral),
    ):
        left, right = np.sum(rate[:-1] * dt), np.sum(rate[1:] * dt)
        if leap_tau:
            lam, err = left, 0.0  # rates frozen over each window [t_k, t_k + τ)
            np.testing.assert_allclose(float(code), lam, rtol=1e-9)
        else:
            lam, err = np.trapezoid(rate, t), abs(right - left) / 2
            np.testing.assert_allclose(float(code), lam, rtol=0.03)
        n_events = int(counts[-1] - counts[0])
        assert lam > 100
        assert abs(n_events - lam) < Z * np.sqrt(lam) + err, (n_events, lam, err)


@pytest.mark.parametrize("cfg", [LAYER_EXACT, LAYER_LEAP], ids=["exact", "leap"])
def test_same_seed_same_trajectory_bit_for_bit(cfg):
    from jaxnodule import init_state

    p = Params()
    runs = [
        simulate(p, init_state(5, n=64, box=8.0, params=p), t_end_h=1.0, config=cfg)
        for _ in range(2)
    ]
    for name in runs[0].frames._fields:
        np.testing.assert_array_equal(getattr(runs[0].frames, name), getattr(runs[1].frames, name))
    other = simulate(p, init_state(6, n=64, box=8.0, params=p), t_end_h=1.0, config=cfg)
    assert not np.array_equal(other.frames.r, runs[0].frames.r)


def test_interleaved_timing_keeps_both_trajectories_whole():
    # Here, not in test_baseline_numpy.py, to share LAYER_EXACT's compiled loop and its
    # scene with the remodelling-layer test above. `jaxnodule bench` times exact mode
    # chunk by chunk and runs the baseline's same hours between the chunks
    # (jaxnodule/_bench/_interleaved.py). Timing must not change what is timed. Catches:
    # a chunking that changes exact mode's trajectory (the carry not handed on), segment
    # events counted cumulatively instead of per segment, and a baseline that restarts
    # from the initial state every segment (its segment k then simulates k segments'
    # worth: measured 366 events against exact mode's 146 in the third segment).
    from jaxnodule import init_state
    from jaxnodule.internal import time_interleaved

    p, cfg = Params(A=1 / 30), LAYER_EXACT
    state = init_state(1, n=64, box=8.0, params=p)
    seg_h = 16 * cfg.save_every / 6  # 16 frames: simulate's default chunk, one compile
    hours = 48 * cfg.save_every / 6  # frame 0 alone (the loop's first call), then 3 x 16
    out = time_interleaved(p, state, cfg, hours=hours, segment_h=seg_h, seed=1)
    ref = simulate(p, state, t_end_h=hours, config=cfg)
    tr = out["trajectory"]
    np.testing.assert_array_equal(tr.frames.t, ref.frames.t)
    np.testing.assert_array_equal(tr.frames.S, ref.frames.S)
    np.testing.assert_array_equal(tr.final.state.particles.r, ref.final.state.particles.r)
    segs = out["segments"]
    np.testing.assert_allclose([s["t_end_h"] for s in segs], np.array([0, 16, 32, 48]) / 24)
    c = ref.final.counters
    assert out["jax_events"] == int(c.removals + c.insertions)
    assert [s["jax_events"] for s in segs] == list(
        np.diff(np.r_[0, (ref.frames.removals + ref.frames.insertions)[[0, 16, 32, 48]]])
    )
    # the baseline: the same process, another sample. A segment has ~100-150 events; a
    # ratio outside [0.5, 2] is > 5 Poisson s.d. away for either count.
    assert segs[0]["jax_events"] == segs[0]["baseline_events"] == 0
    for s in segs[1:]:
        assert s["jax_events"] >= 20
        assert 0.5 < s["baseline_events"] / s["jax_events"] < 2.0, s
    assert out["baseline_s"] == pytest.approx(sum(s["baseline_s"] for s in segs))
    assert out["total_ratio"] == pytest.approx(out["baseline_s"] / out["jax_s"])
    with pytest.raises(ValueError, match="leap_tau"):
        time_interleaved(p, state, cfg._replace(leap_tau=0.5), hours=hours, segment_h=seg_h, seed=1)
    with pytest.raises(ValueError, match="whole number of frames"):
        time_interleaved(p, state, cfg, hours=hours, segment_h=0.05, seed=1)


def test_link_capacity_overflow_raises_a_clear_error():
    n = 50
    state, box = pair_state(np.ones(n), linked=False, capacity=3)
    cfg = SimConfig(box=box, mechanisms=QUIET._replace(insertion=True), save_every=5.0)
    with pytest.raises(SimulationError, match="link table is full.*capacity"):
        simulate(Params(), state, t_end_h=5.0 / PER_HOUR, config=cfg)
    # nothing was dropped: the run stopped with exactly the capacity used
    traj = simulate(Params(), state, t_end_h=5.0 / PER_HOUR, config=cfg, throw=False)
    assert int(traj.final.status.error) & 1
    assert int(traj.final.counters.insertions) == 3


def test_leap_overflow_stops_before_the_window_and_keeps_a_valid_state():
    n = 50
    state, box = pair_state(np.ones(n), linked=False, capacity=3)
    cfg = SimConfig(
        box=box, mechanisms=QUIET._replace(insertion=True), save_every=5.0, leap_tau=0.5
    )
    with pytest.raises(SimulationError, match="link table is full.*capacity"):
        simulate(Params(), state, t_end_h=5.0 / PER_HOUR, config=cfg)
    traj = simulate(Params(), state, t_end_h=5.0 / PER_HOUR, config=cfg, throw=False)
    fin = traj.final
    assert int(fin.status.error) & 1
    # the overflowing window was not applied: no partial set of insertions survives
    n_active = int(np.sum(np.asarray(fin.state.links.active)))
    assert n_active == int(fin.counters.insertions) <= 3


def welch(a, b):
    """Welch's t statistic and its Welch–Satterthwaite degrees of freedom."""
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / np.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return t, dof


def test_leap_mode_matches_exact_mode_statistically_at_small_tau():
    """τ → 0: leap mode's removals, insertions, link count and S match exact mode's.

    Each mode runs its own 8 independent layers (seeds 0–7 and 100–107: no shared initial
    state), 2 h at A = 1/30. Each of the four observables is compared by Welch's t-test on
    the per-seed values (sample variances only, Welch–Satterthwaite degrees of freedom), at
    a two-sided false-alarm rate of 1e-4 per check (t < 5.5 at the ~12 degrees of freedom
    seen). S is the coarse-grained density standard deviation of the final frame.

    Measured (seed mean ± sd): removals 211 ± 11 exact against 219 ± 7 leap, insertions
    157 ± 10 against 167 ± 11, S 1.61 ± 0.44 against 1.23 ± 0.25 (|t| ≤ 2.1). So a leap
    mode whose counts are biased by more than ~12 % (26 removals) fails.
    """
    from scipy import stats

    from jaxnodule import init_state

    p = Params(A=1 / 30)
    runs = {0.0: (LAYER_EXACT, range(8)), 0.05: (LAYER_LEAP_SMALL_TAU, range(100, 108))}
    res = {}
    for tau, (cfg, seeds) in runs.items():
        rows = []
        for seed in seeds:
            tr = simulate(p, init_state(seed, n=64, box=8.0, params=p), t_end_h=2.0, config=cfg)
            c = tr.final.counters
            rows.append(
                (int(c.removals), int(c.insertions), tr.frames.n_links[-1], tr.frames.S[-1])
            )
        res[tau] = dict(
            zip(("removals", "insertions", "links", "S"), np.array(rows, float).T, strict=True)
        )
    for name in res[0.0]:
        t, dof = welch(res[0.0][name], res[0.05][name])
        assert abs(t) < stats.t.ppf(1 - 5e-5, dof), (name, t, dof, res)
    assert res[0.0]["removals"].mean() > 100  # enough events for the counts to mean something
