"""Energy minimisers for mechanical equilibrium, as ``(init, step)`` pairs.

Three interchangeable minimisers share one interface, so that the choice is measured, not
assumed (``benchmarks/bench_equilibrium.py``):

* :class:`NewtonCG` — truncated Newton with Hessian-vector products (forward-over-reverse:
  a ``jax.jvp`` of the gradient), Steihaug conjugate gradients with Eisenstat–Walker
  forcing, and an Armijo backtracking line search. The default.
* :class:`FIRE` — the fast inertial relaxation engine (Bitzek et al. 2006).
* :class:`LBFGS` — ``optax.lbfgs`` with its zoom line search.

Each has ``init(fun, x0) -> state`` and ``step(fun, state, diag=None, hess=None) -> state``
plus ``minimise(fun, x0, diag=None, hess=None) -> (x, SolverInfo)`` that iterates in a
``lax.while_loop`` until the largest gradient component (force or torque) is at most
``tol``: by driving ``step`` (FIRE, L-BFGS), or, for :class:`NewtonCG`, by a loop that
linearises once per iteration (:meth:`NewtonCG.minimise` says why).

``diag(x) -> (N, 3)``, a positive estimate of the Hessian diagonal, is used
by :class:`NewtonCG` with ``precondition=True`` (Jacobi-preconditioned CG);
``hess(x) -> (v -> H v)``, the assembled Hessian (:mod:`._hessian`), by :class:`NewtonCG`
with ``hessian="assembled"``. Both are ignored otherwise.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from ._blocks import apply_blocks
from ._factor import apply_factor


class SolverInfo(NamedTuple):
    """Diagnostics of one equilibrium solve.

    Attributes:
        iterations: outer iterations taken.
        evaluations: energy/gradient evaluations plus Hessian-vector products.
        residual: max |∂E/∂x| over free degrees of freedom at the result (F0 or F0·d0).
        converged: residual ≤ tol.
    """

    iterations: jax.Array
    evaluations: jax.Array
    residual: jax.Array
    converged: jax.Array


def _max_abs(g: jax.Array) -> jax.Array:
    return jnp.max(jnp.abs(g))


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    return jnp.sum(a * b)


def _dots(a: jax.Array, b: jax.Array, c: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(a·b, a·c) in one reduction."""
    s = jnp.sum(a[None] * jnp.stack([b, c]), axis=tuple(range(1, a.ndim + 1)))
    return s[0], s[1]


class _NewtonState(NamedTuple):
    x: jax.Array
    f: jax.Array
    g: jax.Array
    it: jax.Array
    nev: jax.Array


def _steihaug_cg(hvp, g, rtol, max_iter, psolve=None):
    """Approximately solve H p = −g; stop at negative curvature (Steihaug 1983).

    With ``psolve`` (v -> M⁻¹v, M symmetric positive definite) this is preconditioned CG;
    the stopping test is on the unpreconditioned residual, ‖r‖ ≤ rtol ‖g‖, either way.
    Returns the step and the number of Hessian-vector products used. On negative curvature
    at the first iteration the (preconditioned) steepest-descent direction −M⁻¹g is
    returned, so the result is always a descent direction.
    """
    if psolve is None:
        psolve = _identity
    gnorm2 = _dot(g, g)
    tol2 = (rtol**2) * gnorm2

    def cond(c):
        p, r, d, rr, rz, k, stop = c
        return (~stop) & (rr > tol2) & (k < max_iter)

    def body(c):
        p, r, d, rr, rz, k, stop = c
        hd = hvp(d)
        # Written for few XLA kernels per iteration (each costs ~1 µs on CPU, more than
        # its arithmetic at N = 400): paired dot products share one reduction, and the
        # negative-curvature exit selects scalars, not vectors. After that exit the loop
        # stops and only p is read, so r, d, rr and rz need no guarding; p is exactly the
        # old p (neg at k > 0), d (neg at k == 0, where p = 0) or p + a d.
        dhd, dd = _dots(d, hd, d)
        neg = dhd <= 1e-14 * dd
        a = rz / jnp.where(neg, 1.0, dhd)
        c_p = jnp.where(neg, jnp.where(k == 0, 1.0, 0.0), a).astype(d.dtype)
        a_r = jnp.where(neg, 0.0, a).astype(d.dtype)
        r_new = r - a_r * hd
        z_new = psolve(r_new)
        rz_new, rr_new = _dots(r_new, z_new, r_new)
        return (p + c_p * d, r_new, z_new + (rz_new / rz) * d, rr_new, rz_new, k + 1, neg)

    r0 = -g
    z0 = psolve(r0)
    init = (jnp.zeros_like(g), r0, z0, gnorm2, _dot(r0, z0), jnp.array(0), jnp.array(False))
    p, _, _, _, _, k, _ = jax.lax.while_loop(cond, body, init)
    return p, k


