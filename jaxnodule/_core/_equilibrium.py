"""Mechanical equilibrium: minimise the energy over the free degrees of freedom.

The quasi-static model (paper, "Computational model") has no dynamics of its own: after
every change of links, rest lengths or anchors the layer is at force and torque balance.
:func:`solve_equilibrium` finds that state with a minimiser from :mod:`._minimise` and is
differentiable with respect to everything the energy closes over (parameters, rest
lengths, anchors, fixed positions) by implicit differentiation (``lax.custom_root``): the
derivative of the root x*(θ) of ∇ₓE(x*, θ) = 0 is −H⁻¹ ∂θ∇ₓE, with H solved by conjugate
gradients on Hessian-vector products. No derivative flows through the solver iterations.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.sparse.linalg import cg

from ._energy import Mechanisms, Pairs, energy_fn, link_trig, pack, unpack
from ._hessian import assembled_hessian
from ._minimise import NewtonCG, SolverInfo
from ._params import Params
from ._precondition import diagonal_estimate
from ._state import Links, Particles


class TangentSolve(NamedTuple):
    """Settings of the linear solve used by implicit differentiation.

    Attributes:
        tol: relative CG tolerance.
        max_iter: maximum CG iterations.
    """

    tol: float = 1e-10
    max_iter: int = 2000


def _restricted(energy, free, x_hold, args):
    mask = free[:, None].astype(x_hold.dtype)

    def fun_free(y):
        # Fixed rows of y are ignored, so the gradient vanishes there by construction.
        return energy(mask * y + (1 - mask) * x_hold, *args)

    return fun_free, mask


def _root_fn(energy, free, x_hold, args, z):
    """F(z) = P∇E + (1 − P)(z − x_hold); zero exactly at the constrained equilibrium.

    Its Jacobian P H P + (1 − P) is symmetric, so CG applies to the tangent system.
    """
    fun_free, mask = _restricted(energy, free, x_hold, args)
    return jax.grad(fun_free)(z) + (1 - mask) * (z - x_hold)


def _restricted_hessian(hess, free, x_hold, args):
    """The assembled Hessian of the restricted energy: P H P, at mask·y + (1 − mask)·x_hold."""
    mask = free[:, None].astype(x_hold.dtype)

    def hess_free(y):
        mv = hess(mask * y + (1 - mask) * x_hold, *args)
        return lambda v: mask * mv(mask * v)

    return hess_free


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2, 3, 4))
def _equilibrium_core(energy, diag, hess, solver, tangent, x0, free, args, lu):
    fun_free, mask = _restricted(energy, free, x0, args)
    diag_free = hess_free = None
    if diag is not None:
        diag_free, _ = _restricted(diag, free, x0, args)
    if hess is not None:
        hess_free = _restricted_hessian(hess, free, x0, args)
    y, info = solver.minimise(fun_free, x0, diag_free, hess_free, lu)
    return mask * y + (1 - mask) * x0, info


@_equilibrium_core.defjvp
def _equilibrium_core_jvp(energy, diag, hess, solver, tangent, primals, tangents):
    x0, free, args, lu = primals
    dx0, _, dargs, _ = tangents
    y, info = _equilibrium_core(energy, diag, hess, solver, tangent, x0, free, args, lu)
    # Implicit function theorem: (∂F/∂z) dy = −(∂F/∂x0 dx0 + ∂F/∂args dargs).
    _, rhs = jax.jvp(lambda xh, a: _root_fn(energy, free, xh, a, y), (x0, args), (dx0, dargs))

    def matvec(v):
        return jax.jvp(lambda z: _root_fn(energy, free, x0, args, z), (y,), (v,))[1]

    precond = None
    if diag is not None:
        # Same Jacobi scaling as the minimiser; the held rows' equations are the identity.
        mask = free[:, None].astype(y.dtype)
        inv = mask / diag(y, *args) + (1 - mask)

        def precond(v):
            return inv * v

    def cg_solve(mv, b):
        return cg(mv, b, tol=tangent.tol, maxiter=tangent.max_iter, M=precond)[0]

    dy = jax.lax.custom_linear_solve(matvec, -rhs, cg_solve, symmetric=True)
    dinfo = jax.tree_util.tree_map(_zero_tangent, info)
    return (y, info), (dy, dinfo)


def _zero_tangent(v):
    v = jnp.asarray(v)
    if jnp.issubdtype(v.dtype, jnp.inexact):
        return jnp.zeros_like(v)
    return np.zeros(v.shape, jax.dtypes.float0)


def solve_equilibrium(
    energy,
    x0: jax.Array,
    free: jax.Array,
    args=(),
    solver=NewtonCG(),
    tangent: TangentSolve = TangentSolve(),
    diag=None,
    hess=None,
    lu=None,
) -> tuple[jax.Array, SolverInfo]:
    """Minimise ``energy(x, *args)`` over the free rows of ``x``, holding the others.

    Differentiable (forward and reverse mode) with respect to ``x0``'s held rows and to
    ``args`` by the implicit function theorem: no derivative flows through the solver
    iterations; the tangent system is solved by conjugate gradients on Hessian-vector
    products (``lax.custom_linear_solve``, so it transposes for reverse mode).

    Args:
        energy: scalar energy ``energy(x, *args)`` of an (N, 3) array; a global or
            otherwise hashable function (it is a static argument).
        x0: (N, 3) starting point (warm start); fixed rows are held at these values.
        free: (N,) bool, rows that may move.
        args: tuple of pytrees the energy depends on (differentiable).
        solver: a minimiser, :class:`NewtonCG` (default), :class:`FIRE` or :class:`LBFGS`.
        tangent: CG settings of the implicit-differentiation solve.
        diag: optional ``diag(x, *args) -> (N, 3)``, a positive estimate of the Hessian
            diagonal (e.g. :func:`jaxnodule.diagonal_estimate`), used by a preconditioned
            solver; static, like ``energy``.
        hess: optional ``hess(x, *args) -> (v -> H v)``, the assembled Hessian
            (:func:`jaxnodule.internal.assembled_hessian`), used by :class:`NewtonCG`
            with ``hessian="assembled"``; static. The tangent solve of implicit
            differentiation keeps autodiff products.
        lu: optional () int32 token of a host LU factor of the restricted Hessian
            (:mod:`jaxnodule._core._factor`), used by :class:`NewtonCG` with
            ``preconditioner="lu"``; not differentiated.

    Returns:
        (x, info): the equilibrium (N, 3) and :class:`SolverInfo`. Non-convergence is
        reported by ``info.converged``; callers decide whether to stop.
    """
    return _equilibrium_core(energy, diag, hess, solver, tangent, x0, free, tuple(args), lu)


def _assembled_for(mechanisms: Mechanisms, solver, neighbors):
    """The assembled Hessian where the solver wants it and the pair list allows it."""
    if getattr(solver, "hessian", None) != "assembled":
        return None
    if mechanisms.repulsion and not isinstance(neighbors, Pairs):
        return None  # an (N, K) list: fall back to autodiff products
    return assembled_hessian(mechanisms)


def equilibrate(
    particles: Particles,
    links: Links,
    params: Params,
    mechanisms: Mechanisms = Mechanisms(),
    neighbors: jax.Array | None = None,
    solver=NewtonCG(),
    active: jax.Array | None = None,
    lu: jax.Array | None = None,
) -> tuple[Particles, SolverInfo]:
    """Bring the layer to mechanical equilibrium, warm-started from the current state.

    Args:
        particles: current particles; ``r``/``phi`` are the starting point, anchors and
            the fixed mask are held.
        links: link slots (rest lengths and preferred directions).
        params: physical parameters.
        mechanisms: static switches; the fixed band is honoured only when
            ``mechanisms.fixed_boundary`` is on.
        neighbors: (N, K) neighbour list for the soft core (when repulsion is on).
        solver: minimiser.
        active: optional scalar bool; ``False`` holds every particle (the solve returns
            the input at once). Used for ensemble members that already stopped, whose
            results a batched loop discards anyway.
        lu: optional token of a host LU factor of the restricted Hessian, the
            preconditioner of ``NewtonCG(preconditioner="lu")`` (:mod:`._factor`).

    Returns:
        (particles with equilibrium r and phi, info).
    """
    energy = energy_fn(mechanisms)

    if mechanisms.fixed_boundary:
        free = ~particles.fixed
    else:
        free = jnp.ones_like(particles.fixed)
    if active is not None:
        free = free & active
    x, info = solve_equilibrium(
        energy,
        pack(particles.r, particles.phi),
        free,
        # the slots' directions once per solve, not per energy evaluation
        (particles, links, params, neighbors, link_trig(links) if mechanisms.bending else None),
        solver,
        diag=diagonal_estimate(mechanisms) if getattr(solver, "precondition", False) else None,
        hess=_assembled_for(mechanisms, solver, neighbors),
        lu=lu,
    )
    r, phi = unpack(x)
    return particles._replace(r=r, phi=phi), info
