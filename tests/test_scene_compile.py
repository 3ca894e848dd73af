"""A scene compiles only the mechanisms it needs.

A switched-off mechanism must be removed at trace time (absent from the jaxpr), not
multiplied by zero, and physical parameters must be inputs of the compiled program, not
constants baked into it (a parameter sweep never recompiles).

The proofs inspect jaxprs only (``jax.make_jaxpr``; nothing is compiled except one tiny
energy function), on a 16-particle layer:

* primitive counts, walked recursively through every sub-jaxpr (``while`` bodies and
  conditions, ``cond`` branches, ``scan``, ``pjit``, ``custom_jvp_call``, ...), for
  primitives that only one mechanism uses;
* the total equation count, which strictly drops for every mechanism switched off;
* "not read at all": tracing succeeds with the parameters that only a switched-off
  mechanism uses set to ``None`` (any arithmetic on them would raise ``TypeError``),
  while the same trace fails with the mechanism on (the control);
* the same by dependence analysis: a backward liveness pass through the loop's
  sub-jaxprs (exact through ``jit``, ``custom_jvp_call``, ``cond``, ``while`` and ``scan``,
  conservative elsewhere) finds no path from such a parameter to any output, and finds a
  path for every parameter of the full model except the initial-condition ones.

Physical parameters are compared as jaxpr text for two sets of values (identical), and
a jitted energy is called with both (one cache entry).
"""

from __future__ import annotations

from collections import Counter

import jax
import jax.numpy as jnp
import pytest
from jax.extend.core import Literal

import jaxnodule as jn
from jaxnodule import internal as sim

N, BOX = 16, 4.0

M = jn.Mechanisms
FULL = M()
PURE = M(
    anchor_drift=False,
    rest_length_adaptation=False,
    noise=False,
    removal=False,
    insertion=False,
)

# parameters read only by one mechanism (anchor drift additionally needs the substrate)
ONLY_READ_BY = {
    "bending": ("g",),
    "substrate": ("k0", "g0", "alpha", "beta"),
    "anchor_drift": ("alpha", "beta"),
    "rest_length_adaptation": ("C", "F_star"),
    "noise": ("D",),
    "removal": ("A",),
    "insertion": ("B", "d_max"),
    "repulsion": ("k_rep", "d_core"),
}
# run_frames takes log(A) and log(B) up front, outside the loop, for any mechanisms; with
# removal/insertion off that value is dead (never enters the loop), which the liveness
# check below proves, but A and B must still be numbers to trace
TRACED_UNCONDITIONALLY = {"A", "B"}


# ---------------------------------------------------------------------------------------
# jaxpr helpers
# ---------------------------------------------------------------------------------------


def _sub_jaxprs(value):
    """Jaxprs nested in an equation parameter (ClosedJaxpr, Jaxpr, or tuples of them)."""
    items = value if isinstance(value, (tuple, list)) else (value,)
    for item in items:
        if hasattr(item, "jaxpr") and hasattr(item, "consts"):  # ClosedJaxpr
            yield item.jaxpr
        elif hasattr(item, "eqns") and hasattr(item, "invars"):  # Jaxpr
            yield item


