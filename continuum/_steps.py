"""A Courant step-size controller for the method-of-lines model.

Why not a PID controller or constant steps:

* Constant steps must be chosen before the run, but the step that an explicit scheme can
  take is set by the fastest speed on the grid, and that speed grows as a band
  contracts. With the substrate spring and density-scaled coefficients (the aggregate
  that matches the particle model, docs/fitting.md), the near-empty background next to a
  contracting band moves at up to |v|/dx ≈ 120 per time unit (the band's edge at ~2), so
  a constant step of 0.01 that starts well inside the Courant limit crosses it after
  1.2 h at one of the cross-validation truths and the density goes negative.
* An error-controlled (PID) step follows the limit, but it finds it by rejecting steps
  (956 rejections in 2,585 steps on the same run, at rtol 1e-6), and each rejection is a
  discontinuity of the solution in the parameters: the loss of a fit then carries
  step-selection noise that stalls line searches (docs/fitting.md, "Solver").

This controller sets every step from the state it starts from:
dt = min(courant · dx / max|v|, cfl / λ_lin, dt_max), with λ_lin the fastest decay rate
of the linearised operator at the grid's Nyquist mode (:func:`stiffest_rate`). The step
sizes are then continuous functions of the parameters (the last step is clipped to the
end time, so the step count changing adds no jump either), and the gradient, taken with
the step sizes held fixed, is the derivative of the discrete solution at that step
sequence (measured 1e-4 to 1e-3 from converged derivatives at smooth points, 3 % at a
collapsing band; docs/fitting.md). A step that produces a non-finite state is rejected
and retried at half the step; wrapped in :class:`NonNegative`, so is one that ends
with a negative density. Rejections are a safety net rather than the rule.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ._discretise import Grid, _stress_laplacian_and_v
from ._params import MaxwellParams

__all__ = ["CourantController", "NonNegative", "stiffest_rate"]


def stiffest_rate(params: MaxwellParams, grid: Grid):
    """Fastest decay rate of the linearised semi-discrete operator (1/time).

    The stress mode of wavenumber q decays at λ(q) = a/α̃ + C̃ (1 − a/(k0 ρ0)) with
    a = Ẽq²/(1 + ℓ²q²), ℓ² = Ẽ/(k0 ρ0): the stress diffusion, screened by the
    substrate spring, and the part of the relaxation that the anchors do not take up
    (without the spring, k0 → ∞: a = Ẽq², λ = Ẽq²/α̃ + C̃). λ is linear in a, so its
    largest value on the grid is at q = 0 (C̃) or at the Nyquist mode, where the 3-point
    Laplacian gives q² = 4/dx². Cell diffusion adds 4 D_ρ/dx². Density-scaled
    coefficients leave this unchanged, since Ẽ(ρ)/α̃(ρ) and Ẽ(ρ)/(k0 ρ) do not depend on
    ρ (up to the face average, a factor ≤ 2 at a sharp edge). Checked against the
    eigenvalues of the right-hand side's Jacobian (tests/test_continuum_steps.py).

    Args:
        params: the model.
        grid: the grid (its ``dx``).

    Returns:
        λ, a scalar.
    """
    q2 = 4.0 / grid.dx**2
    if params.k0 is None:
        lam = params.E * q2 / params.alpha + params.C
    else:
        stiff = params.k0 * params.rho0
        a = params.E * q2 / (1.0 + params.E * q2 / stiff)
        lam = jnp.maximum(params.C, a / params.alpha + params.C * (1.0 - a / stiff))
    if params.D_rho is not None:
        lam = lam + params.D_rho * q2
    return lam


class CourantController(diffrax.AbstractStepSizeController):
    """Steps at a Courant number and a stability fraction of the linear rates.

    dt = min(``courant`` · dx / max_f |v_f|, ``cfl`` / :func:`stiffest_rate`, ``dt_max``),
    evaluated at the state each step starts from, with the step sizes outside the
    gradient (``jax.lax.stop_gradient``). It reads ``(params, grid)`` from the solve's
    ``args``, so it works for any :class:`continuum.MaxwellParams`, with or without the
    spring and with either coefficient choice. Use it with an explicit solver
    (``"tsit5"``), wrapped in :class:`NonNegative`: ``continuum.solve(..., solver="tsit5",
    stepsize_controller=NonNegative(CourantController()), reject_negative=False)``.

    Attributes:
        courant: the largest |v| dt / dx (default 0.5). On the hardest of the 9
            cross-validation truths (docs/fitting.md) constant steps blew up where they
            reached 1.12; at 0.5 the rates are within 8e-7 of a PID solve at rtol 1e-9,
            with no rejected step.
        cfl: the largest λ_lin dt (default 1; Tsit5 is stable up to ~3.4 on the
            negative real axis).
        dt_max: the largest step (time units; default 0.02, as the continuum route
            uses): with larger steps the rates stay converged but their derivatives do
            not (docs/fitting.md, "Solver: Courant steps").
        dtmin: a step that halving after a rejection brings below this stops the run
            with ``diffrax.RESULTS.dt_min_reached``.
        growth: the largest ratio of one step to the one before (default 2), so that a
            state where v happens to vanish does not set a huge step.
    """

    courant: float = 0.5
    cfl: float = 1.0
    dt_max: float = 0.02
    dtmin: float = 1e-9
    growth: float = 2.0

    def __check_init__(self):
        for name, ok, want in (
            ("courant", 0 < self.courant <= 2.0, "in (0, 2]"),
            ("cfl", 0 < self.cfl <= 3.0, "in (0, 3] (Tsit5 is unstable above ~3.4)"),
            ("dt_max", self.dt_max > 0, "> 0"),
            ("dtmin", self.dtmin > 0, "> 0"),
            ("growth", self.growth > 1, "> 1"),
        ):
            if not ok:
                raise ValueError(
                    f"CourantController: {name}={getattr(self, name)!r} must be {want}."
                )

    def wrap(self, direction):
        return self

    def _dt(self, y, args):
        params, grid = args
        rho, sigma = y
        relax = params.C * (sigma - params.sigma_star(rho))
        v, _ = _stress_laplacian_and_v(sigma, params, grid, relax, rho)
        vmax = jnp.max(jnp.abs(v))
        tiny = jnp.finfo(jnp.result_type(vmax)).tiny
        dt = jnp.minimum(self.courant * grid.dx / jnp.maximum(vmax, tiny), self.dt_max)
        dt = jnp.minimum(dt, self.cfl / stiffest_rate(params, grid))
        return jax.lax.stop_gradient(dt)

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        del terms, func, error_order
        dt = self._dt(y0, args)
        if dt0 is not None:
            dt = jnp.minimum(dt, dt0)
        dt = jnp.asarray(dt, jnp.result_type(t0, t1))
        return t0 + dt, dt

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        del y0, error_order, controller_state
        leaves = jax.tree_util.tree_leaves(y1_candidate)
        if y_error is not None:
            leaves = leaves + jax.tree_util.tree_leaves(y_error)
        ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
        dt_prev = t1 - t0
        # A rejected candidate is not finite, so the next step is taken from a guard copy.
        safe = jax.tree_util.tree_map(lambda a: jnp.where(ok, a, jnp.ones_like(a)), y1_candidate)
        dt_next = jnp.minimum(self._dt(safe, args), self.growth * dt_prev)
        dt_next = jnp.where(ok, dt_next, 0.5 * dt_prev).astype(dt_prev.dtype)
        t_start = jnp.where(ok, t1, t0)
        result = diffrax.RESULTS.where(
            ok | (dt_next >= self.dtmin),
            diffrax.RESULTS.successful,
            diffrax.RESULTS.dt_min_reached,
        )
        return ok, t_start, t_start + dt_next, False, dt_next, result


class NonNegative(diffrax.AbstractStepSizeController):
    """Wraps a step-size controller so that no accepted step ends with a negative density.

    A candidate whose density (``y[0]``) has a negative entry is rejected and retried
    from the same start at half the step, with the wrapped controller's state left as it
    was. This replaces ``continuum.solve(reject_negative=True)`` where gradients are
    needed: that flag rejects by making the vector field NaN at a negative stage, and
    the NaN primal makes reverse-mode gradients NaN at every rejection (measured: a NaN
    Jacobian at cross-validation point 6 with PID steps), while here every stage stays
    finite. Stages may dip below zero by an error-controlled amount; the right-hand
    side is finite there. Pass ``reject_negative=False`` to :func:`continuum.solve`
    with it.

    Attributes:
        controller: the wrapped controller, e.g. ``diffrax.PIDController(...)``.
    """

    controller: diffrax.AbstractStepSizeController

    def wrap(self, direction):
        return NonNegative(self.controller.wrap(direction))

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        return self.controller.init(terms, t0, t1, y0, dt0, args, func, error_order)

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        keep, t_start, t_next, jump, state, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
        )
        neg = jnp.any(y1_candidate[0] < 0)
        keep = keep & ~neg
        t_start = jnp.where(neg, t0, t_start)
        t_next = jnp.where(neg, t0 + 0.5 * (t1 - t0), t_next)

        def pick(old, new):
            return jnp.where(neg, old, new) if eqx.is_array(new) else new

        state = jax.tree_util.tree_map(pick, controller_state, state)
        return keep, t_start, t_next, jump, state, result