def _identity(v):
    return v


class NewtonCG(NamedTuple):
    """Truncated Newton–Krylov minimiser.

    Attributes:
        tol: convergence threshold on max |gradient| (F0, F0·d0).
        max_iter: maximum Newton iterations.
        cg_max_iter: maximum CG iterations per Newton step.
        forcing: cap on the Eisenstat–Walker relative CG tolerance
            η = min(forcing, sqrt(‖g‖)); smaller η gives fewer, more expensive steps.
        max_backtracks: maximum step halvings in the line search.
        precondition: precondition CG with the inverse of the caller's diagonal
            estimate (``diag``; :func:`jaxnodule.equilibrate` supplies
            ``diagonal_estimate``). Changes the CG path, not the result or the
            convergence test; measured in ``benchmarks/bench_equilibrium.py``.
        hessian: ``"autodiff"`` (default): CG multiplies by forward-over-reverse
            products through the whole energy. ``"assembled"``: by the Hessian assembled
            from per-link and per-pair blocks once per Newton step (the caller's
            ``hess``; :func:`jaxnodule.equilibrate` supplies it). Same matrix to rounding
            (``tests/test_hessian.py``), so the same steps. Measured on the 16 h layer
            (``benchmarks/profile_exact_step.py``): a product costs 57 µs assembled
            against ~90 µs autodiff inside a loop, but the assembly costs ~0.7 ms per
            Newton step, so a solve is 0.93x as fast in isolation and 1.05x in a run:
            a wash, hence not the default. The blocks are what a factorised
            preconditioner reused over many events would be built from.
        preconditioner: ``"jacobi"`` (default): CG is scaled by the inverse of the
            caller's diagonal estimate. ``"lu"``: by a sparse LU factorisation of the
            Hessian, kept from an earlier solve and reused over many events
            (:mod:`._factor`; the caller passes its token as ``lu``; the Jacobi scaling
            where there is none). Needs ``precondition=True``.
            Measured on the 16 h default layer (``benchmarks/bench_factor.py``): 94.5 ->
            26 evaluations per solve, but 0.8x as fast per step, because each
            application goes through ``pure_callback`` (0.21 ms against 0.04 ms for an
            XLA custom call); an option, not the default.
            ``"blocks"``: by inverse dense blocks of the Hessian on groups of
            ``block_size`` particles along a space-filling curve, built inside XLA and
            reused over many events like the LU (:mod:`._blocks`; the caller passes
            the :class:`~jaxnodule.internal.Blocks` as ``lu``). Measured in exact mode
            on the 16 h default layer (``benchmarks/bench_blocks.py``): 1.13x (m = 32)
            and 1.23x (m = 64) per step with ``refresh_evals=80``; an option, and for
            single runs only (under ``vmap`` every member rebuilds every step).
        refresh_evals: with ``preconditioner="lu"`` or ``"blocks"``, the factor is
            rebuilt before a solve when the previous solve took more evaluations than
            this (the factor has gone stale). Trades refreshes against CG iterations.
            ``None`` (default): 30 for the LU (20, 30 and 45 measured: 21.0, 26.0 and
            33.8 evaluations per solve) and 80 for the blocks (a block-preconditioned
            solve takes ~60; 80 and 120 measured: 1.13x and 1.02x at m = 32).
        block_size: particles per block of ``preconditioner="blocks"`` (static). Larger
            blocks cut CG iterations (measured on the 16 h layer: 29, 24 and 13 for 16,
            32 and 64) and cost more per application and per rebuild; 64 (default) was
            the fastest measured.
        products: how CG's Hessian-vector products are formed with ``hessian=
            "autodiff"``. ``"jvp"`` (default): each product is a forward-mode derivative
            of the gradient at x, recomputing the gradient's intermediates from x.
            ``"linearize"``: ``jax.linearize`` of the gradient once per Newton step, each
            product reading the stored intermediates. The same products to rounding
            (the same steps). Measured with both loops in one process, the runs
            interleaved (``benchmarks/hvp_form.py``; docs/speed_accuracy.md): ``"jvp"``
            1.07x on 8 h of exact mode, 0.96–1.04x on 2 h; 60 CG iterations on the 16 h
            layer 3.57 ms against 3.81 ms, and a gradient 140 µs against 186 µs for the
            linearisation (standalone calls). A small gain, within the machine's drift
            on short runs.
    """

    tol: float = 1e-8
    max_iter: int = 100
    cg_max_iter: int = 400
    forcing: float = 0.01
    max_backtracks: int = 30
    precondition: bool = True
    hessian: str = "autodiff"
    preconditioner: str = "jacobi"
    refresh_evals: int | None = None
    block_size: int = 64
    products: str = "jvp"

    def init(self, fun, x0) -> _NewtonState:
        f, g = jax.value_and_grad(fun)(x0)
        return _NewtonState(x0, f, g, jnp.array(0), jnp.array(1))

    def _check(self):
        if self.hessian not in ("assembled", "autodiff"):
            raise ValueError(
                f"NewtonCG(hessian={self.hessian!r}) is not known: use 'autodiff' "
                "(default) or 'assembled'"
            )
        if self.products not in ("jvp", "linearize"):
            raise ValueError(
                f"NewtonCG(products={self.products!r}) is not known: use 'jvp' (default) "
                "or 'linearize'"
            )
        if self.preconditioner not in ("jacobi", "lu", "blocks"):
            raise ValueError(
                f"NewtonCG(preconditioner={self.preconditioner!r}) is not known: use "
                "'jacobi' (default), 'lu' or 'blocks'"
            )

    def linearise(self, fun, x, hess=None):
        """(∇E(x), v -> H v) at x: the gradient and the products CG uses.

        Args:
            fun: the energy of x (N, 3).
            x: (N, 3) point.
            hess: ``x -> (v -> H v)``, the caller's assembled Hessian (used with
                ``hessian="assembled"``), or None.

        The products are formed as ``products`` says, or by ``hess`` with
        ``hessian="assembled"``.
        """
        self._check()
        if self.hessian == "assembled" and hess is not None:
            return jax.grad(fun)(x), hess(x)
        grad = jax.grad(fun)
        if self.products == "linearize":
            return jax.linearize(grad, x)
        return grad(x), lambda v: jax.jvp(grad, (x,), (v,))[1]

    def _move(self, fun, x, f, g, hvp, diag=None, lu=None, cg_max_iter=None):
        """The Newton step from x: CG direction, Armijo backtracking.

        ``cg_max_iter`` (default ``self.cg_max_iter``) may be traced; 0 gives the zero
        step, x itself, at the cost of one energy evaluation.

        Returns:
            (x_new, f_new, evaluations): ``f_new`` is E(x_new), the line search's last
            trial; the evaluations count the CG products and the line-search energies.
        """
        gnorm = jnp.sqrt(_dot(g, g))
        eta = jnp.minimum(self.forcing, jnp.sqrt(gnorm))
        psolve = None
        if self.precondition and diag is not None:
            inv = 1.0 / diag(x)

            def psolve(v):
                return inv * v

            if self.preconditioner == "lu" and lu is not None:

                def psolve(v):
                    return apply_factor(lu, v, inv)

            elif self.preconditioner == "blocks" and lu is not None:

                def psolve(v):
                    return apply_blocks(lu, v, inv)

        if cg_max_iter is None:
            cg_max_iter = self.cg_max_iter
        p, ncg = _steihaug_cg(hvp, g, eta, cg_max_iter, psolve)
        slope = _dot(g, p)
        # The energy is O(N) while the decrease near convergence is O(|g|^2): allow
        # rounding-level slack so that the full Newton step is still accepted there.
        slack = 64 * jnp.finfo(x.dtype).eps * (jnp.abs(f) + 1.0)

        def ls_cond(c):
            a, fa, k = c
            return (fa > f + 1e-4 * a * slope + slack) & (k < self.max_backtracks)

        def ls_body(c):
            a, _, k = c
            a = 0.5 * a
            return a, fun(x + a * p), k + 1

        f1 = fun(x + p)
        a, fa, nls = jax.lax.while_loop(ls_cond, ls_body, (jnp.ones((), x.dtype), f1, 0))
        return x + a * p, fa, ncg + nls + 1

    def step(self, fun, s: _NewtonState, diag=None, hess=None, lu=None) -> _NewtonState:
        """One Newton iteration as a stand-alone step (for inspection and notebooks).

        :meth:`minimise` does not call it: it linearises once per iteration, where this
        step recomputes the gradient that ``s.g`` already holds.
        """
        self._check()
        _, hvp = self.linearise(fun, s.x, hess)
        x_new, _, nev = self._move(fun, s.x, s.f, s.g, hvp, diag, lu)
        f_new, g_new = jax.value_and_grad(fun)(x_new)
        return _NewtonState(x_new, f_new, g_new, s.it + 1, s.nev + nev + 1)

    def residual(self, s: _NewtonState) -> jax.Array:
        return _max_abs(s.g)

    def minimise(self, fun, x0, diag=None, hess=None, lu=None):
        """Newton iterations until max |∇E| ≤ tol, one linearisation each.

        Each iteration linearises at its point (:meth:`linearise`: the gradient and the
        products), tests convergence there and, if not converged, takes the step. So the
        gradient at a new point is computed once, not once for the test and again for
        the next linearisation (measured on the default scene: ``benchmarks/
        solve_kernels.py``). The iterates are those of :meth:`step` up to rounding
        (``f`` is the line search's last trial, not a fresh evaluation).
        """
        self._check()
        f0 = fun(x0)

        def cond(c):
            return ~c[-1]

        def body(c):
            x, f, _, it, nev, _ = c
            # with hessian="assembled" the blocks are assembled at the stopping point too
            # (one unused assembly per solve, ~0.7 ms): a closure cannot be the output
            # of a lax.cond
            g, hvp = self.linearise(fun, x, hess)
            res = _max_abs(g)
            # converged, non-finite (reported by the caller) or out of iterations: the
            # residual just computed is the final point's
            stop = (res <= self.tol) | ~jnp.isfinite(res) | (it >= self.max_iter)
            # No lax.cond around the step in the default path: a stopped iteration runs
            # CG for 0 iterations and takes the zero step (one energy evaluation), and
            # the event loop's conds stay those of its geometry (tests/
            # test_scene_compile.py counts them).
            cg_iters = jnp.where(stop, 0, self.cg_max_iter)
            x_new, f_new, k = self._move(fun, x, f, g, hvp, diag, lu, cg_iters)
            x_new = jnp.where(stop, x, x_new)
            f_new = jnp.where(stop, f, f_new)
            return x_new, f_new, g, it + jnp.where(stop, 0, 1), nev + 1 + k, stop

        z = jnp.zeros_like(x0)
        # evaluations: E(x0), then per iteration its linearisation (a gradient), the CG
        # products and the line search's energies, the last iteration's zero step
        # included; the old loop did not count the linearisation either
        init = (x0, f0, z, jnp.array(0), jnp.array(1), jnp.array(False))
        x, _, g, it, nev, _ = jax.lax.while_loop(cond, body, init)
        res = _max_abs(g)
        info = SolverInfo(
            iterations=jnp.asarray(it),
            evaluations=jnp.asarray(nev),
            residual=res,
            converged=res <= self.tol,
        )
        return x, info


