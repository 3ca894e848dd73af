"""Stability at extreme parameters (the documented behaviour is in ``docs/stability.md``).

Every run either

* finishes, with finite positions, angles, tensions and rest lengths, every active rest
  length ≥ ``ell_min``, every saved frame at mechanical equilibrium (residual ≤ the
  solver's ``tol``) and finite event counters; or
* stops with a :class:`SimulationError` (or, for invalid input, a ``ValueError``) whose
  message names the cause, and the frames saved before the stop satisfy the above.

Runs are short (3 time units = 30 min) on small layers (N = 36–64, L = 6–8). Parameter
rows share one compilation per (dtype, mode): they are batched along a leading axis with
:func:`jaxnodule.stack` and run by :func:`jaxnodule.simulate_ensemble`, in batches of a
fixed size (the last one padded with copies), so every batch reuses the same executable.
Rows expected to fail are batched separately: under ``vmap`` a member that stopped keeps
re-running its failing step (the batched loop evaluates the body for every member) and
would slow the whole batch down.

``python tests/test_stability_matrix.py`` prints the measured matrix (the tables of
``docs/stability.md``).
"""

from __future__ import annotations

import math
import re
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import continuum as cm
import jaxnodule as jn
from jaxnodule.internal import SimulationError, check_status

BASE = jn.Params()
T_END = 3.0
SAVE_EVERY = 1.0
BATCH = 9
TOL = {"float64": 1e-8, "float32": 1e-4}

NOT_CONVERGED = r"mechanical equilibrium did not converge.*max_iter.*tol"
GEOMETRY = r"neighbour search overflowed.*cell_capacity"
ANY_DOCUMENTED_STOP = f"({NOT_CONVERGED})|({GEOMETRY})"


def P(**kw) -> jn.Params:
    return BASE._replace(**kw)


class Case(NamedTuple):
    """One row of the matrix.

    Attributes:
        name: label.
        params: parameters of the row.
        broken: start from the default layer with every link slot inactive (isolated
            particles; links can only form by insertion).
        expect: ``None`` if the run must finish, else a regex its error must match.
        may_stop: the run may finish or stop with an error matching ``expect``.
    """

    name: str
    params: jn.Params
    broken: bool = False
    expect: str | None = None
    may_stop: bool = False


# --- float64, exact mode (N = 64, L = 8) -------------------------------------------------
F64_LIGHT = [
    Case("F*/F0 = 0.05", P(F_star=0.05)),
    Case("F*/F0 = 0.5", P(F_star=0.5)),
    Case("F*/F0 = 2 (default)", BASE),
    Case("F*/F0 = 8", P(F_star=8.0)),
    Case("F*/F0 = 20", P(F_star=20.0)),
    Case("alpha = 1e-4", P(alpha=1e-4)),
    Case("alpha = 0.01", P(alpha=0.01)),
    Case("alpha = 0.3", P(alpha=0.3)),
    Case("alpha = 1", P(alpha=1.0)),
    Case("k0 = 1e-6", P(k0=1e-6)),
    Case("k0 = 0", P(k0=0.0)),
    Case("g = 0", P(g=0.0)),
    Case("k0 = g0 = g = 0", P(k0=0.0, g0=0.0, g=0.0)),
    Case("C = 1e3", P(C=1e3)),
    Case("D = 0", P(D=0.0)),
    Case("all links broken", BASE, broken=True),
    Case("all broken, k0 = 1e-6", P(k0=1e-6), broken=True),
    Case("all broken, k0 = 0 (free particles)", P(k0=0.0), broken=True),
]
F64_FAIL = [Case("k = 1e9", P(k=1e9), expect=NOT_CONVERGED)]
# documentation only (python tests/test_stability_matrix.py): hundreds of events per row (F0
# tiny: every link goes as soon as it carries tension) or many Newton iterations per step
# (k = 1e4); under vmap every member pays for the slowest one, and float32 exact mode and
# float64 leap mode already cover F/F0 > 709 in the tests
F64_HEAVY = [
    Case("F0 = 1e-5 (F/F0 > 709)", P(F0=1e-5)),
    Case("F0 = 0.01", P(F0=0.01)),
    Case("C = 1e3, F*/F0 = 20", P(C=1e3, F_star=20.0)),
    Case("all broken, k0 = 0, F0 = 0.01", P(k0=0.0, F0=0.01), broken=True),
    Case("k = 1e4", P(k=1e4)),
]
F64_NOISE = [Case("D = 1 (600x)", P(D=1.0), expect=ANY_DOCUMENTED_STOP, may_stop=True)]

