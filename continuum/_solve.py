"""Time integration of the semi-discrete model with diffrax, with concentration detection."""

from __future__ import annotations

import math
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._discretise import Grid, rhs, rhs_explicit, rhs_implicit, velocity
from ._misc import is_concrete
from ._params import MaxwellParams
from ._results import RESULTS

__all__ = ["solve", "Solution", "ConcentrationReport", "make_solver", "SOLVERS", "DEFAULT_SOLVER"]

#: Solver names accepted by :func:`solve` (instances of diffrax solvers work too).
SOLVERS = ("tsit5", "kvaerno5", "kencarp4")
#: Default chosen by measurement (``benchmarks/continuum_tradeoff.py``, table in
#: ``docs/continuum.md``).
DEFAULT_SOLVER = "kvaerno5"

_IMEX = (diffrax.KenCarp3, diffrax.KenCarp4, diffrax.KenCarp5, diffrax.Sil3)

# Reason codes of ConcentrationReport (see :class:`continuum.RESULTS`).
_COMPLETED, _CAP, _NONFINITE, _DTMIN, _MAXSTEPS, _FAILED = (int(r) for r in RESULTS)


def make_solver(
    name: str | diffrax.AbstractSolver, rtol: float = 1e-6, atol: float = 1e-9, dtype=None
):
    """Returns a diffrax solver for ``"tsit5"`` / ``"kvaerno5"`` / ``"kencarp4"`` or passes
    an instance through.

    Implicit solvers get a chord root finder with tolerances 1e3 × (rtol, atol), capped at
    (1e-3, 1e-6). With diffrax's default (the step tolerances themselves) the chord
    iteration on the ill-conditioned matrix I − hγJ (cond ~ h·4Ẽ/(α̃dx²)) reports
    non-convergence, every step is rejected and the step size collapses (measured: 300
    steps to reach t = 1e-5 instead of 20 steps to t = 5). The measured errors in
    ``docs/continuum.md`` include the effect of the looser chord tolerance.

    With ``dtype`` given, the chord tolerances are also kept at >= 100 machine epsilons of
    it: in float32 an absolute chord tolerance of 1e-6 on O(1-20) mode amplitudes is below
    the resolution of the numbers themselves (eps 1.2e-7 per unit), the chord iteration
    cannot converge, and the step size collapses (measured: the float32 dispersion check at
    q = 0.05, rtol 1e-4, ran out of 20,000 and of 100,000 steps; with the floor it takes
    the same rates as tsit5 to 5e-4). float64 is unaffected (the floor is 2e-14).
    """
    if isinstance(name, diffrax.AbstractSolver):
        return name
    table = {"tsit5": diffrax.Tsit5, "kvaerno5": diffrax.Kvaerno5, "kencarp4": diffrax.KenCarp4}
    if name not in table:
        raise ValueError(
            f"solve: solver={name!r} is unknown; use one of {SOLVERS} or a diffrax solver."
        )
    if name == "tsit5":
        return diffrax.Tsit5()
    floor = 0.0 if dtype is None else 100 * float(jnp.finfo(dtype).eps)
    root = diffrax.VeryChord(
        rtol=max(min(1e-3, 1e3 * rtol), floor), atol=max(min(1e-6, 1e3 * atol), floor)
    )
    return table[name](root_finder=root)


def _reject_negative(f):
    # The semi-discrete flow keeps ρ ≥ 0, but an adaptive Runge–Kutta step can undershoot
    # where ρ decays to 0 between aggregates (measured: min ρ = −6e-7 at rtol 1e-6). A NaN
    # vector field makes diffrax's PID controller reject the step and shrink dt, so
    # accepted states (and all stages) stay non-negative.
    def g(t, y, args):
        out = f(t, y, args)
        bad = jnp.any(y[0] < 0)
        return jax.tree_util.tree_map(lambda o: jnp.where(bad, jnp.nan, o), out)

    return g


