"""The kinetic triangulation rebuilt on the host (``SimConfig.rebuild="host"``).

With the host rebuild the loop stops before a step whose flips cannot certify the
triangulation, :func:`jaxnodule.simulate` rebuilds it by Qhull at the same positions
and re-enters. The references are the in-loop rebuild (``rebuild="callback"``, the
``pure_callback`` path that the kinetic tests check against brute force) and the
lowered program itself:

* the trajectory must equal the callback's bit for bit, on a run that rebuilds many
  times (``max_flips=0``: every step that needs a flip rebuilds) and with chunks of 3
  frames, so that rebuild stops and chunk ends interleave. Mutants killed: the host
  build at the anchors instead of the carried positions; the frames of a stopped call
  counted one short (a frame lost) or none kept;
* a ``FRESH`` build must be used as it is, even where the flip test would change it, and
  a stale one must not (mutant killed: the bit ignored; in a run it is an equivalent
  mutant, since a fresh Qhull build passes the flip test, but without it a float
  degenerate build would ask for a rebuild for ever);
* the host variant's compiled loop must contain no host callback (what keeps JAX's
  persistent cache from holding it), while the callback variant's must (so the test can
  fail);
* a failed Qhull build must stop with the geometry flag, not ask again.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxnodule as jn
from jaxnodule.internal import (
    RESULTS,
    SimConfig,
    _jitted,
    check_status,
    rebuild_on_host,
)

jax.config.update("jax_enable_x64", True)


def _run(mode: str):
    cfg = SimConfig(box=8.0, rebuild=mode, max_flips=0)
    return jn.simulate(jn.Params(), seed=5, n=64, t_end_h=3.0, config=cfg, chunk_frames=3)


def test_the_host_rebuild_gives_the_in_loop_rebuilds_trajectory_bit_for_bit():
    cb, host = _run("callback"), _run("host")
    # many rebuilds in both, the same number (one per step that needed a flip, plus
    # the first build)
    assert int(cb.final.tri.rebuilds) >= 6
    assert int(host.final.tri.rebuilds) == int(cb.final.tri.rebuilds)
    assert host.frames.t.shape == cb.frames.t.shape == (19,)
    np.testing.assert_array_equal(host.frames.t, np.arange(19) * 1.0)
    for name, a, b in zip(cb.frames._fields, cb.frames, host.frames, strict=True):
        np.testing.assert_array_equal(b, a, err_msg=name)
    np.testing.assert_array_equal(host.final.state.particles.r, cb.final.state.particles.r)
    assert int(host.final.counters.removals) == int(cb.final.counters.removals) > 0


def _lowered_text(mode: str) -> str:
    cfg = SimConfig(box=8.0, rebuild=mode)
    state = jn.init_state(1, 64, 8.0, jn.Params())
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), jn.Params())
    init, run = _jitted(cfg, 2, False)
    carry = jax.eval_shape(init, state, params)
    frame0 = jnp.asarray(0, jnp.int32)
    return init.lower(state, params).as_text() + run.lower(carry, params, frame0, 2).as_text()


def test_the_host_variants_loop_has_no_host_callback_and_the_callbacks_has():
    assert "callback" in _lowered_text("callback")
    assert "callback" not in _lowered_text("host")


def test_a_failed_host_build_stops_with_the_geometry_flag():
    st = jn.init_state(2, 16, 4.0, jn.Params())
    init, _ = _jitted(SimConfig(box=4.0, rebuild="host"), 1, False)
    carry = init(st, jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), jn.Params()))
    assert rebuild_on_host(carry) is not None  # the placeholder asks for the first build
    bad = carry.state._replace(
        particles=carry.state.particles._replace(r=carry.state.particles.r.at[0].set(jnp.nan))
    )
    out = rebuild_on_host(carry._replace(state=bad))
    assert check_status(out, throw=False) & RESULTS.geometry
    good = rebuild_on_host(carry)
    assert rebuild_on_host(good) is None  # a fresh build asks for nothing


def test_rebuild_choices_are_checked():
    with pytest.raises(ValueError, match="rebuild='qhull'.*'auto'.*'callback'.*'host'"):
        jn.simulate(n=16, t_end_h=0.1, config=SimConfig(box=4.0, rebuild="qhull"))
    states = jn.init_ensemble([0, 1], n=16, box=4.0)
    with pytest.raises(ValueError, match="rebuild='host' needs jaxnodule.simulate"):
        jn.simulate_ensemble(
            jn.Params(), states, t_end_h=0.1, config=SimConfig(box=4.0, rebuild="host")
        )


def test_a_fresh_triangulation_is_used_as_it_is_and_a_stale_one_is_not():
    from jaxnodule.internal import FRESH, NEEDS_REBUILD, host_triangulation, repair_or_request

    rng = np.random.default_rng(0)
    r1 = rng.uniform(0, 6, (40, 2))
    r2 = r1 + rng.normal(0, 0.3, r1.shape)  # far enough that edges must flip
    t1 = jax.tree_util.tree_map(jnp.asarray, host_triangulation(r1, _placeholder()))
    assert int(t1.status) & FRESH
    fn = jax.jit(lambda r, t: repair_or_request(r, t, 0))
    kept, _ = fn(jnp.asarray(r2), t1)  # FRESH: used as built, the bit cleared
    np.testing.assert_array_equal(kept.tri, t1.tri)
    assert int(kept.status) == int(t1.status) & ~FRESH
    stale, _ = fn(jnp.asarray(r2), t1._replace(status=t1.status & ~FRESH))
    assert int(stale.status) & NEEDS_REBUILD  # max_flips=0: the flips it needs are refused


def _placeholder():
    """A triangulation whose counters are zero (host_triangulation carries them over)."""
    from jaxnodule.internal import pending_triangulation

    return pending_triangulation(40)