# --- float64, leap mode tau = 0.5 (N = 36, L = 6) ----------------------------------------
LEAP = [
    Case("F*/F0 = 0.05", P(F_star=0.05)),
    Case("F*/F0 = 20", P(F_star=20.0)),
    Case("alpha = 1e-4", P(alpha=1e-4)),
    Case("alpha = 1", P(alpha=1.0)),
    Case("k0 = 1e-6", P(k0=1e-6)),
    Case("g = 0", P(g=0.0)),
    Case("C = 1e3, F*/F0 = 20", P(C=1e3, F_star=20.0)),
    Case("D = 0", P(D=0.0)),
    Case("F0 = 1e-5 (F/F0 > 709)", P(F0=1e-5)),
    Case("all links broken", BASE, broken=True),
    Case("D = 1 (600x)", P(D=1.0), expect=ANY_DOCUMENTED_STOP, may_stop=True),
    Case("k = 1e9", P(k=1e9), expect=NOT_CONVERGED),
]

# --- float32, exact mode, NewtonCG(tol=1e-4) (N = 36, L = 6) -----------------------------
F32 = [
    Case("F*/F0 = 0.05", P(F_star=0.05)),
    Case("F*/F0 = 2 (default)", BASE),
    Case("F*/F0 = 20", P(F_star=20.0)),
    Case("alpha = 1e-4", P(alpha=1e-4)),
    Case("alpha = 1", P(alpha=1.0)),
    Case("k0 = 1e-6", P(k0=1e-6)),
    Case("g = 0", P(g=0.0)),
    Case("C = 1e3", P(C=1e3)),
    Case("D = 0", P(D=0.0)),
    Case("all links broken", BASE, broken=True),
    Case("F0 = 0.01", P(F0=0.01)),
    Case("F0 = 1e-5 (F/F0 > 88)", P(F0=1e-5)),
    Case("k0 = 0", P(k0=0.0)),
    Case("C = 1e3, F*/F0 = 20", P(C=1e3, F_star=20.0)),
    Case("all broken, k0 = 0, F0 = 0.01", P(k0=0.0, F0=0.01), broken=True),
    Case("F*/F0 = 8", P(F_star=8.0)),
]
F32_FAIL = [Case("k = 1e4", P(k=1e4), expect=NOT_CONVERGED)]


class Outcome(NamedTuple):
    """What one row did (host values)."""

    case: str
    dtype: str
    mode: str
    error: str | None
    t_stop: float
    stop_residual: float
    frames_saved: int
    max_residual: float
    min_ell: float
    removals: int
    insertions: int
    steps: int
    removal_integral: float
    n_links: int
    max_tension_over_F0: float
    finite: bool


# ---------------------------------------------------------------------------------------
# running a matrix
# ---------------------------------------------------------------------------------------


def layers(n, box, dtype, seed=1):
    state = jn.init_state(seed, n=n, box=box, params=BASE, dtype=dtype)
    broken = state._replace(links=state.links._replace(active=jnp.zeros_like(state.links.active)))
    return state, broken


def config(dtype, box, leap_tau=0.0) -> jn.SimConfig:
    return jn.SimConfig(
        box=box,
        save_every=SAVE_EVERY,
        leap_tau=leap_tau,
        solver=jn.NewtonCG(tol=TOL[jnp.dtype(dtype).name]),
    )


