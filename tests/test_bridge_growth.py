"""Density-mode growth rates (the particle model's own s(q)): the estimator, checked on
fields whose answer is known in closed form.

* ``density_modes``: an ideal gas has power P = 1 in every mode (a χ² test with the right
  degrees of freedom), a plane-wave modulation of known amplitude is recovered, and the
  uniform part is removed exactly (mutant: no subtraction, or the wrong Hann coefficient,
  leaves the n = (1, 0) mode at the size of the whole window's count).
* ``mode_growth``: on linear stochastic processes with known rates, growing and decaying,
  the lag regression recovers s, and its jackknife intervals cover at the stated rate; on a
  two-mode (s+, s−) process it recovers s+ where the log-power slope does not.
* ``taper_kernel`` against direct quadrature; ``windowed_rate`` of a constant s is s.
"""

import numpy as np
import pytest

from jaxnodule.internal import (
    density_modes,
    mode_growth,
    relative_diffusivity,
    shells,
    taper_kernel,
    window_modes,
    windowed_rate,
)

WINDOW = (2.0, 18.0, 2.0, 18.0)


def test_ideal_gas_has_unit_power_in_every_shell():
    """Independent uniform points: |δρ̂|²/Σw² is exponential with mean 1 per complex mode
    (for modes away from the edge of the spectrum); mean over many realisations and modes,
    checked against the standard error of that mean."""
    rng = np.random.default_rng(0)
    reps, n = 200, 400
    r = rng.uniform(0, 20, size=(reps, n, 2))
    ns, q, amp, norm = density_modes(r, WINDOW, n_max=6)
    p = np.abs(amp) ** 2 / norm[:, None]
    sh = shells(ns)
    # shell 1 holds the modes whose uniform part is removed with the mean density estimated
    # from the same points, which takes a little of their variance
    for k in range(2, 7):
        vals = p[:, sh == k].ravel()
        # modes of one shell are correlated through the taper's lobe: the error of the
        # mean uses the realisation means (independent), not every mode
        per_rep = p[:, sh == k].mean(axis=1)
        se = per_rep.std(ddof=1) / np.sqrt(reps)
        assert abs(vals.mean() - 1.0) < 4 * se + 0.01, (k, vals.mean(), se)


def test_uniform_part_is_removed_exactly():
    """A dense regular grid (a uniform field sampled finely) has no power at any window
    mode once the mean is subtracted, including the n = (±1, 0), (0, ±1), (±1, ±1) modes
    where the Hann window's own transform is nonzero."""
    g = (np.arange(400) + 0.5) / 400 * 20.0
    xx, yy = np.meshgrid(g, g, indexing="ij")
    r = np.stack([xx.ravel(), yy.ravel()], axis=-1)
    ns, q, amp, norm = density_modes(r, WINDOW, n_max=3)
    total = float(
        np.sum(np.where((r[:, 0] > 2) & (r[:, 0] < 18) & (r[:, 1] > 2) & (r[:, 1] < 18), 1.0, 0.0))
    )
    # every |δρ̂| is a tiny fraction of the window's weight Σw ≈ total/4 (the mutant
    # without subtraction gives |δρ̂(1, 0)| = total/8)
    assert np.max(np.abs(amp)) < 1e-4 * total, np.abs(amp).max() / total


