"""Leap mode's sub-stepped windows (``SimConfig.leap_substeps``, jaxnodule/_core/_loop.py).

A window of τ with K sub-steps integrates rest-length adaptation and anchor drift over
τ/K at a time, each followed by an equilibrium solve, with the window's events at its
midpoint. Two checks:

* **Without events the sub-steps are exact mode's steps.** With removal, insertion and
  noise off, a leap window of τ = 0.5 in K = 4 sub-steps must reproduce exact mode with
  its Δt capped at τ/K = 0.125 (the same sequence of adaptation over 0.125 and solve):
  positions and tensions to 1e-9. Mutants it catches (each changes the frames by far
  more): the sub-step length dt instead of dt/K, the tensions computed from the first
  sub-step's positions (a bug this test was written after), a sub-step without its solve,
  a window's evaluations counted without its main solve (a second bug found with it).
* **The tension width of leap τ = 0.5 with K = 2 is exact mode's** (the issue's accuracy
  target; ``benchmarks/speed_accuracy.py`` measured 0.24 seed s.d. at 32 seeds against
  2.74 for K = 1). Per-seed standard deviation of the final frame's link tensions, 12
  independent layers per variant, Welch's t: |t| < 4 for K = 2 (false alarm ~3e-4 at the
  measured offset), and |t| > 4 for K = 1, so that the test can tell the two apart
  (expected t ≈ 6.7).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxnodule as jn
from jaxnodule import Params, SimConfig, init_state, simulate

jax.config.update("jax_enable_x64", True)

QUIET = jn.Mechanisms(removal=False, insertion=False, noise=False)


def test_substeps_without_events_are_exact_mode_at_the_sub_step_cap():
    p = Params()
    st = init_state(4, n=64, box=8.0, params=p)
    # rest lengths off their target tension, so that adaptation has work to do
    rng = np.random.default_rng(0)
    ell = st.links.ell * (1 + 0.2 * rng.uniform(-1, 1, st.links.ell.shape))
    st = st._replace(links=st.links._replace(ell=jax.numpy.asarray(ell)))
    base = SimConfig(box=8.0, mechanisms=QUIET)
    leap = simulate(p, st, t_end_h=1.0, config=base._replace(leap_tau=0.5, leap_substeps=4))
    exact = simulate(p, st, t_end_h=1.0, config=base._replace(dt_cap=0.125))
    one = simulate(p, st, t_end_h=1.0, config=base._replace(leap_tau=0.5))
    # the initial equilibrium, then 6 time units x 8 sub-steps of 0.125
    assert int(leap.final.counters.solves) == int(exact.final.counters.solves) == 1 + 48
    # the same solves, so the same evaluations: every sub-step's solve is counted once
    assert int(leap.final.counters.solver_evaluations) == int(
        exact.final.counters.solver_evaluations
    )
    np.testing.assert_allclose(leap.frames.r, exact.frames.r, atol=1e-9, rtol=0)
    np.testing.assert_allclose(leap.frames.tension, exact.frames.tension, atol=1e-9, rtol=0)
    # the comparison has power: one sub-step per window is visibly different
    assert float(np.max(np.abs(one.frames.tension - exact.frames.tension))) > 1e-3


def _tension_widths(cfg, seeds):
    p = Params()
    out = []
    for seed in seeds:
        tr = simulate(p, init_state(seed, n=100, box=10.0, params=p), t_end_h=8.0, config=cfg)
        act = np.asarray(tr.frames.active[-1])
        out.append(float(np.std(np.asarray(tr.frames.tension[-1])[act])))
    return np.array(out)


def _welch_t(a, b):
    return (a.mean() - b.mean()) / np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)


@pytest.mark.slow
def test_two_substeps_keep_the_tension_width_of_exact_mode_at_tau_half():
    cfg = SimConfig(box=10.0)
    exact = _tension_widths(cfg, range(200, 212))
    k2 = _tension_widths(cfg._replace(leap_tau=0.5, leap_substeps=2), range(300, 312))
    k1 = _tension_widths(cfg._replace(leap_tau=0.5), range(400, 412))
    t2, t1 = _welch_t(k2, exact), _welch_t(k1, exact)
    assert abs(t2) < 4.0, (t2, exact.mean(), k2.mean())
    assert abs(t1) > 4.0, (t1, exact.mean(), k1.mean())


def test_a_bad_substep_count_is_an_error_naming_it():
    st = init_state(0, n=36, box=6.0, params=Params())
    with pytest.raises(ValueError, match="leap_substeps=0"):
        simulate(Params(), st, t_end_h=0.2, config=SimConfig(box=6.0, leap_substeps=0))