def run_matrix(cases, *, dtype, n, box, leap_tau=0.0, batch=BATCH, t_end=T_END):
    """Run ``cases`` in batches of ``batch`` (one compilation) and return Outcomes."""
    state, broken = layers(n, box, dtype)
    cfg = config(dtype, box, leap_tau)
    out = []
    for start in range(0, len(cases), batch):
        chunk = list(cases[start : start + batch])
        padded = chunk + [chunk[-1]] * (batch - len(chunk))
        params = jn.stack([c.params for c in padded])
        states = jax.tree_util.tree_map(
            lambda *a: jnp.stack(a), *[broken if c.broken else state for c in padded]
        )
        traj = jn.simulate_ensemble(
            params, states, t_end_h=t_end / jn.PER_HOUR, config=cfg, throw=False
        )
        for k, case in enumerate(chunk):
            out.append(_outcome(case, traj, k, cfg, jnp.dtype(dtype).name))
    return out


def _outcome(case: Case, traj, k: int, cfg: jn.SimConfig, dtype: str) -> Outcome:
    final = jax.tree_util.tree_map(lambda a: np.asarray(a[k]), traj.final)
    frames = jax.tree_util.tree_map(lambda a: np.asarray(a[k]), traj.frames)
    try:
        check_status(final)
        error = None
    except SimulationError as err:
        error = str(err)
    t_stop = float(final.status.t_stop) if error else float(frames.t[-1])
    # frames after a stop are left zero: keep the ones saved before it
    times = np.arange(frames.t.shape[0]) * cfg.save_every
    saved = times < t_stop if error else np.ones(times.shape, bool)
    st = final.state
    active = st.links.active
    ell = st.links.ell[active]
    f0 = float(np.asarray(case.params.F0))
    finite = all(
        bool(np.all(np.isfinite(a)))
        for a in (
            frames.r,
            frames.phi,
            frames.tension,
            frames.S,
            frames.residual,
            st.particles.r,
            st.particles.phi,
            st.particles.r0,
            st.links.ell,
            final.tension,
            final.counters.removal_rate_integral,
            final.counters.insertion_rate_integral,
        )
    )
    return Outcome(
        case=case.name,
        dtype=dtype,
        mode="leap 0.5" if cfg.leap_tau > 0 else "exact",
        error=error,
        t_stop=t_stop,
        stop_residual=float(final.status.residual) if error else math.nan,
        frames_saved=int(saved.sum()),
        max_residual=float(np.max(frames.residual[saved])) if saved.any() else math.nan,
        min_ell=float(ell.min()) if ell.size else math.inf,
        removals=int(final.counters.removals),
        insertions=int(final.counters.insertions),
        steps=int(final.counters.solves),
        removal_integral=float(final.counters.removal_rate_integral),
        n_links=int(active.sum()),
        max_tension_over_F0=float(np.max(frames.tension[saved])) / f0 if saved.any() else 0.0,
        finite=finite,
    )


def assert_documented(o: Outcome, case: Case, tol: float):
    """The documented behaviour: finished and clean, or stopped with a clear message."""
    assert o.finite, f"{o.case}: non-finite value in a finished/saved state"
    assert o.frames_saved >= 1
    assert o.max_residual <= tol, f"{o.case}: saved frame off equilibrium ({o.max_residual})"
    ell_min = float(np.asarray(case.params.ell_min, o.dtype))
    assert o.min_ell >= ell_min, f"{o.case}: rest length {o.min_ell} < ell_min"
    assert o.removals >= 0 and o.insertions >= 0 and o.steps >= 1
    if case.expect is None:
        assert o.error is None, f"{o.case}: expected to finish, got: {o.error}"
        assert o.frames_saved == int(T_END / SAVE_EVERY) + 1
    elif o.error is not None or not case.may_stop:
        assert o.error is not None, f"{o.case}: expected a stop matching {case.expect!r}"
        assert re.search(case.expect, o.error), o.error
        assert o.error.startswith("simulation stopped at t = ")
        assert o.t_stop < T_END


def by_name(outcomes):
    return {o.case: o for o in outcomes}


# ---------------------------------------------------------------------------------------
# float64, exact mode
# ---------------------------------------------------------------------------------------

N64, BOX8 = 64, 8.0


@pytest.fixture(scope="module")
def f64_exact():
    return by_name(
        run_matrix(F64_LIGHT, dtype=jnp.float64, n=N64, box=BOX8)
        + run_matrix(F64_FAIL, dtype=jnp.float64, n=N64, box=BOX8)
    )