def test_plane_wave_amplitude_is_recovered():
    """Points drawn from ρ(x) = ρ̄(1 + ε cos(q_n·(x − x0))), q_n = 2π(3, 0)/W.

    E Σ w_i e^{−iq_n·(r_i − x0)} = (ρ̄ε/2)[∫w + ∫w e^{−2iq_n·(x − x0)}], and the second
    integral vanishes (Hann coefficient H(6) = 0), as does ∫w cos(q_n·(x − x0)); so
    E δρ̂(q_n) = (ε/2) E Σw_i: the ratio to (ε/2)Σw_i is 1 (mutant: a factor-2 or sign
    error in the phase convention changes it)."""
    rng = np.random.default_rng(1)
    eps, n, reps = 0.3, 4000, 20
    side = 16.0
    est = []
    for _ in range(reps):
        # rejection sampling of the modulated density over the window
        pts = rng.uniform(2, 18, size=(3 * n, 2))
        keep = rng.uniform(0, 1 + eps, size=3 * n) < 1 + eps * np.cos(
            2 * np.pi * 3 * (pts[:, 0] - 2.0) / side
        )
        r = pts[keep][:n]
        ns, q, amp, norm = density_modes(r, WINDOW, n_max=4)
        idx = int(np.flatnonzero((ns[:, 0] == 3) & (ns[:, 1] == 0))[0])
        u = (r - 2.0) / side
        sw = np.sum(np.sin(np.pi * u[:, 0]) ** 2 * np.sin(np.pi * u[:, 1]) ** 2)
        est.append(amp[idx] / (eps / 2 * sw))
    est = np.asarray(est)
    assert abs(est.real.mean() - 1.0) < 4 * est.real.std(ddof=1) / np.sqrt(reps)
    assert abs(est.imag.mean()) < 4 * est.imag.std(ddof=1) / np.sqrt(reps) + 1e-3
    assert est.real.std(ddof=1) < 0.2  # the estimate is precise, not just unbiased


def _linear_process(rng, seeds, frames, rates_by_shell, ns, dt, noise=1.0, a0=1.0):
    """a(t + dt) = e^{s dt} a(t) + complex white noise, per mode, s from the mode's shell."""
    sh = shells(ns)
    s = np.array([rates_by_shell[k] for k in sh])
    a = np.empty((seeds, frames, ns.shape[0]), complex)
    a[:, 0] = a0 * (
        rng.normal(size=(seeds, ns.shape[0])) + 1j * rng.normal(size=(seeds, ns.shape[0]))
    )
    for f in range(1, frames):
        kick = rng.normal(size=(seeds, ns.shape[0])) + 1j * rng.normal(size=(seeds, ns.shape[0]))
        a[:, f] = np.exp(s * dt) * a[:, f - 1] + noise * np.sqrt(dt) * kick
    return a


def test_lag_regression_recovers_known_rates():
    rng = np.random.default_rng(2)
    ns = window_modes(4)
    truth = {1: 0.15, 2: 0.08, 3: 0.0, 4: -0.1}
    t = np.arange(25) * 0.5
    a = _linear_process(rng, 32, t.size, truth, ns, 0.5)
    g = mode_growth(a, t, ns)
    for k, s, se in zip(g.shell, g.rate, g.se, strict=True):
        assert se > 0
        assert abs(s - truth[k]) < 4 * se, (k, s, se, truth[k])


def test_jackknife_intervals_cover():
    """Coverage of the 95 % jackknife interval of a growing mode over 200 independent data
    sets of 32 seeds: within [0.88, 0.99] (binomial s.d. of the coverage 0.015)."""
    rng = np.random.default_rng(3)
    ns = np.array([[1, 0], [0, 1]])
    t = np.arange(25) * 0.5
    hits = 0
    for _ in range(200):
        a = _linear_process(rng, 32, t.size, {1: 0.12}, ns, 0.5)
        g = mode_growth(a, t, ns)
        hits += abs(g.rate[0] - 0.12) < 1.96 * g.se[0]
    assert 0.88 <= hits / 200 <= 0.99, hits


def test_two_mode_process_lag_regression_finds_s_plus():
    """ρ̂ = c+ e^{s+ t} + c− e^{s− t} with a fast-decaying s− part that holds most of the
    initial power (the ρ–σ pair of the continuum). The lag regression, whose lags exceed
    1/|s−|, recovers s+; the log-power slope over the same window does not (it sees the
    s− part decay)."""
    rng = np.random.default_rng(4)
    ns = window_modes(2)
    sp, sm = 0.1, -1.0
    t = np.arange(33) * 0.5
    seeds = 64
    k = ns.shape[0]
    cp = rng.normal(size=(seeds, k)) + 1j * rng.normal(size=(seeds, k))
    cm = 30.0 * (rng.normal(size=(seeds, k)) + 1j * rng.normal(size=(seeds, k)))
    a = (
        cp[:, None, :] * np.exp(sp * t)[None, :, None]
        + cm[:, None, :] * np.exp(sm * t)[None, :, None]
    )
    g = mode_growth(a, t, ns, t_from=2.0, lags=(4.0, 5.0, 6.0, 7.0, 8.0))
    assert np.all(np.abs(g.rate - sp) < 0.01), g.rate
    assert np.all(np.abs(g.power_rate - sp) > 0.025), g.power_rate  # measured 0.031-0.034 off


