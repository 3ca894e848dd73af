"""The particle-route gradient estimator (jaxnodule/_fit/_particle_grad.py).

Checks, on a tiny free patch (N = 36 cells, 6 × 6 d0, 1.5 h, leap τ = 0.5):

* with link removal and insertion off the model is deterministic given its noise, so the
  pathwise forward derivative must equal per-seed central differences (no statistics);
* the score identity E[∂θ log P(events)] = 0, a DSMTS-style mean check over seeds;
* the estimator (pathwise + score) agrees with one large fixed reference (Richardson-
  extrapolated central differences with common random numbers over 512 other seeds)
  within the combined standard errors, while the pathwise term alone fails that check:
  it is biased for the event-driven model.
"""

import math

import numpy as np
import pytest

from jaxnodule import Mechanisms, Params
from jaxnodule.internal import (
    PatchSetup,
    finite_difference_gradient,
    patch_rate,
    patch_state,
    patch_width,
    rate_and_gradient,
    rates_and_gradients,
    window_weights,
)

SETUP = PatchSetup(n=36, patch=6.0, box=12.0, hours=1.5, window_h=(0.5, 1.5), leap_tau=0.5)
THETA = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6}
Z = 4.0  # |Z| bound of the statistical checks (two-sided p ≈ 6e-5 each)


def test_width_and_rate_of_a_shrinking_uniform_square():
    import jax.numpy as jnp

    g = (np.arange(10) + 0.5) / 10
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    # a uniform grid of side s has Var x = s²(1 − 1/n²)/12 with n = 10 points per row
    w = float(patch_width(jnp.asarray(xy * 4.0)))
    assert w == pytest.approx(4.0 * np.sqrt(1 - 1 / 100), rel=1e-12)
    t = np.arange(13.0)  # time units (10 min)
    scale = 1.0 - 0.01 * t  # side shrinks by 1 % of 4 d0 per unit = 0.4 µm... per 10 min
    frames = jnp.asarray(xy[None] * 4.0 * scale[:, None, None])
    rate = float(patch_rate(frames, jnp.asarray(t), (0.0, 2.0)))
    # dw/dt = −0.04 d0 per unit × sqrt(1 − 1/n²) = −0.4 µm / 10 min = −2.4 µm/h
    assert rate == pytest.approx(2.4 * np.sqrt(1 - 1 / 100), rel=1e-10)
    # the slope is linear in w: a quadratic w(t) = 1 + 3 t_h − 2 t_h² has slope 3 − 2(t0+t1)
    # over any window [t0, t1] of equally spaced frames (they sit symmetric about its centre)
    th = t / 6.0
    wq = jnp.asarray(1 + 3 * th - 2 * th**2)
    for t0, t1 in [(0.0, 0.5), (0.5, 2.0), (0.0, 2.0)]:
        a = window_weights(jnp.asarray(t), (t0, t1))
        assert float(a @ wq) == pytest.approx(-(3 - 2 * (t0 + t1)), rel=1e-10)


class _PicklingExecutor:
    """Runs tasks here, but sends each item and result through pickle, as Dask does."""

    name = "pickling"
    client = "here"  # already "entered"

    def map(self, fn, items, *, names=None, quiet=False):
        import pickle

        fn = pickle.loads(pickle.dumps(fn))  # a module-level function, by reference
        return [pickle.loads(pickle.dumps(fn(pickle.loads(pickle.dumps(x))))) for x in items]


def test_estimate_on_an_executor_is_the_in_process_estimate():
    """The seed ensemble as one task per seed (the path a DaskExecutor takes) gives the
    in-process estimate bit for bit, for two windows; catches seeds reordered or dropped,
    a task that loses base parameters or float64 on the way, windows mixed up."""
    seeds = [3, 1, 2]
    windows = [(0.5, 1.5), (0.0, 1.0)]
    base = Params(k0=0.5)
    here = rates_and_gradients(THETA, seeds, SETUP, base, windows)
    there = rates_and_gradients(THETA, seeds, SETUP, base, windows, executor=_PicklingExecutor())
    for a, b in zip(here, there, strict=True):
        np.testing.assert_array_equal(a.rates, b.rates)
        np.testing.assert_array_equal(a.per_seed, b.per_seed)
        assert a.rate == b.rate
    assert here[0].rate != here[1].rate


def test_patch_state_is_centred_and_free():
    s = patch_state(0, SETUP)
    r = np.asarray(s.particles.r)
    assert r.min() >= 3.0 - 1e-9 and r.max() <= 9.0 + 1e-9
    np.testing.assert_array_equal(np.asarray(s.particles.r0), r)
    assert not np.asarray(s.particles.fixed).any()
    with pytest.raises(ValueError, match="box"):
        patch_state(0, SETUP._replace(box=7.0))