@pytest.mark.parametrize("case", F64_LIGHT + F64_FAIL, ids=lambda c: c.name)
def test_float64_exact_matrix(f64_exact, case):
    assert_documented(f64_exact[case.name], case, TOL["float64"])


def test_float64_trends_at_the_extremes(f64_exact):
    o = f64_exact
    # the Bell rule: more removals the higher the target tension
    rem = [o[f"F*/F0 = {f}"].removals for f in ("0.05", "0.5", "2 (default)", "8", "20")]
    assert rem == sorted(rem) and rem[-1] > 2 * rem[2]
    # the counts agree with the integrated rates (martingale, variance ≤ the integral)
    for name in ("F*/F0 = 2 (default)", "F*/F0 = 20", "C = 1e3"):
        lam = o[name].removal_integral
        assert abs(o[name].removals - lam) <= 5 * math.sqrt(lam) + 5, (name, o[name])
    # g = 0: no bending, angles decouple; still at equilibrium
    assert o["g = 0"].max_residual <= TOL["float64"]
    # no links at all: particles are isolated until insertions relink them
    for name in (
        "all links broken",
        "all broken, k0 = 1e-6",
        "all broken, k0 = 0 (free particles)",
    ):
        assert o[name].insertions > 50 and o[name].n_links > 50, o[name]
    # k = 1e9: Hooke forces k(d − ℓ) carry a rounding floor ≈ eps·k·d ≈ 1e-7 > tol = 1e-8
    assert o["k = 1e9"].t_stop <= 1.0 and o["k = 1e9"].frames_saved == 1


@pytest.mark.slow
def test_float64_huge_noise_finishes_or_stops_cleanly():
    # D = 1 d0²/unit: rest lengths random-walk by a cell size per 10 min; the run may
    # stop (the equilibrium or the neighbour grid gives up) but never with NaN
    out = run_matrix(F64_NOISE, dtype=jnp.float64, n=N64, box=BOX8)
    assert_documented(out[0], F64_NOISE[0], TOL["float64"])


# ---------------------------------------------------------------------------------------
# float64, leap mode, under jax_debug_nans
# ---------------------------------------------------------------------------------------


def test_leap_mode_extremes_run_nan_clean():
    with jax.debug_nans(True):
        with pytest.raises(FloatingPointError):  # the check is live for jitted code
            jax.jit(lambda x: x / x)(jnp.zeros(()))
        out = by_name(run_matrix(LEAP, dtype=jnp.float64, n=36, box=6.0, leap_tau=0.5))
    for case in LEAP:
        assert_documented(out[case.name], case, TOL["float64"])
    o = out["F0 = 1e-5 (F/F0 > 709)"]
    assert o.max_tension_over_F0 > math.log(np.finfo(np.float64).max)
    assert o.removals > 80 and math.isfinite(o.removal_integral)
    # 3 units / tau = 0.5: six windows, one solve each (plus the initial one)
    assert out["F*/F0 = 20"].steps == 7


# ---------------------------------------------------------------------------------------
# float32, exact mode, NewtonCG(tol=1e-4)
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def f32_exact():
    return by_name(
        run_matrix(F32, dtype=jnp.float32, n=36, box=6.0)
        + run_matrix(F32_FAIL, dtype=jnp.float32, n=36, box=6.0)
    )


@pytest.mark.parametrize("case", F32 + F32_FAIL, ids=lambda c: c.name)
def test_float32_exact_matrix(f32_exact, case):
    assert_documented(f32_exact[case.name], case, TOL["float32"])


def test_float32_overflowing_bell_rates_stay_finite(f32_exact):
    # e^(F/F0) overflows float32 beyond F/F0 ≈ 88.7; rates are only handled as logs
    o = f32_exact["F0 = 1e-5 (F/F0 > 88)"]
    assert o.max_tension_over_F0 > math.log(np.finfo(np.float32).max)
    assert o.error is None and o.removals > 100 and math.isfinite(o.removal_integral)
    # F*/F0 = 20 stays far from it (tensions relax to F* only until the Bell rule acts)
    assert f32_exact["F*/F0 = 20"].max_tension_over_F0 < 88