def make_terms(solver, reject_negative: bool = True):
    """ODE terms for ``solver``: IMEX solvers get (explicit advection, implicit rest)."""
    wrap = _reject_negative if reject_negative else (lambda f: f)
    if isinstance(solver, _IMEX):
        return diffrax.MultiTerm(
            diffrax.ODETerm(wrap(rhs_explicit)), diffrax.ODETerm(wrap(rhs_implicit))
        )
    return diffrax.ODETerm(wrap(rhs))


class ConcentrationReport(eqx.Module):
    """Why and where the integration stopped. Array fields work under jit/grad; the
    string properties need concrete values.

    Attributes:
        code: 0 completed, 1 density cap, 2 non-finite state, 3 step-size collapse,
            4 max_steps, 5 other solver failure.
        t_stop: time the integration ended (t_end when completed).
        x_peak: position of max ρ at ``t_stop``.
        rho_max: max ρ at ``t_stop``.
        rho_cap: the cap used.
    """

    code: jax.Array
    t_stop: jax.Array
    x_peak: jax.Array
    rho_max: jax.Array
    rho_cap: jax.Array

    @property
    def stopped_early(self) -> bool:
        return int(self.code) != _COMPLETED

    @property
    def concentrated(self) -> bool:
        """True if the density cap or a step-size collapse stopped the run."""
        return int(self.code) in (_CAP, _DTMIN, _NONFINITE)

    @property
    def reason(self) -> str:
        return RESULTS(int(self.code)).message

    def __str__(self) -> str:
        c = int(self.code)
        if c == _COMPLETED:
            return f"completed at t={float(self.t_stop):.6g}; max rho={float(self.rho_max):.6g}"
        msg = (
            f"stopped at t={float(self.t_stop):.6g}: {self.reason}; max rho="
            f"{float(self.rho_max):.6g} (cap {float(self.rho_cap):.6g}) at x="
            f"{float(self.x_peak):.6g}."
        )
        if c in (_CAP, _DTMIN, _NONFINITE):
            msg += (
                " Without cell diffusion the model concentrates into ever sharper peaks"
                " (finite-time aggregation); set D_rho or a saturating stress law to"
                " regularise, or refine the grid."
            )
        return msg


class Solution(eqx.Module):
    """Output of :func:`solve`.

    Attributes:
        ts: save times, shape (T,).
        rho: density, shape (T, N) (cells/length). Rows after an early stop repeat the
            last valid state (see ``valid``); never NaN.
        sigma: stress, shape (T, N) (force).
        v: face velocities, shape (T, N + 1), faces at ``x_faces``.
        x: cell centres, shape (N,). x_faces: faces, shape (N + 1,).
        valid: shape (T,), False for save times after an early stop.
        t_final, rho_final, sigma_final: state where the integration ended.
        mass: Σ ρ dx at each save time, shape (T,).
        report: :class:`ConcentrationReport`.
        stats: diffrax statistics (num_steps, num_accepted_steps, ...).
        result: the raw ``diffrax.RESULTS``.
    """

    ts: jax.Array
    rho: jax.Array
    sigma: jax.Array
    v: jax.Array
    x: jax.Array
    x_faces: jax.Array
    valid: jax.Array
    t_final: jax.Array
    rho_final: jax.Array
    sigma_final: jax.Array
    mass: jax.Array
    report: ConcentrationReport
    stats: dict
    result: Any