def primitive_counts(jaxpr) -> Counter:
    """Count primitives of ``jaxpr`` and, recursively, of all its sub-jaxprs."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    counts: Counter = Counter()
    for eqn in jaxpr.eqns:
        counts[eqn.primitive.name] += 1
        for value in eqn.params.values():
            for sub in _sub_jaxprs(value):
                counts.update(primitive_counts(sub))
    return counts


def n_equations(jaxpr) -> int:
    return sum(primitive_counts(jaxpr).values())


def _var_set(vs):
    return {v for v in vs if not isinstance(v, Literal)}


def used_inputs(jaxpr, used_outputs) -> list[bool]:
    """Backward liveness: which inputs of ``jaxpr`` can affect the used outputs.

    Exact through ``jit``, ``custom_jvp_call`` (the primal computation), ``cond``
    (union over branches), ``while`` and ``scan`` (fixed point over the loop carry);
    conservative (every operand read) for any other equation. So ``False`` is a proof
    that the input is never read.
    """
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    live = {
        v
        for v, u in zip(jaxpr.outvars, used_outputs, strict=True)
        if u and not isinstance(v, Literal)
    }
    for eqn in reversed(jaxpr.eqns):
        out_used = [v in live for v in eqn.outvars]
        if not any(out_used):
            continue
        ins = _eqn_used_inputs(eqn, out_used)
        live.update(
            v for v, u in zip(eqn.invars, ins, strict=True) if u and not isinstance(v, Literal)
        )
    return [v in live for v in jaxpr.invars]


def _loop_fixed_point(body, n_consts, n_carry, carry_out_used, extra_out=()):
    """Used (consts, carry) inputs of a loop body whose carry outputs feed its inputs."""
    carry_used = list(carry_out_used)
    while True:
        ins = used_inputs(body, carry_used + list(extra_out))
        new = [a or b for a, b in zip(carry_used, ins[n_consts : n_consts + n_carry], strict=True)]
        if new == carry_used:
            return ins, carry_used
        carry_used = new


def _eqn_used_inputs(eqn, out_used) -> list[bool]:
    name, prm = eqn.primitive.name, eqn.params
    if name in ("jit", "pjit", "closed_call", "core_call"):
        return used_inputs(prm["jaxpr"], out_used)
    if name == "custom_jvp_call":
        return used_inputs(prm["call_jaxpr"], out_used)
    if name == "cond":
        ops = [False] * (len(eqn.invars) - 1)
        for branch in prm["branches"]:
            ops = [a or b for a, b in zip(ops, used_inputs(branch, out_used), strict=True)]
        return [True] + ops
    if name == "while":
        nc, nb = prm["cond_nconsts"], prm["body_nconsts"]
        n_carry = len(eqn.outvars)
        cond_ins = used_inputs(prm["cond_jaxpr"], [True])
        start = [a or b for a, b in zip(out_used, cond_ins[nc:], strict=True)]
        body_ins, carry_used = _loop_fixed_point(prm["body_jaxpr"], nb, n_carry, start)
        carry_used = [a or b for a, b in zip(carry_used, cond_ins[nc:], strict=True)]
        return cond_ins[:nc] + body_ins[:nb] + carry_used
    if name == "scan":
        n_consts, n_carry = prm["num_consts"], prm["num_carry"]
        body_ins, carry_used = _loop_fixed_point(
            prm["jaxpr"], n_consts, n_carry, out_used[:n_carry], out_used[n_carry:]
        )
        return body_ins[:n_consts] + carry_used + body_ins[n_consts + n_carry :]
    return [True] * len(eqn.invars)


def params_read(closed, n_before: int) -> dict[str, bool]:
    """Params fields that the traced function reads; its inputs are (..., params)."""
    used = used_inputs(closed, [True] * len(closed.jaxpr.outvars))
    fields = jn.Params._fields
    return dict(zip(fields, used[n_before : n_before + len(fields)], strict=True))


@pytest.fixture(scope="module")
def layer():
    p = jn.Params()
    state = jn.init_state(0, n=N, box=BOX, params=p)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, state.particles.r.dtype), p)
    return state, params


def config(mech: M, **kw) -> sim.SimConfig:
    return sim.SimConfig(box=BOX, mechanisms=mech, **kw)


def loop_jaxpr(state, params, mech: M, **kw):
    """Jaxpr of the whole jitted loop for one frame (``run_frames(..., 1, 0)``)."""
    return _loop_and_carry_size(state, params, mech, **kw)[0]


def _loop_and_carry_size(state, params, mech: M, **kw):
    cfg = config(mech, **kw)
    carry = jax.eval_shape(lambda s, q: sim.initial_carry(s, q, cfg), state, params)
    closed = jax.make_jaxpr(lambda c, q: sim.run_frames(c, q, cfg, 1, 0))(carry, params)
    return closed, len(jax.tree_util.tree_leaves(carry))


def init_jaxpr(state, params, mech: M):
    cfg = config(mech)
    return jax.make_jaxpr(lambda s, q: sim.initial_carry(s, q, cfg))(state, params)


def energy_args(state, params, mech: M):
    x = jn.pack(state.particles.r, state.particles.phi)
    nbrs = jn.neighbor_list(state.particles.r, None).idx if mech.repulsion else None
    return x, state.particles, state.links, params, nbrs


def energy_jaxpr(state, params, mech: M, grad: bool = False):
    e = jn.energy_fn(mech)
    f = jax.grad(e) if grad else e
    return jax.make_jaxpr(f)(*energy_args(state, params, mech))


def _nones(params, names):
    return params._replace(**{name: None for name in names})


# ---------------------------------------------------------------------------------------
# the energy
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("switch", ["bending", "substrate", "repulsion"])
def test_energy_and_forces_shrink_for_every_switched_off_term(layer, switch):
    state, params = layer
    off = FULL._replace(**{switch: False})
    for grad in (False, True):
        full = n_equations(energy_jaxpr(state, params, FULL, grad))
        less = n_equations(energy_jaxpr(state, params, off, grad))
        assert less < full, (switch, grad, less, full)


def test_bending_off_leaves_no_trigonometry_in_the_energy(layer):
    # cos/sin of (φ_i + θ_i) are used by the bending term only
    state, params = layer
    for grad in (False, True):
        on = primitive_counts(energy_jaxpr(state, params, FULL, grad))
        off = primitive_counts(energy_jaxpr(state, params, M(bending=False), grad))
        assert on["cos"] > 0 and on["sin"] > 0
        assert off["cos"] == 0 and off["sin"] == 0


def test_repulsion_off_leaves_no_soft_core_in_the_energy(layer):
    # max(d_core − d, 0) is the soft core's only `max`
    state, params = layer
    on = primitive_counts(energy_jaxpr(state, params, FULL))
    off = primitive_counts(energy_jaxpr(state, params, M(repulsion=False)))
    assert on["max"] == 1 and off["max"] == 0
    # and it needs no neighbour list at all
    e = jn.energy_fn(M(repulsion=False))
    x, particles, links, p, _ = energy_args(state, params, FULL)
    jax.make_jaxpr(lambda x: e(x, particles, links, p, None))(x)


@pytest.mark.parametrize(
    "switch, params_off, particles_off, links_off",
    [
        ("bending", ("g",), (), ("theta_i", "theta_j")),
        ("substrate", ("k0", "g0"), ("r0", "phi0"), ()),
        ("repulsion", ("k_rep", "d_core"), (), ()),
    ],
)
def test_energy_does_not_read_inputs_of_switched_off_terms(
    layer, switch, params_off, particles_off, links_off
):
    state, params = layer
    x, particles, links, p, nbrs = energy_args(state, params, FULL)
    p = _nones(p, params_off)
    particles = particles._replace(**{k: None for k in particles_off})
    links = links._replace(**{k: None for k in links_off})
    off = FULL._replace(**{switch: False})
    for mech, should_trace in ((off, True), (FULL, False)):
        f = jax.grad(jn.energy_fn(mech))
        if should_trace:
            jax.make_jaxpr(f)(x, particles, links, p, nbrs)
        else:  # control: with the term on, the None inputs are read and tracing fails
            with pytest.raises((TypeError, AttributeError, ValueError)):
                jax.make_jaxpr(f)(x, particles, links, p, nbrs)


# ---------------------------------------------------------------------------------------
# the simulation loop (one frame of run_frames: the whole while loop, one step per body)
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def loops(layer):
    """name -> (loop jaxpr, number of carry leaves) for the full model and its variants."""
    state, params = layer
    variants = {"full": FULL, "pure": PURE, "no_geometry": M(insertion=False, repulsion=False)}
    for name in ONLY_READ_BY:
        variants[f"no_{name}"] = FULL._replace(**{name: False})
    out = {name: _loop_and_carry_size(state, params, m) for name, m in variants.items()}
    out["full_certified"] = _loop_and_carry_size(state, params, FULL, geometry="certified")
    return out


@pytest.fixture(scope="module")
def loop_counts(loops):
    return {name: primitive_counts(closed) for name, (closed, _) in loops.items()}


@pytest.mark.parametrize("switch", sorted(ONLY_READ_BY))
def test_loop_shrinks_for_every_mechanism_switched_off(loop_counts, switch):
    full = sum(loop_counts["full"].values())
    less = sum(loop_counts[f"no_{switch}"].values())
    assert less < full, (switch, less, full)


def test_pure_mechanics_loop_is_far_smaller(loop_counts):
    full = sum(loop_counts["full"].values())
    pure = sum(loop_counts["pure"].values())
    # measured 0.74 with the kinetic geometry (most of what remains is the equilibrium
    # solve and the soft core's list), 0.28 against the certified geometry's loop
    assert pure < 0.8 * full, (pure, full)
    assert pure < 0.4 * sum(loop_counts["full_certified"].values())
    c = loop_counts["pure"]
    # no stochastic rule at all: no random bits, no exponential/normal/Gumbel sampling
    assert c["random_bits"] == 0 and c["erf_inv"] == 0
    # no Voronoi candidates (no Qhull callback, no top_k); of the atan2, only the soft
    # core's neighbour-list sectors remain (no new-link angles)
    assert c["top_k"] == 0 and c["pure_callback"] == 0
    assert c["atan2"] == loop_counts["no_insertion"]["atan2"] < loop_counts["full"]["atan2"]


def test_bending_off_leaves_no_trigonometry_in_the_loop(loop_counts):
    assert loop_counts["full"]["cos"] > 0 and loop_counts["full"]["sin"] > 0
    assert loop_counts["no_bending"]["cos"] == 0
    assert loop_counts["no_bending"]["sin"] == 0


def test_noise_off_removes_the_normal_sampling(loop_counts):
    # jax.random.normal is the loop's only erf_inv and one of its random_bits draws
    full, off = loop_counts["full"], loop_counts["no_noise"]
    assert full["erf_inv"] == 1 and off["erf_inv"] == 0
    assert off["random_bits"] == full["random_bits"] - 1


def test_anchor_drift_needs_and_has_its_expm1(loop_counts):
    # the exact drift −expm1(−α k0 Δt) is the loop's only expm1 (exact mode)
    assert loop_counts["full"]["expm1"] > 0
    assert loop_counts["no_anchor_drift"]["expm1"] == 0
    assert loop_counts["no_substrate"]["expm1"] == 0  # drift acts through k0


def test_no_insertion_and_no_repulsion_leave_no_geometry(layer, loop_counts):
    full, off = loop_counts["full"], loop_counts["no_geometry"]
    # neighbour list: argsort of cell ids (sort); Voronoi candidates: the Qhull rebuild
    # (pure_callback) of the kinetic triangulation, or top_k in the certified search;
    # list rebuild/retry: cond; new link angle: atan2
    cert = loop_counts["full_certified"]
    for prim in ("sort", "pure_callback", "cond", "atan2"):
        assert full[prim] > 0, prim
        assert off[prim] == 0, prim
    assert cert["top_k"] > 0 and full["top_k"] == 0 and cert["pure_callback"] == 0
    # measured 0.31 of the kinetic loop's equations and 0.14 of the certified loop's
    assert sum(off.values()) < 0.4 * sum(full.values())
    assert sum(off.values()) < 0.2 * sum(cert.values())
    # nor in the set-up: no grid, no neighbour list in the carry
    state, params = layer
    mech = M(insertion=False, repulsion=False)
    assert primitive_counts(init_jaxpr(state, params, mech))["sort"] == 0
    assert primitive_counts(init_jaxpr(state, params, FULL))["sort"] > 0
    assert sim.make_grid(config(mech)) is None
    cfg = config(mech)
    carry = jax.eval_shape(lambda s, q: sim.initial_carry(s, q, cfg), state, params)
    assert carry.nbrs is None


def test_insertion_off_keeps_only_the_soft_core_neighbour_list(loop_counts):
    c, full = loop_counts["no_insertion"], loop_counts["full"]
    assert c["top_k"] == 0 and c["pure_callback"] == 0  # no Voronoi candidates
    # the soft core still needs its neighbour list (argsort of cell ids, and one atan2
    # for the angular sectors); the new-link angles are gone
    assert c["sort"] > 0
    assert c["atan2"] == 1 < full["atan2"]


@pytest.mark.parametrize(
    "switch", sorted(k for k, v in ONLY_READ_BY.items() if set(v) - TRACED_UNCONDITIONALLY)
)
def test_loop_does_not_read_parameters_of_switched_off_mechanisms(layer, switch):
    state, params = layer
    names = tuple(n for n in ONLY_READ_BY[switch] if n not in TRACED_UNCONDITIONALLY)
    p_none = _nones(params, names)
    off = FULL._replace(**{switch: False})
    jaxpr = loop_jaxpr(state, p_none, off)  # traces: nothing reads those parameters
    assert jaxpr.jaxpr.eqns
    init_jaxpr(state, p_none, off)
    with pytest.raises((TypeError, AttributeError, ValueError)):
        loop_jaxpr(state, p_none, FULL)  # control: the full model does read them


@pytest.mark.parametrize("switch", sorted(ONLY_READ_BY))
def test_loop_dependence_analysis_finds_no_read_of_switched_off_parameters(loops, switch):
    # the same fact by liveness through the loop's sub-jaxprs, which also covers A and B
    # (their log is taken outside the loop but never enters it when the event is off)
    for variant, expect in ((f"no_{switch}", False), ("full", True)):
        read = params_read(*loops[variant])
        for name in ONLY_READ_BY[switch]:
            assert read[name] is expect, (switch, name, variant)
    assert params_read(*loops[f"no_{switch}"])["k"]  # the Hooke springs are always read


def test_full_loop_reads_every_parameter_but_the_initial_condition_ones(loops):
    # the analysis is not vacuous: it finds every read of the full model
    read = params_read(*loops["full"])
    assert not read["d_min"] and not read["fixed_band"]  # used by init_state only
    assert all(v for k, v in read.items() if k not in ("d_min", "fixed_band"))


def test_leap_mode_pure_mechanics_has_no_event_sampling(layer):
    state, params = layer
    c = primitive_counts(loop_jaxpr(state, params, PURE, leap_tau=0.5))
    assert c["random_bits"] == 0 and c["pure_callback"] == 0 and c["erf_inv"] == 0
    full = primitive_counts(loop_jaxpr(state, params, FULL, leap_tau=0.5))
    assert full["random_bits"] > 0 and full["pure_callback"] > 0


# ---------------------------------------------------------------------------------------
# parameters are inputs, never constants
# ---------------------------------------------------------------------------------------


def _other_values(params):
    return jax.tree_util.tree_map(lambda v: v * 1.37 + 0.011, params)


@pytest.mark.parametrize("mech", [FULL, PURE], ids=["full", "pure"])
def test_parameter_values_do_not_change_the_loop_jaxpr(layer, loops, mech):
    state, params = layer
    a = str(loops["full" if mech == FULL else "pure"][0])
    b = str(loop_jaxpr(state, _other_values(params), mech))
    assert a == b
    assert str(init_jaxpr(state, params, mech)) == str(
        init_jaxpr(state, _other_values(params), mech)
    )


def test_parameter_values_do_not_change_the_energy_or_recompile(layer):
    state, params = layer
    args = energy_args(state, params, FULL)
    other = args[:3] + (_other_values(params),) + args[4:]
    for grad in (False, True):
        e = jn.energy_fn(FULL)
        f = jax.grad(e) if grad else e
        assert str(jax.make_jaxpr(f)(*args)) == str(jax.make_jaxpr(f)(*other))
    f = jax.jit(jax.value_and_grad(jn.energy_fn(FULL)))
    f(*args)
    f(*other)
    assert f._cache_size() == 1


def test_simulate_passes_parameters_as_arrays_of_the_state_dtype(layer):
    # what simulate() hands to the jitted loop: same avals for any values, never
    # weak-typed Python scalars (those would be baked in or change the cache key)
    from jaxnodule.internal import _as_dtype

    state, _ = layer
    a = _as_dtype(jn.Params(), state)
    b = _as_dtype(jn.Params(F_star=8.0, alpha=0.3, k0=1e-6, g=0.0), state)
    avals_a = [jax.typeof(v) for v in jax.tree_util.tree_leaves(a)]
    avals_b = [jax.typeof(v) for v in jax.tree_util.tree_leaves(b)]
    assert avals_a == avals_b
    assert not any(v.weak_type for v in avals_a)