# ---------------------------------------------------------------------------------------
# invalid input: a ValueError naming the parameter, before anything is compiled
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(k0=-1e-9), "k0"),
        (dict(F0=0.0), "F0"),
        (dict(F_star=0.0), "F_star"),
        (dict(alpha=float("nan")), "alpha"),
        (dict(C=float("inf")), "C"),
        (dict(D=-1e-12), "D"),
        (dict(k=0.0), "k"),
    ],
)
def test_invalid_parameters_are_rejected_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"parameter {name}="):
        jn.simulate(P(**kw), n=16, t_end_h=1.0 / jn.PER_HOUR, config=jn.SimConfig(box=4.0))


def test_unpackable_density_is_rejected_naming_the_limit():
    with pytest.raises(ValueError, match="jamming"):
        jn.init_state(0, n=64, box=4.0)


def test_simulate_ensemble_rejects_invalid_rows():
    state, _ = layers(N64, BOX8, jnp.float64)
    rows = [P(alpha=-0.1)] + [BASE] * (BATCH - 1)
    states = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *([state] * BATCH))
    with pytest.raises(ValueError, match="alpha"):
        jn.simulate_ensemble(
            jn.stack(rows), states, t_end_h=T_END / jn.PER_HOUR, config=config(jnp.float64, BOX8)
        )


@pytest.mark.parametrize("devices", ["gpu0", [], [0, 1]])
def test_simulate_ensemble_rejects_bad_devices(devices):
    state, _ = layers(N64, BOX8, jnp.float64)
    states = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *([state] * BATCH))
    with pytest.raises(ValueError, match="devices="):
        jn.simulate_ensemble(
            BASE,
            states,
            t_end_h=T_END / jn.PER_HOUR,
            config=config(jnp.float64, BOX8),
            devices=devices,
        )


# ---------------------------------------------------------------------------------------
# continuum: dispersion relation at q → 0 and q → ∞, stiff Ẽ/α̃, near-concentration
# ---------------------------------------------------------------------------------------

CONTINUUM_SETS = {
    "bridge": dict(),
    "stiff E/alpha = 1e12": dict(E=1e8, alpha=1e-4),
    "soft E/alpha = 1e-12": dict(E=1e-6, alpha=1e6),
    "fast relaxation C = 1e6": dict(C=1e6),
}


def _rates(q, kw, dtype):
    p = cm.MaxwellParams(**kw).astype(dtype)
    sp, sm = cm.dispersion_relation(jnp.asarray(q, dtype), p)
    E, C, alpha, rho0, F = (float(getattr(p, k)) for k in ("E", "C", "alpha", "rho0", "F_star"))
    return np.asarray(sp, np.float64), np.asarray(sm, np.float64), (E, C, alpha, rho0, F)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("name", sorted(CONTINUUM_SETS))
def test_dispersion_small_q_asymptote(name, dtype):
    # s+ = (σ*'ρ0/α̃) q² (1 + O(q²)) and s− = −C̃ − (Ẽ/α̃) q² − s+ (Vieta, D = 0)
    kw = CONTINUUM_SETS[name]
    q = np.logspace(-150, -8, 30) if dtype == jnp.float64 else np.logspace(-15, -6, 10)
    sp, sm, (E, C, alpha, rho0, F) = _rates(q, kw, dtype)
    q2 = np.asarray(jnp.asarray(q, dtype), np.float64) ** 2
    rtol = 1e-12 if dtype == jnp.float64 else 1e-5
    corr = q2 * (E / alpha / C + F * rho0 / alpha / C)  # relative O(q²) correction
    ok = corr < rtol / 10
    assert ok.sum() >= 5
    np.testing.assert_allclose(sp[ok], F * rho0 / alpha * q2[ok], rtol=rtol)
    np.testing.assert_allclose(sm[ok], -C - E / alpha * q2[ok] - sp[ok], rtol=rtol)
    sp0, sm0, _ = _rates([0.0], kw, dtype)
    assert sp0[0] == 0.0 and sm0[0] == pytest.approx(-C, rel=rtol)