def _validate_fields(rho0_field, sigma0_field):
    rho = jnp.asarray(rho0_field)
    if rho.ndim != 1:
        raise ValueError(f"solve: rho0_field must be 1D with shape (N,), got shape {rho.shape}.")
    if is_concrete(rho):
        r = np.asarray(rho)
        if not np.all(np.isfinite(r)):
            raise ValueError("solve: rho0_field contains non-finite entries; all must be finite.")
        if np.any(r < 0):
            raise ValueError(
                f"solve: rho0_field has negative entries (min {r.min()!r}); densities must be >= 0."
            )
        if not np.any(r > 0):
            raise ValueError("solve: rho0_field is identically zero; total mass must be > 0.")
    if sigma0_field is not None:
        sig = jnp.asarray(sigma0_field)
        if sig.shape != rho.shape:
            raise ValueError(
                f"solve: sigma0_field shape {sig.shape} does not match rho0_field shape "
                f"{rho.shape}."
            )
        if is_concrete(sig) and not np.all(np.isfinite(np.asarray(sig))):
            raise ValueError("solve: sigma0_field contains non-finite entries.")


@eqx.filter_jit
def _integrate(
    params, grid, y0, t_end, ts, solver, controller, dt0, max_steps, rho_cap, adjoint, reject_neg
):
    terms = make_terms(solver, reject_neg)

    def cond_fn(t, y, args, **kwargs):
        rho, sigma = y
        finite = jnp.all(jnp.isfinite(rho)) & jnp.all(jnp.isfinite(sigma))
        return (~finite) | (jnp.max(rho) > rho_cap)

    sol = diffrax.diffeqsolve(
        terms,
        solver,
        t0=jnp.zeros((), t_end.dtype),
        t1=t_end,
        dt0=dt0,
        y0=y0,
        args=(params, grid),
        # A SubSaveAt for t1 records the state at a terminating event (a plain t1=True
        # alongside ts does not).
        saveat=diffrax.SaveAt(subs=(diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True))),
        stepsize_controller=controller,
        max_steps=max_steps,
        event=diffrax.Event(cond_fn),
        adjoint=adjoint,
        throw=False,
    )
    (rho_s, sig_s), (rho_e, sig_e) = sol.ys
    rho_f, sig_f, t_f = rho_e[-1], sig_e[-1], sol.ts[1][-1]
    final_ok = jnp.all(jnp.isfinite(rho_f)) & jnp.all(jnp.isfinite(sig_f))
    # diffrax fills rows after a terminating event with inf; rows saved up to the stop
    # time are finite unless the state itself blew up.
    row_ok = (
        jnp.all(jnp.isfinite(rho_s), axis=1) & jnp.all(jnp.isfinite(sig_s), axis=1) & (ts <= t_f)
    )
    row_ok = row_ok.at[0].set(True)
    idx = jax.lax.cummax(jnp.where(row_ok, jnp.arange(ts.shape[0]), 0))
    last_ok = idx[-1]
    rho_fill = jnp.where(final_ok, rho_f, rho_s[last_ok])
    sig_fill = jnp.where(final_ok, sig_f, sig_s[last_ok])
    t_f = jnp.where(final_ok, t_f, ts[last_ok])
    rho_out = jnp.where(row_ok[:, None], rho_s, rho_fill[None])
    sig_out = jnp.where(row_ok[:, None], sig_s, sig_fill[None])
    # Never leak non-finite numbers even in the (defensive) case the first rows are bad.
    rho_out = jnp.nan_to_num(rho_out, nan=0.0, posinf=0.0, neginf=0.0)
    sig_out = jnp.nan_to_num(sig_out, nan=0.0, posinf=0.0, neginf=0.0)

    R = diffrax.RESULTS
    event = sol.result == R.event_occurred
    code = jnp.where(
        sol.result == R.successful,
        _COMPLETED,
        jnp.where(
            event,
            jnp.where(final_ok, _CAP, _NONFINITE),
            jnp.where(
                sol.result == R.dt_min_reached,
                _DTMIN,
                jnp.where(sol.result == R.max_steps_reached, _MAXSTEPS, _FAILED),
            ),
        ),
    )
    ipk = jnp.argmax(rho_fill)
    report = ConcentrationReport(
        code=code,
        t_stop=t_f,
        x_peak=grid.x[ipk].astype(t_f.dtype),
        rho_max=rho_fill[ipk],
        rho_cap=jnp.asarray(rho_cap, rho_fill.dtype),
    )
    return rho_out, sig_out, row_ok, t_f, rho_fill, sig_fill, report, sol.stats, sol.result