def test_taper_kernel_matches_quadrature():
    u = (np.arange(20000) + 0.5) / 20000
    for nu in (0.0, 0.37, 1.0, 1.5, 2.0, 3.3):
        h = np.mean(np.sin(np.pi * u) ** 2 * np.exp(-2j * np.pi * nu * u))
        assert taper_kernel(nu) == pytest.approx(abs(h) ** 2 / 0.25, rel=1e-6, abs=1e-12)


def test_windowed_rate_of_constant_and_of_known_average():
    assert windowed_rate(lambda q: np.full_like(q, 0.3), (2, 0), 16.0) == pytest.approx(0.3)
    # a field that grows only at q = 0 and is frozen elsewhere, seen at n = (3, 0): the
    # lobe does not reach q = 0 from three bins away except through the tails
    s = windowed_rate(lambda q: 0.5 * np.exp(-((q / 0.05) ** 2)), (3, 0), 16.0)
    assert 0 <= s < 0.01


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="square"):
        density_modes(np.zeros((3, 2)), (0, 1, 0, 2))
    with pytest.raises(ValueError, match="seeds >= 2"):
        mode_growth(np.zeros((1, 5, 2), complex), np.arange(5.0), np.array([[1, 0], [0, 1]]))
    with pytest.raises(ValueError, match="multiples"):
        mode_growth(
            np.ones((2, 20, 2), complex), np.arange(20.0), np.array([[1, 0], [0, 1]]), lags=(1.5,)
        )
    with pytest.raises(ValueError, match="too short"):
        mode_growth(np.ones((2, 5, 2), complex), np.arange(5.0), np.array([[1, 0], [0, 1]]))


def _walkers(rng, n=400, side=20.0, frames=13, dt=0.5, d=0.02, strain_rate=0.0):
    """Independent Brownian walkers (diffusivity d) carried by a uniform compression."""
    r = np.empty((frames, n, 2))
    r[0] = rng.uniform(0, side, size=(n, 2))
    c = side / 2
    for f in range(1, frames):
        flow = -strain_rate * dt * (r[f - 1] - c)
        r[f] = r[f - 1] + flow + np.sqrt(2 * d * dt) * rng.normal(size=(n, 2))
    return r, np.arange(frames) * dt


def test_relative_diffusivity_of_independent_walkers():
    """D of independent walkers from their walk relative to the neighbourhood, with the
    1 + 1/n_i correction: 8 independent layers, mean within 3 s.e. of the truth and
    within 5 % (mutant: no 1 + 1/n_i correction gives ~ +10 % at n_i ≈ 11)."""
    rng = np.random.default_rng(5)
    ds = []
    for _ in range(8):
        r, t = _walkers(rng)
        ds.append(relative_diffusivity(r, t, WINDOW).diffusivity)
    ds = np.asarray(ds)
    se = ds.std(ddof=1) / np.sqrt(ds.size)
    assert abs(ds.mean() - 0.02) < max(3 * se, 1e-4), (ds.mean(), se)
    assert abs(ds.mean() / 0.02 - 1) < 0.05


def test_relative_diffusivity_ignores_a_collective_flow():
    """A uniform compression (the collective flow the continuum describes) carries the
    walkers 1 % closer per lag unit (it also shrinks their walks by ~εΔ, 2-4 %); the
    relative walk removes it (mutant: no
    neighbourhood subtraction makes D several times larger)."""
    rng = np.random.default_rng(6)
    r, t = _walkers(rng, strain_rate=0.01)
    res = relative_diffusivity(r, t, WINDOW)
    assert abs(res.diffusivity / 0.02 - 1) < 0.1, res
    assert res.neighbours > 5


def test_relative_diffusivity_bad_inputs():
    r, t = _walkers(np.random.default_rng(7), frames=4)
    with pytest.raises(ValueError, match="too few"):
        relative_diffusivity(r, t, WINDOW, lags=(2.0,))
    with pytest.raises(ValueError, match="radius"):
        relative_diffusivity(r, t, WINDOW, radius=0.0)