def test_pathwise_derivative_equals_finite_differences_without_events():
    setup = SETUP._replace(
        mechanisms=Mechanisms(fixed_boundary=False, removal=False, insertion=False)
    )
    seeds = [0, 1]
    est = rate_and_gradient(THETA, seeds, setup)
    # no events: the score is exactly zero and the estimator is the pathwise derivative
    np.testing.assert_array_equal(est.score, 0.0)
    fd, _ = finite_difference_gradient(THETA, seeds, setup, h=1e-4)
    np.testing.assert_allclose(est.grad, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    # the patch contracts, faster for larger F* and α
    assert est.rate > 0
    assert est.grad[0] > 0 and est.grad[1] > 0


# The same reference in exact mode (leap_tau = 0), 384 seeds 30000-30383:
# `python benchmarks/particle_gradient_reference.py --leap-tau 0 --seeds 384
# --first-seed 30000 --out docs/results/particle_gradient_reference_exact.json`
# (2026-12-24). D(0.1) = 8.66, 7.90, 4.76 and D(0.2) = 8.50, 7.95, 4.54 agree within
# their errors. It differs from the leap reference below by +1.23, +0.23, +1.32.
REF_GRAD_EXACT = np.array([8.717, 7.877, 4.825])
REF_SE_EXACT = np.array([0.194, 0.151, 0.204])


def test_exact_mode_estimator_is_finite_unbiased_and_its_score_has_mean_zero():
    """Exact mode (one event, then equilibrium; leap_tau = 0, the fit's default):

    * the score ∂θ[Σ log R_chosen − ∫R_total dt] is finite on every seed: before the fix
      every exact-mode score was NaN (the tangent of logsumexp over a patch's empty
      insertion-candidate list);
    * it has mean zero (|Z| < 4 for each parameter over 32 seeds);
    * the estimator agrees with the exact-mode reference :data:`REF_GRAD_EXACT` within
      |Z| < 4 of the combined standard error.
    """
    setup = SETUP._replace(leap_tau=0.0, dt_cap=math.inf)  # the reference's: no cap
    seeds = list(range(900, 932))
    est = rate_and_gradient(THETA, seeds, setup)
    sc = est.d_log_p
    assert np.all(np.isfinite(sc)) and np.all(np.isfinite(est.d_rate)), sc
    assert np.all(sc.std(0) > 0)
    z = sc.mean(0) / (sc.std(0, ddof=1) / np.sqrt(len(seeds)))
    assert np.all(np.abs(z) < Z), z
    z = (est.grad - REF_GRAD_EXACT) / np.sqrt(est.grad_se**2 + REF_SE_EXACT**2)
    assert np.all(np.abs(z) < Z), (est.grad, est.grad_se, z)


# One large fixed reference for ∂E[rate]/∂log(F*, α, C) at THETA on SETUP (µm/h):
# Richardson-extrapolated CRN central differences, (4 D(0.1) − D(0.2))/3, over 512 seeds
# (20000-20511, disjoint from the estimator's seeds here), from
# `python benchmarks/particle_gradient_reference.py --seeds 512` (2026-12-18,
# docs/results/particle_gradient_reference.json). D(0.1) and D(0.2) agreed within their
# errors (7.48/7.44, 7.62/7.54, 3.53/3.59), so the truncation error is below the noise.
# A property of the model, not of a random stream: regenerate it when the model changes.
REF_GRAD = np.array([7.489, 7.643, 3.508])
REF_SE = np.array([0.109, 0.083, 0.115])


@pytest.mark.slow
def test_estimator_matches_a_large_fixed_reference_and_the_pathwise_term_alone_does_not():
    """The estimator (pathwise + score) against :data:`REF_GRAD`, on 32 other seeds.

    * score identity E[∂ log P] = 0 for each parameter (mean check, |Z| < 4);
    * the full estimator agrees with the reference: |Z| < 4 in every component, Z over
      the combined standard error (measured: Z = −1.06, −1.76, −1.08);
    * the pathwise term alone, the known-biased estimator that misses how θ changes
      which links break, fails the same check (measured: Z = +5.97, −6.11, +3.89). The
      old test compared with noisier differences over the estimator's own 16 seeds. At
      16 seeds, against this reference, the pathwise term's largest |Z| is 4.8: too close
      to the bound, hence 32.
    """
    seeds = list(range(32))
    est = rate_and_gradient(THETA, seeds, SETUP)
    sc = est.d_log_p
    z_score = sc.mean(0) / (sc.std(0, ddof=1) / np.sqrt(len(seeds)))
    assert np.all(np.abs(z_score) < Z), z_score
    assert np.all(sc.std(0) > 0)  # the events do depend on every parameter
    z = (est.grad - REF_GRAD) / np.sqrt(est.grad_se**2 + REF_SE**2)
    assert np.all(np.abs(z) < Z), (est.grad, est.grad_se, z)
    path = est.d_rate
    path_se = path.std(0, ddof=1) / np.sqrt(len(seeds))
    z_path = (path.mean(0) - REF_GRAD) / np.sqrt(path_se**2 + REF_SE**2)
    assert np.max(np.abs(z_path)) > Z, z_path


def test_particle_route_fit_moves_a_far_start_toward_the_truth():
    from jaxnodule.internal import FitError, fit, fit_particle, particle_rates, rate_data

    seeds = range(4)
    proto = rate_data(["control"], [1.0], [1.0])
    y, _, _ = particle_rates({"F_star": 2.0}, proto, setup=SETUP, seeds=seeds)
    data = rate_data(["control"], [float(y[0])], [0.05 * float(y[0])])
    res = fit(
        data,
        route="particle",
        fit="F_star",
        init={"F_star": 4.0},
        setup=SETUP,
        steps=8,
        lr=0.15,
        optimizer="adam",
        progress=False,
    )
    assert res.route == "particle" and res.names == ("F_star",)
    # the same seeds generated the data: the loss has its minimum near F* = 2, and eight
    # Adam steps of 0.15 in log F* halve the initial log-distance of log 2 = 0.69
    assert abs(np.log(res.values["F_star"] / 2.0)) < 0.35, res.path
    assert res.loss_history[-1] < res.loss_history[0]
    assert np.isfinite(res.stderr["F_star"]) and res.stderr["F_star"] > 0
    # Levenberg-Marquardt (the default) from a factor 3 away on the data's own 4 seeds:
    # the sample objective is then exactly 0 at F* = 2, and Gauss-Newton steps reach it
    lm = fit_particle(
        data,
        fit="F_star",
        init={"F_star": 6.0},
        setup=SETUP,
        n_seeds=4,
        steps=6,
        progress=False,
    )
    assert abs(np.log(lm.values["F_star"] / 2.0)) < 0.05, lm.path
    assert min(lm.loss_history) == pytest.approx(lm.chi2 / 2)
    # the convergence flag: LM sits at the exact minimum of its sample objective; a
    # single evaluation at the start, a factor 3 away, has not converged (a flag that is
    # always True fails)
    assert lm.converged, lm.message
    # the errors' Jacobian comes from 4·n_seeds = 16 seeds (the fit's 4, then 12 further
    # ones, in one ensemble) where the LM ended. Written out from its definition, the
    # Fisher error of log F* is sqrt(σ² + s²)/|ĝ| with s the fit's own 4-seed error and ĝ
    # the 16-seed mean; the sandwich with one condition is sqrt(σ² + v/4)/|ĝ|, v the
    # 16 seeds' rate variance (catches the fit's 4-seed ĝ kept in the errors, overlapping
    # seeds, s taken from the larger ensemble, or Σ's 1/S missing)
    assert lm.jacobian_seeds == tuple(range(16)) and lm.jacobian_grads.shape == (1, 16, 1)
    est16 = rate_and_gradient(lm.jacobian_at, range(16), SETUP)
    assert lm.jacobian[0, 0] == pytest.approx(est16.grad[0], rel=1e-10)
    sig = 0.05 * float(y[0])
    g16 = abs(est16.grad[0])
    eff = np.hypot(sig, lm.prediction_se[0])
    assert lm.stderr_log_fisher["F_star"] == pytest.approx(eff / g16, rel=1e-10)
    v16 = np.var(est16.rates, ddof=1)
    assert lm.stderr_log["F_star"] == pytest.approx(np.sqrt(sig**2 + v16 / 4) / g16, rel=1e-10)
    # the final Gauss-Newton step is one more evaluation, kept only if it lowers χ²
    assert len(lm.loss_history) == 7
    assert lm.polished == (lm.loss_history[-1] < min(lm.loss_history[:-1]))
    start = fit_particle(
        data,
        fit="F_star",
        init={"F_star": 6.0},
        setup=SETUP,
        n_seeds=4,
        steps=1,
        progress=False,
        jacobian_seeds=4,
        polish=False,
    )
    assert not start.converged, start.message
    # χ² weights each condition by 1/(σ² + s²), s the model's Monte-Carlo error
    sig = np.sqrt(0.05**2 * float(y[0]) ** 2 + lm.prediction_se[0] ** 2)
    assert lm.residuals[0] == pytest.approx((lm.predictions[0] - data.rate[0]) / sig)
    # a fitted name that every condition overrides is not identified: infinite error, not 0
    fixed_alpha = rate_data(["control"], [float(y[0])], [0.05 * float(y[0])], [{"alpha": 0.1}])
    both = fit_particle(
        fixed_alpha,
        fit=("F_star", "alpha"),
        setup=SETUP,
        n_seeds=4,
        steps=2,
        progress=False,
        jacobian_seeds=4,
    )
    assert np.isinf(both.stderr["alpha"]) and np.isfinite(both.stderr["F_star"])
    # ... and no bootstrap interval either, while the identified F* gets a finite one
    assert both.ci95_bootstrap["alpha"] == (0.0, np.inf) and both.ci95["alpha"][1] == np.inf
    lo, hi = both.ci95_bootstrap["F_star"]
    assert 0 < lo < both.values["F_star"] < hi < np.inf
    # the seed bootstrap beside the Fisher interval: both bracket the fit; the bootstrap
    # spread matches the Fisher error within a factor 2 on this 1-parameter fit (the
    # Jacobian's noise over 4 seeds can widen it, nothing should shrink it by half)
    assert lm.n_bootstrap == 2000
    for ci in (lm.ci95["F_star"], lm.ci95_bootstrap["F_star"]):
        assert ci[0] < lm.values["F_star"] < ci[1]
    ratio = lm.stderr_log_bootstrap["F_star"] / lm.stderr_log["F_star"]
    assert 0.5 < ratio < 2.0, ratio
    # conditions differing only in their window share the simulations: the same numbers
    # as separate estimates with each window
    two = rate_data(
        ["early", "late"],
        [1.0, 1.0],
        [1.0, 1.0],
        [{"t0_h": 0.0, "t1_h": 0.5}, {"t0_h": 0.5, "t1_h": 1.5}],
    )
    r2, _, g2 = particle_rates({"F_star": 2.0}, two, setup=SETUP, seeds=seeds)
    for c, win in enumerate([(0.0, 0.5), (0.5, SETUP.hours)]):
        est = rate_and_gradient({"F_star": 2.0}, seeds, SETUP._replace(window_h=win))
        assert r2[c] == pytest.approx(est.rate, rel=1e-12)
        assert g2[c, 0] == pytest.approx(est.grad[0], rel=1e-12)
    assert r2[0] != pytest.approx(r2[1], rel=1e-3)
    # goodness of fit: two windows, one parameter (1 dof). From the start, a factor 3
    # away, χ² is far out in the χ²(1) tail and the message says so; at the fit it is not
    data2 = rate_data(["early", "late"], r2.tolist(), (0.05 * r2).tolist(), two.overrides)
    far = fit_particle(
        data2,
        fit="F_star",
        init={"F_star": 6.0},
        setup=SETUP,
        n_seeds=4,
        steps=1,
        progress=False,
        n_bootstrap=0,
        jacobian_seeds=4,
        polish=False,
    )
    assert far.dof == 1 and far.chi2_pvalue < 1e-3 and "local minimum" in far.message
    assert far.ci95_bootstrap == {}  # n_bootstrap=0 switches it off
    near = fit_particle(
        data2,
        fit="F_star",
        init={"F_star": 6.0},
        setup=SETUP,
        n_seeds=4,
        steps=6,
        progress=False,
        jacobian_seeds=4,
    )
    assert near.chi2_pvalue > 0.01 and "local minimum" not in near.message, near.message
    with pytest.raises(FitError, match="resample=True needs method='adam'"):
        fit_particle(data, fit="F_star", resample=True, steps=1, progress=False)
    with pytest.raises(FitError, match="subset of"):
        fit(data, route="particle", fit="k", setup=SETUP, steps=1, progress=False)


def test_multistart_points_and_bad_fit_options():
    from jaxnodule.internal import FitError, _halton, fit_particle, rate_data

    # van der Corput: base 2 → 1/2, 1/4, 3/4, 1/8; base 3 → 1/3, 2/3, 1/9
    assert [_halton(k, 2) for k in (1, 2, 3, 4)] == [0.5, 0.25, 0.75, 0.125]
    np.testing.assert_allclose([_halton(k, 3) for k in (1, 2, 3)], [1 / 3, 2 / 3, 1 / 9])
    data = rate_data(["control"], [10.0], [0.5])
    for kw, msg in [
        (dict(n_starts=2, method="adam"), "n_starts=2"),
        (dict(n_starts=0), "n_starts=0"),
        (dict(n_starts=3, steps=4), "steps >= 2"),
        (dict(n_starts=2, start_spread=1.0), "start_spread > 1"),
        (dict(method="newton"), "method='newton'"),
        (dict(max_step=0.0), "max_step=0.0"),
        (dict(n_seeds=4, jacobian_seeds=3), "jacobian_seeds=3 must be >= 4"),
    ]:
        with pytest.raises(FitError, match=msg):
            fit_particle(data, fit="F_star", progress=False, **{"steps": 8, **kw})