class _FireState(NamedTuple):
    x: jax.Array
    v: jax.Array
    g: jax.Array
    dt: jax.Array
    a: jax.Array
    n_pos: jax.Array
    it: jax.Array
    nev: jax.Array


class FIRE(NamedTuple):
    """Fast inertial relaxation engine (Bitzek et al., PRL 97, 170201, 2006), unit masses.

    Attributes:
        tol: convergence threshold on max |gradient|.
        max_iter: maximum MD steps.
        dt_start, dt_max: initial and maximum time step (stable for stiffness ≲ 4/dt_max²).
        n_min, f_inc, f_dec, alpha_start, f_alpha: the standard FIRE constants.
    """

    tol: float = 1e-8
    max_iter: int = 20000
    dt_start: float = 0.05
    dt_max: float = 0.2
    n_min: int = 5
    f_inc: float = 1.1
    f_dec: float = 0.5
    alpha_start: float = 0.1
    f_alpha: float = 0.99

    def init(self, fun, x0) -> _FireState:
        g = jax.grad(fun)(x0)
        z = jnp.zeros((), x0.dtype)
        return _FireState(
            x0,
            jnp.zeros_like(x0),
            g,
            z + self.dt_start,
            z + self.alpha_start,
            jnp.array(0),
            jnp.array(0),
            jnp.array(1),
        )

    def step(self, fun, s: _FireState, diag=None, hess=None) -> _FireState:
        force = -s.g
        power = _dot(force, s.v)
        fnorm = jnp.sqrt(_dot(force, force))
        vnorm = jnp.sqrt(_dot(s.v, s.v))
        v = (1 - s.a) * s.v + s.a * force * vnorm / jnp.where(fnorm > 0, fnorm, 1.0)
        up = power > 0
        n_pos = jnp.where(up, s.n_pos + 1, 0)
        grow = up & (n_pos > self.n_min)
        dt = jnp.where(grow, jnp.minimum(s.dt * self.f_inc, self.dt_max), s.dt)
        dt = jnp.where(up, dt, s.dt * self.f_dec)
        a = jnp.where(grow, s.a * self.f_alpha, s.a)
        a = jnp.where(up, a, self.alpha_start)
        v = jnp.where(up, v, 0.0)
        # semi-implicit Euler
        v = v + dt * force
        x = s.x + dt * v
        g = jax.grad(fun)(x)
        return _FireState(x, v, g, dt, a, n_pos, s.it + 1, s.nev + 1)

    def residual(self, s: _FireState) -> jax.Array:
        return _max_abs(s.g)

    def minimise(self, fun, x0, diag=None, hess=None, lu=None):
        return _run(self, fun, x0)


