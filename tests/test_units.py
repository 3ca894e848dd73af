"""One time unit at every boundary: hours in the API keywords that name them, as in the CLI.

Mutants caught: ``t_end_h`` read as model units (1/B = 10 min) gives 2 frames for one hour
instead of 7; a dropped deprecation path makes old ``t_end=`` calls fail or change meaning;
``schedule_h`` read as model units switches the parameters 6x too early.
"""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

import jaxnodule as jn

jax.config.update("jax_enable_x64", True)

# Only the substrate springs: a layer that compiles in seconds and never changes, so every
# difference below is the time axis.
MECH = jn.Mechanisms(
    bending=False,
    anchor_drift=False,
    rest_length_adaptation=False,
    noise=False,
    removal=False,
    insertion=False,
    repulsion=False,
)
CFG = jn.SimConfig(box=5.0, mechanisms=MECH)


@pytest.fixture(scope="module")
def state():
    return jn.init_state(0, n=16, box=5.0)


def test_t_end_h_is_hours(state):
    traj = jn.simulate(jn.Params(), state, t_end_h=1.0, config=CFG)
    # frames every 10 min (one model unit): 0, 10, ..., 60 min
    np.testing.assert_allclose(traj.frames.t, np.arange(7.0))
    assert jn.PER_HOUR == 6


def test_old_t_end_keyword_warns_and_keeps_its_meaning(state):
    with pytest.warns(DeprecationWarning, match="t_end= is deprecated; use t_end_h="):
        old = jn.simulate(jn.Params(), state, t_end=6.0, config=CFG)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        new = jn.simulate(jn.Params(), state, t_end_h=1.0, config=CFG)
    np.testing.assert_array_equal(old.frames.t, new.frames.t)
    np.testing.assert_array_equal(old.frames.r, new.frames.r)


def test_both_spellings_at_once_are_refused(state):
    with pytest.raises(TypeError, match="pass t_end_h= only"):
        jn.simulate(jn.Params(), state, t_end_h=1.0, t_end=6.0, config=CFG)


def test_bad_hours_name_the_keyword(state):
    with pytest.raises(ValueError, match="t_end_h=-1.0 must be a finite number of hours"):
        jn.simulate(jn.Params(), state, t_end_h=-1.0, config=CFG)


def test_schedule_h_switches_at_the_hour(state):
    """With rest-length noise on, a larger D from 1 h on moves the cells differently."""
    p0 = jn.Params()
    p1 = p0._replace(D=4 * p0.D)
    mech = MECH._replace(noise=True)  # the same noise keys: equal until the switch
    cfg = CFG._replace(mechanisms=mech)
    base = jn.simulate(p0, state, t_end_h=2.0, config=cfg)
    sched = jn.simulate(p0, state, t_end_h=2.0, config=cfg, schedule_h=[(1.0, p1)])
    # identical through the 1 h frame (index 6), different afterwards
    np.testing.assert_array_equal(base.frames.r[:7], sched.frames.r[:7])
    assert np.max(np.abs(base.frames.r[8:] - sched.frames.r[8:])) > 0


def test_check_is_the_old_name_of_throw(state):
    with pytest.warns(DeprecationWarning, match="check= is deprecated; use throw="):
        jn.simulate(jn.Params(), state, t_end_h=0.5, config=CFG, check=False)