def _q_large(dtype, kw):
    """Large q for which q², Ẽq²/α̃ and 2aq² (a = C̃σ*'ρ0/α̃) are still representable."""
    p = cm.MaxwellParams(**kw)
    a = float(p.C) * float(p.F_star) * float(p.rho0) / float(p.alpha)
    scale = max(1.0, float(p.E) / float(p.alpha), 2 * abs(a))
    big = math.sqrt(float(np.finfo(dtype).max) / scale) / 10
    return np.logspace(math.log10(big) - 8, math.log10(big), 9)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("name", sorted(CONTINUUM_SETS))
def test_dispersion_large_q_asymptote(name, dtype):
    # s+ → C̃σ*'ρ0/Ẽ (the plateau) and s− ≈ −(Ẽ/α̃) q², finite while q² is representable
    kw = CONTINUUM_SETS[name]
    q = _q_large(dtype, kw)
    sp, sm, (E, C, alpha, rho0, F) = _rates(q, kw, dtype)
    assert np.all(np.isfinite(sp)) and np.all(np.isfinite(sm))
    plateau = C * F * rho0 / E
    q2 = q**2
    rel = (C * alpha / (E * q2)) * (1 + F * rho0 / E)  # O(1/q²) approach to the plateau
    rtol = 1e-10 if dtype == jnp.float64 else 1e-5
    ok = rel < rtol / 10
    assert ok.sum() >= 3
    np.testing.assert_allclose(sp[ok], plateau, rtol=rtol)
    np.testing.assert_allclose(sm[ok], -(C + E / alpha * q2[ok]) - sp[ok], rtol=rtol)
    assert float(cm.growth_rate_plateau(cm.MaxwellParams(**kw))) == pytest.approx(plateau)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["f64", "f32"])
def test_dispersion_at_overflowing_q_returns_the_plateau(dtype):
    q = [1e160, 1e300, np.inf] if dtype == jnp.float64 else [1e20, 1e30, np.inf]
    sp, sm, (E, C, alpha, rho0, F) = _rates(q, {}, dtype)
    assert np.all(np.isfinite(sp)), sp
    np.testing.assert_allclose(sp, C * F * rho0 / E, rtol=1e-6)
    assert np.all(sm < 0)


def _x(n, length=2 * np.pi):
    return (np.arange(n) + 0.5) * length / n


def _assert_clean(sol):
    for arr in (sol.rho, sol.sigma, sol.v, sol.mass, sol.rho_final):
        assert bool(jnp.all(jnp.isfinite(arr)))
    assert float(jnp.min(sol.rho)) >= 0.0
    m = np.asarray(sol.mass)
    assert np.max(np.abs(m / m[0] - 1)) <= 1e-12


def test_near_concentration_is_flagged_by_the_density_cap():
    cm.limit_blas_threads(1)
    n = 32
    rho0 = 1 + 0.3 * np.cos(_x(n))
    sol = cm.solve(cm.MaxwellParams(), rho0, None, 200.0, solver="tsit5", n_save=21)
    rep = sol.report
    # default cap 20 × mean: reached at t ≈ 27 (finite-time aggregation, D_rho unset)
    assert rep.stopped_early and rep.concentrated and int(rep.code) == 1
    assert rep.reason.startswith("density cap")
    assert "D_rho" in str(rep) and "stopped at t=" in str(rep)
    assert float(rep.rho_max) >= float(rep.rho_cap) == pytest.approx(20.0)
    assert 0 < float(rep.t_stop) < 200.0
    valid = np.asarray(sol.valid)
    assert valid[0] and not valid[-1]
    assert np.all(valid == (np.asarray(sol.ts) <= float(rep.t_stop)))
    _assert_clean(sol)
    # an unreachable cap (above mass/dx, everything in one cell) lets the aggregate
    # collapse onto one grid cell; the run "completes" without NaN, and the report's
    # max rho shows the grid-limited peak
    sol = cm.solve(cm.MaxwellParams(), rho0, None, 200.0, solver="tsit5", n_save=21, rho_cap=1e12)
    rep = sol.report
    dx = 2 * np.pi / n
    assert not rep.stopped_early
    assert 0.99 * float(sol.mass[0]) / dx <= float(rep.rho_max) <= float(sol.mass[0]) / dx
    _assert_clean(sol)