class _LbfgsState(NamedTuple):
    x: jax.Array
    opt: Any
    g: jax.Array
    it: jax.Array
    nev: jax.Array


class LBFGS(NamedTuple):
    """Limited-memory BFGS from optax (``optax.lbfgs``, zoom line search).

    Attributes:
        tol: convergence threshold on max |gradient|.
        max_iter: maximum iterations.
        memory_size: number of stored curvature pairs.
    """

    tol: float = 1e-8
    max_iter: int = 2000
    memory_size: int = 10

    def _opt(self):
        return optax.lbfgs(memory_size=self.memory_size)

    def init(self, fun, x0) -> _LbfgsState:
        opt_state = self._opt().init(x0)
        g = jax.grad(fun)(x0)
        return _LbfgsState(x0, opt_state, g, jnp.array(0), jnp.array(1))

    def step(self, fun, s: _LbfgsState, diag=None, hess=None) -> _LbfgsState:
        opt = self._opt()
        value_and_grad = optax.value_and_grad_from_state(fun)
        value, g = value_and_grad(s.x, state=s.opt)
        updates, opt_state = opt.update(g, s.opt, s.x, value=value, grad=g, value_fn=fun)
        x = optax.apply_updates(s.x, updates)
        g_new = optax.tree.get(opt_state, "grad")
        nls = optax.tree.get(opt_state, "num_linesearch_steps")
        return _LbfgsState(x, opt_state, g_new, s.it + 1, s.nev + 1 + nls)

    def residual(self, s: _LbfgsState) -> jax.Array:
        return _max_abs(s.g)

    def minimise(self, fun, x0, diag=None, hess=None, lu=None):
        return _run(self, fun, x0)


def _run(solver, fun, x0, diag=None, hess=None, lu=None):
    """Drive ``solver.step`` in a while loop until the residual is ≤ tol or max_iter."""
    s0 = solver.init(fun, x0)

    def cond(s):
        res = solver.residual(s)
        return (res > solver.tol) & (s.it < solver.max_iter) & jnp.isfinite(res)

    if lu is None:
        s = jax.lax.while_loop(cond, lambda s: solver.step(fun, s, diag, hess), s0)
    else:
        s = jax.lax.while_loop(cond, lambda s: solver.step(fun, s, diag, hess, lu), s0)
    res = solver.residual(s)
    info = SolverInfo(
        iterations=jnp.asarray(s.it),
        evaluations=jnp.asarray(s.nev),
        residual=res,
        converged=res <= solver.tol,
    )
    return s.x, info
