"""Optimisation: minimising chi²/2 in log-parameters with optax.

The fit options (fitted, fixed and initial parameters), the optimiser loop
(:func:`_run_optimizer`: L-BFGS with a zoom line search, or Adam) on a host
value-and-gradient (:class:`_Counter`, wrapped for optax by :func:`_callback_loss`), and
the checks at the optimum (Hessians of models without forward mode, the Newton
decrement).
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitError
from ._data import MODEL_NAMES
from ._model import _DEFAULT_SETUP, _defaults


def _parse_names(fit, allowed=None) -> tuple[str, ...]:
    if isinstance(fit, str):
        fit = [s.strip() for s in fit.split(",") if s.strip()]
    names = tuple(fit)
    if not names:
        raise FitError("fit=(): name at least one parameter to fit, e.g. fit=('F_star',).")
    if len(set(names)) != len(names):
        raise FitError(f"fit={names!r} names a parameter twice.")
    if allowed is not None:
        for n in names:
            if n not in allowed:
                raise FitError(
                    f"fit: {n!r} cannot be fitted on this route; choose from {', '.join(allowed)}."
                )
    return names


def _positive_dict(name, d, allowed=None) -> dict[str, float]:
    out = {}
    for k, v in (d or {}).items():
        if allowed is not None and k not in allowed:
            raise FitError(f"{name}: unknown parameter {k!r}; use {', '.join(allowed)}.")
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise FitError(f"{name}: {k}={v!r} is not a number.") from None
        if not (math.isfinite(fv) and fv > 0):
            raise FitError(f"{name}: {k}={v!r} must be a finite number > 0 (log-space fit).")
        out[k] = fv
    return out


def _optimizer_steps(optimizer, steps) -> int:
    """Checks the continuum-route optimiser's name; returns the iteration limit (default
    100 for L-BFGS, 500 for Adam)."""
    if optimizer not in ("lbfgs", "adam"):
        raise FitError(f"optimizer={optimizer!r} is unknown; use 'lbfgs' or 'adam'.")
    return (100 if optimizer == "lbfgs" else 500) if steps is None else int(steps)


def _analysis_point(values, fit, setup):
    """Where an identifiability analysis evaluates the Hessian: the validated setup, the
    fitted names and their slots in ``MODEL_NAMES``, and the log-parameters at ``values``
    (``Params`` defaults for missing ones), all (u) and fitted (z)."""
    setup = (setup or _DEFAULT_SETUP).validate()
    names = _parse_names(fit, MODEL_NAMES)
    d = _defaults()
    full = {n: float((values or {}).get(n, d[n])) for n in MODEL_NAMES}
    idx = tuple(MODEL_NAMES.index(n) for n in names)
    u = jnp.log(jnp.asarray([full[n] for n in MODEL_NAMES]))
    return setup, names, idx, u, u[np.asarray(idx)]


def _callback_loss(host_vg: Callable, dtype) -> Callable:
    """A JAX-traceable scalar function whose value and gradient come from ``host_vg``
    (an already compiled value-and-gradient, run on the host through ``pure_callback``).

    The optimiser's step (and optax's zoom line search, which differentiates its
    ``value_fn``) then compiles in about a second and never embeds the diffrax solve a
    second time; every line-search trial reuses the one compiled gradient.
    """

    def cb(z):
        shapes = (jax.ShapeDtypeStruct((), dtype), jax.ShapeDtypeStruct(z.shape, dtype))

        def host(zz):
            v, g = host_vg(np.asarray(zz))
            return np.asarray(v, dtype), np.asarray(g, dtype)

        return jax.pure_callback(host, shapes, z)

    @jax.custom_vjp
    def f(z):
        return cb(z)[0]

    def fwd(z):
        v, g = cb(z)
        return v, g

    def bwd(g, ct):
        return (ct * g,)

    f.defvjp(fwd, bwd)
    return f


# The host value-and-gradient of the fit now running. The compiled L-BFGS step calls it
# through this slot instead of closing over it, so that one compiled step serves every fit
# with the same optimiser settings (measured: compiling the step cost 2.1 s of a 6.5 s
# continuum fit; a bootstrap or a replicate study runs many fits). The lock keeps two
# threads' fits from sharing the slot; a fit nested in another (same thread) restores it.
_HOST: list = [None]
_HOST_LOCK = threading.RLock()


def _current_host(z):
    return _HOST[0](z)


@functools.lru_cache(maxsize=16)
def _lbfgs(lr, dtype: str):
    """(optimiser, compiled step) for L-BFGS with a zoom line search on :data:`_HOST`."""
    import optax

    opt = optax.lbfgs(
        learning_rate=lr,
        linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=30),
    )
    f = _callback_loss(_current_host, np.dtype(dtype))
    value_and_grad = optax.value_and_grad_from_state(f)

    @jax.jit
    def step(z, state):
        value, grad = value_and_grad(z, state=state)
        updates, state = opt.update(grad, state, z, value=value, grad=grad, value_fn=f)
        return optax.apply_updates(z, updates), state, value, grad

    return opt, step


def _run_optimizer(host_vg, z0, **kwargs):
    """:func:`_optimizer_loop` with ``host_vg`` in the slot the compiled step calls."""
    with _HOST_LOCK:
        previous, _HOST[0] = _HOST[0], host_vg
        try:
            return _optimizer_loop(host_vg, z0, **kwargs)
        finally:
            _HOST[0] = previous


def _optimizer_loop(host_vg, z0, *, optimizer, steps, lr, gtol, progress, names, label):
    """Minimises a loss given by ``host_vg(z) -> (value, grad)`` from ``z0``.

    Returns (z, history, n_steps, message, converged). Stops when max |grad| < gtol, when
    the loss stalls (three steps without a decrease above 1e-12 relative) or after
    ``steps`` steps.
    """
    import optax

    dtype = np.asarray(z0).dtype
    if optimizer == "lbfgs":
        opt, step = _lbfgs(lr, dtype.str)
    elif optimizer == "adam":
        opt = optax.adam(learning_rate=0.05 if lr is None else lr)
        update = jax.jit(opt.update)

        def step(z, state):
            value, grad = host_vg(np.asarray(z))
            grad = jnp.asarray(grad)
            updates, state = update(grad, state, z)
            return optax.apply_updates(z, updates), state, value, grad

    else:
        raise FitError(f"optimizer={optimizer!r} is unknown; use 'lbfgs' or 'adam'.")
    z = jnp.asarray(z0)
    state = opt.init(z)
    history: list[float] = []
    msg, converged = f"step limit ({steps}) reached", False
    t_start = time.perf_counter()
    stall = 0
    k = 0
    for k in range(1, int(steps) + 1):
        z_new, state, value, grad = step(z, state)
        value = float(value)
        gmax = float(np.max(np.abs(np.asarray(grad))))
        if progress and (k == 1 or k % 5 == 0):
            vals = ", ".join(f"{n}={math.exp(float(v)):.4g}" for n, v in zip(names, z, strict=True))
            print(
                f"{label} step {k:4d}: chi2/2 = {value:.6g}, |grad|max = {gmax:.2e}, {vals} "
                f"[{time.perf_counter() - t_start:.1f} s]",
                file=sys.stderr,
                flush=True,
            )
        if not math.isfinite(value):
            msg = "the loss is not finite (a solve failed); start closer or check the data"
            break
        history.append(value)
        if gmax < gtol:
            msg, converged = f"converged: |grad|max = {gmax:.1e} < gtol = {gtol:g}", True
            break
        if (
            optimizer == "lbfgs"
            and len(history) > 1
            and history[-2] - value <= 1e-12 * max(1.0, abs(value))
        ):
            stall += 1
            if stall >= 3:
                msg = f"stopped: no decrease in 3 steps (|grad|max = {gmax:.1e})"
                break
        else:
            stall = 0
        z = z_new
    return z, history, k, msg, converged


class _Counter:
    """Sum of compiled terms ``vg(z, *args) -> ((value, aux), grad)`` (one per data set):
    counts evaluations, returns NumPy values, keeps the last ``aux`` of each term."""

    def __init__(self, vg, *args, terms=None):
        self.terms = [(vg, args)] if terms is None else list(terms)
        self.n, self.aux, self.grad, self.values = 0, None, None, None

    def __call__(self, z):
        self.n += 1
        zz = jnp.asarray(z)
        vals, auxs, grads = [], [], []
        # pure_callback runs its host function under default_device(cpu); resetting it
        # keeps one tracing context, so the compiled gradient is reused (else: recompiled).
        with jax.default_device(None):
            for vg, args in self.terms:
                (v, aux), g = vg(zz, *args)
                vals.append(float(v))
                auxs.append(aux)
                grads.append(np.asarray(g))
        self.values = vals
        self.aux = auxs[0] if len(auxs) == 1 else auxs
        self.grad = np.sum(grads, axis=0)
        return float(np.sum(vals)), self.grad


def _setup_names(route, model, fit_names, fixed, init):
    if model is None:
        if route != "continuum":
            raise FitError(f"route={route!r} is unknown; use 'continuum' or 'particle'.")
        names = _parse_names(fit_names, MODEL_NAMES)
        fixed_d = _positive_dict("fixed", fixed, MODEL_NAMES)
        init_d = _positive_dict("init", init, MODEL_NAMES)
    else:
        if not callable(model):
            raise FitError(f"model={model!r} must be callable(theta_dict, overrides) -> rate.")
        route = "custom"
        names = _parse_names(fit_names)
        fixed_d = _positive_dict("fixed", fixed)
        init_d = _positive_dict("init", init)
    for n in names:
        if n in fixed_d:
            raise FitError(f"{n!r} is both fitted and fixed; remove it from fit= or fixed=.")
    for n in init_d:
        if n not in names:
            raise FitError(f"init: {n!r} is not fitted (fit={names}); move it to fixed=.")
    return route, names, fixed_d, init_d


def _newton_check(H, g, converged, msg):
    """Newton decrement d = ½ gᵀH⁻¹g: the remaining decrease of chi²/2 predicted by the
    exact Hessian (the distance to the optimum is sqrt(2d) standard errors). A stop with
    d < 1e-4 is converged even if |grad| stayed above gtol (with adaptive steps the
    adjoint gradient is accurate to ~0.2 %, which bounds the reachable |grad| when the
    residuals are not zero)."""
    H = np.asarray(H, float)
    g = np.asarray(g, float)
    try:
        d = 0.5 * float(g @ np.linalg.pinv(0.5 * (H + H.T), rcond=1e-12) @ g)
    except np.linalg.LinAlgError:
        d = math.inf
    if not converged and math.isfinite(d) and 0 <= d < 1e-4 and np.all(np.linalg.eigvalsh(H) > 0):
        converged = True
        msg = f"{msg}; converged: Newton decrement {d:.1e} < 1e-4"
    return d, converged, msg


def _hessian_generic(loss, z):
    """jax.hessian, or central differences of jax.grad for models without forward mode
    (e.g. through diffrax's reverse-only RecursiveCheckpointAdjoint)."""
    try:
        return np.asarray(jax.hessian(loss)(z))
    except Exception:  # noqa: BLE001 - any model jax.hessian cannot handle
        g = jax.grad(loss)
        h = 1e-4
        cols = []
        for i in range(z.shape[0]):
            e = jnp.zeros_like(z).at[i].set(h)
            cols.append((np.asarray(g(z + e)) - np.asarray(g(z - e))) / (2 * h))
        H = np.stack(cols, axis=1)
        return 0.5 * (H + H.T)