def test_stiff_stress_diffusion_explicit_solver_reports_max_steps():
    # Ẽ/α̃ = 1e8: explicit stability needs dt ~ α̃dx²/Ẽ ~ 4e-11, so tsit5 exhausts its
    # step budget; the report says so and the returned fields stay finite
    n = 32
    rho0 = 1 + 0.3 * np.cos(_x(n))
    p = cm.MaxwellParams(E=1e6, alpha=1e-2)
    sol = cm.solve(p, rho0, None, 1.0, solver="tsit5", n_save=3, max_steps=500)
    rep = sol.report
    assert rep.stopped_early and not rep.concentrated and int(rep.code) == 4
    assert "max_steps reached" in str(rep)
    assert bool(jnp.all(jnp.isfinite(sol.rho)))
    assert np.asarray(sol.valid).tolist() == [True, False, False]


@pytest.mark.slow
def test_stiff_stress_diffusion_implicit_solver_completes():
    cm.limit_blas_threads(1)
    n = 32
    rho0 = 1 + 0.3 * np.cos(_x(n))
    sol = cm.solve(cm.MaxwellParams(E=1e6, alpha=1e-2), rho0, None, 2.0, n_save=3)
    assert not sol.report.stopped_early
    _assert_clean(sol)
    assert int(sol.stats["num_steps"]) < 200


# ---------------------------------------------------------------------------------------
# the measured matrix for docs/stability.md
# ---------------------------------------------------------------------------------------


def _short_error(o: Outcome) -> str:
    if o.error is None:
        return "finished"
    t = re.search(r"t = ([0-9.e+-]+)", o.error).group(1)
    if "did not converge" in o.error:
        return f"stopped t = {t}: equilibrium did not converge (residual {o.stop_residual:.1e})"
    if "neighbour search" in o.error:
        return f"stopped t = {t}: neighbour search overflowed"
    return f"stopped t = {t}: {o.error[:60]}"


def print_matrix():  # pragma: no cover - documentation helper
    jax.config.update("jax_enable_x64", True)
    runs = [
        ("float64", "exact", F64_LIGHT + F64_HEAVY, dict(dtype=jnp.float64, n=N64, box=BOX8)),
        ("float64", "exact", F64_FAIL, dict(dtype=jnp.float64, n=N64, box=BOX8)),
        ("float64", "exact", F64_NOISE, dict(dtype=jnp.float64, n=N64, box=BOX8)),
        *[
            (
                "float64",
                "exact",
                [Case(f"k = {k:g}", P(k=k))],
                dict(dtype=jnp.float64, n=N64, box=BOX8),
            )
            for k in (1e6, 1e7, 1e8)
        ],
        ("float64", "leap", LEAP, dict(dtype=jnp.float64, n=36, box=6.0, leap_tau=0.5)),
        ("float32", "exact", F32, dict(dtype=jnp.float32, n=36, box=6.0)),
        ("float32", "exact", F32_FAIL, dict(dtype=jnp.float32, n=36, box=6.0)),
        *[
            (
                "float32",
                "exact",
                [Case(f"k = {k:g}", P(k=k))],
                dict(dtype=jnp.float32, n=36, box=6.0),
            )
            for k in (100.0, 1e3)
        ],
        ("float32", "leap", LEAP, dict(dtype=jnp.float32, n=36, box=6.0, leap_tau=0.5)),
    ]
    header = (
        "| case | dtype | mode | N, L | outcome | max residual | min ℓ | removals | "
        "insertions | steps | max F/F0 | links at end |"
    )
    print(header)
    print("|" + " --- |" * 12)
    for _dtype, _mode, cases, kw in runs:
        t0 = time.perf_counter()
        for o in run_matrix(cases, **kw):
            min_ell = "–" if math.isinf(o.min_ell) else f"{o.min_ell:.3g}"
            print(
                f"| {o.case} | {o.dtype} | {o.mode} | {kw['n']}, {kw['box']:g} | "
                f"{_short_error(o)} | {o.max_residual:.1e} | {min_ell} | "
                f"{o.removals} | {o.insertions} | {o.steps} | "
                f"{o.max_tension_over_F0:.3g} | {o.n_links} |",
                flush=True,
            )
        print(f"<!-- {time.perf_counter() - t0:.0f} s -->", file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    print_matrix()