def solve(
    params: MaxwellParams,
    rho0_field,
    sigma0_field=None,
    t_end: float = 1.0,
    *,
    length: float = 2 * math.pi,
    bc: str = "periodic",
    ts=None,
    n_save: int = 51,
    solver: str | diffrax.AbstractSolver = DEFAULT_SOLVER,
    stepsize_controller: diffrax.AbstractStepSizeController | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    dt0: float | None = None,
    dtmin: float | None = None,
    max_steps: int = 100_000,
    rho_cap: float | None = None,
    theta: float = 1.5,
    adjoint: diffrax.AbstractAdjoint | None = None,
    reject_negative: bool = True,
) -> Solution:
    """Integrates the Maxwell-fluid model by the method of lines.

    Equations (paper, "Linear stability analysis"): ∂σ/∂t = Ẽ∂v/∂x − C̃(σ − σ*(ρ)),
    ∂σ/∂x = α̃v, ∂ρ/∂t + ∂(vρ)/∂x = D_ρ∂²ρ/∂x² (D_ρ only if ``params.D_rho`` is set).
    Discretisation: :mod:`continuum._discretise`.

    Args:
        params: model parameters (``params.rho0`` is not used here; the field is).
        rho0_field: initial density, shape (N,), N >= 8, finite and >= 0.
        sigma0_field: initial stress, shape (N,); default σ*(rho0_field) (locally relaxed).
        t_end: final time (> 0).
        length: domain length L (cell centres at (i + 1/2) L/N).
        bc: ``"periodic"`` or ``"noflux"``.
        ts: save times in [0, t_end] (shape (T,)); default ``n_save`` equispaced times.
        solver: ``"kvaerno5"`` (default, chosen by measurement: stiff stress diffusion
            and robust positivity), ``"tsit5"`` (explicit; cheap for short runs on coarse
            grids), ``"kencarp4"`` (IMEX: nonlinear advection explicit, stress,
            relaxation, diffusion and the linear flux ρ̄v implicit; fastest on smooth
            runs but collapses its step size once ρ → 0 between aggregates) or any
            diffrax solver.
        stepsize_controller: default ``PIDController(rtol, atol, dtmin=dtmin,
            force_dtmin=False)`` so that a collapsing step size stops the run.
        rtol, atol: tolerances of the default controller.
        dt0: initial step (default: diffrax's automatic choice).
        dtmin: step-size collapse threshold (default 1e-10·t_end).
        max_steps: diffrax step budget.
        rho_cap: density at which the run stops as "concentrated" (a diffrax Event).
            Default 20 × the mean of ``rho0_field``.
        theta: minmod parameter in [1, 2].
        adjoint: diffrax adjoint (default ``RecursiveCheckpointAdjoint``) for gradients.
        reject_negative: reject (and retry with a smaller dt) any step whose stages
            have a negative density, so the returned ρ is >= 0. Costs extra rejected
            steps once ρ decays towards 0 between aggregates.

    Returns:
        :class:`Solution`. It never contains NaN/inf: after an early stop (see
        ``solution.report``) the remaining rows repeat the last valid state.

    Raises:
        ValueError: bad shapes, negative/non-finite initial density, grid too small,
            t_end <= 0, unknown solver or bc.
    """
    _validate_fields(rho0_field, sigma0_field)
    rho = jnp.asarray(rho0_field)
    if not jnp.issubdtype(rho.dtype, jnp.floating):
        rho = rho.astype(float)
    dtype = rho.dtype
    grid = Grid(rho.shape[0], jnp.asarray(length, dtype), bc, theta)
    sigma = (
        params.sigma_star(rho).astype(dtype)
        if sigma0_field is None
        else jnp.asarray(sigma0_field, dtype)
    )
    if is_concrete(t_end) and not (np.isfinite(float(t_end)) and float(t_end) > 0):
        raise ValueError(f"solve: t_end={t_end!r} must be a finite number > 0.")
    if int(max_steps) < 1:
        raise ValueError(f"solve: max_steps={max_steps!r} must be >= 1.")
    t_end_a = jnp.asarray(t_end, dtype)
    if ts is None:
        if int(n_save) < 2:
            raise ValueError(f"solve: n_save={n_save!r} must be >= 2.")
        ts_a = jnp.linspace(0.0, 1.0, int(n_save), dtype=dtype) * t_end_a
    else:
        ts_a = jnp.asarray(ts, dtype)
        if ts_a.ndim != 1 or ts_a.shape[0] < 1:
            raise ValueError(f"solve: ts must be a non-empty 1D array, got shape {ts_a.shape}.")
        if is_concrete(ts_a) and is_concrete(t_end):
            t_np = np.asarray(ts_a)
            if np.any(np.diff(t_np) < 0) or t_np[0] < 0 or t_np[-1] > float(t_end) * (1 + 1e-12):
                raise ValueError("solve: ts must be non-decreasing and lie in [0, t_end].")
    solver_obj = make_solver(solver, rtol, atol, dtype)
    if params.k0 is not None and isinstance(solver_obj, _IMEX):
        raise ValueError(
            f"solve: params.k0 (the substrate spring) needs a non-IMEX solver, got {solver!r}: "
            "the IMEX split treats the velocity explicitly; use solver='tsit5' or 'kvaerno5'."
        )
    if params.coefficients != "uniform" and isinstance(solver_obj, _IMEX):
        raise ValueError(
            f"solve: params.coefficients={params.coefficients!r} needs a non-IMEX solver, got "
            f"{solver!r}: the IMEX split's implicit part is linear in uniform coefficients; "
            "use solver='tsit5' or 'kvaerno5'."
        )
    if stepsize_controller is None:
        dtm = 1e-10 * t_end_a if dtmin is None else dtmin
        # Stepping exactly to the save times keeps saved states off the dense
        # interpolant, which (unlike step endpoints) can undershoot ρ = 0.
        stepsize_controller = diffrax.ClipStepSizeController(
            diffrax.PIDController(rtol=rtol, atol=atol, dtmin=dtm, force_dtmin=False),
            step_ts=ts_a,
        )
    if rho_cap is None:
        rho_cap_a = 20.0 * jnp.mean(rho)
    else:
        if is_concrete(rho_cap) and not float(rho_cap) > 0:
            raise ValueError(f"solve: rho_cap={rho_cap!r} must be > 0.")
        rho_cap_a = jnp.asarray(rho_cap, dtype)
    if adjoint is None:
        adjoint = diffrax.RecursiveCheckpointAdjoint()
    dt0_a = None if dt0 is None else jnp.asarray(dt0, dtype)
    out = _integrate(
        params,
        grid,
        (rho, sigma),
        t_end_a,
        ts_a,
        solver_obj,
        stepsize_controller,
        dt0_a,
        int(max_steps),
        rho_cap_a,
        adjoint,
        bool(reject_negative),
    )
    rho_out, sig_out, valid, t_f, rho_f, sig_f, report, stats, result = out
    return Solution(
        ts=ts_a,
        rho=rho_out,
        sigma=sig_out,
        v=velocity(rho_out, sig_out, params, grid),
        x=grid.x.astype(dtype),
        x_faces=grid.x_faces.astype(dtype),
        valid=valid,
        t_final=t_f,
        rho_final=rho_f,
        sigma_final=sig_f,
        mass=jnp.sum(rho_out, axis=1) * grid.dx,
        report=report,
        stats=stats,
        result=result,
    )
