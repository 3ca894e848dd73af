"""A sparse LU factorisation of the Hessian, reused over many events as the preconditioner.

Why: the equilibrium solve is most of an exact-mode step, and its cost is the number of
conjugate-gradient iterations. With the Jacobi scaling (:mod:`._precondition`) a linear
solve to 1e-8 on the default layer at 16 h (N = 400, 1,200 degrees of freedom) takes
68 iterations whatever the event. Preconditioned by the factorised Hessian of the layer
k events earlier it takes 6 (k = 1), 14 (k = 20), 23 (k = 100) and 31 (k = 200): one
event changes one link and moves the particles by < 0.01 d0, so an old factor stays a
close inverse (measured: ``benchmarks/bench_factor.py``). SciPy's SuperLU factorises that
Hessian (15k nonzeros, minimum-degree ordering on AᵀA + A) in ~1.5 ms and solves in
~0.1 ms, against ~0.1 ms per Hessian-vector product.

Measured result: the evaluations per solve fall from 94.5 to 26, but a step is not faster
(0.8x), because one application through ``pure_callback`` costs 0.21 ms inside the loop,
against 0.04 ms for KLU's XLA custom call (klujax), which cannot be used yet (see
docs/speed_accuracy.md). So this is an option, and the scaffold for a factorisation
inside XLA: everything here but the two callbacks would carry over.

How it is kept:

* The factor is a SuperLU object on the host, in a memo keyed by a random 31-bit token.
  ``jax.pure_callback`` reaches it: :func:`factorise` builds one, :func:`apply_factor`
  applies its inverse.
* The loop's carry holds a :class:`Factor`: the token **and the matrix it factorises**
  (COO). A missing entry (a run resumed in a new process, an entry evicted from the
  memo) is rebuilt from that matrix, bit for bit, by :func:`ensure_factor` at the start
  of every loop call. So the carry alone determines the trajectory, as without the
  factor. The memo keeps :data:`MEMO_SIZE` factors; a vmapped batch wider than that
  evicts its own entries and falls back to the Jacobi scaling for the affected solves
  (counted in :func:`factor_misses`), correct but slower.
* The matrix is the Hessian of the *restricted* energy (held particles' rows and columns
  replaced by the identity), so that it is the operator the minimiser's CG sees.
* It is refreshed when the previous solve took more than ``NewtonCG.refresh_evals``
  evaluations: the factor has gone stale. A refresh costs the block assembly (~0.7 ms,
  :mod:`._hessian`) and a factorisation.
* CG needs a symmetric positive definite preconditioner. The factorisation uses
  diagonal pivots only (``diag_pivot_thresh = 0``, symmetric ordering); a matrix with a
  non-positive pivot is not SPD and gets token 0, for which the Jacobi scaling is used.

Under ``vmap`` the refresh's ``lax.cond`` becomes a select, so every member refreshes
every step: correct, but the factor then costs more than it saves; it is meant for
single runs (the default scene), not for batched ensembles.

Only the minimiser's search directions use the factor: the convergence test is on the
unscaled gradient, so the equilibrium and its tolerance are those of the Jacobi solve.
"""

from __future__ import annotations

import secrets
from collections import OrderedDict
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._hessian import HessianBlocks

#: Factors kept on the host (least recently used evicted first).
MEMO_SIZE = 256

_MEMO: OrderedDict[int, object] = OrderedDict()
_MISSES = [0]


class Factor(NamedTuple):
    """The carried preconditioner: a memo token and the matrix it stands for.

    Attributes:
        token: () int32; 0 = no factor (not built yet, or the matrix was not SPD).
        rows, cols: (E,) int32 COO indices into the flattened (3N,) degrees of freedom.
        vals: (E,) COO values (duplicates sum), the restricted Hessian at the refresh.
        last: () int32, evaluations of the last solve (the refresh test).
    """

    token: jax.Array
    rows: jax.Array
    cols: jax.Array
    vals: jax.Array
    last: jax.Array


def factor_misses() -> int:
    """Solves in this process that found no factor under their token (Jacobi fallback)."""
    return _MISSES[0]


def clear_memo() -> None:
    """Drop every host factor (tests: a resumed run in a fresh process)."""
    _MEMO.clear()


def restricted_coo(h: HessianBlocks, free: jax.Array):
    """COO of the restricted Hessian P H P + (1 − P) from its blocks.

    Args:
        h: the energy's Hessian blocks (:func:`jaxnodule.internal.hessian_blocks`).
        free: (N,) bool, the particles that may move.

    Returns:
        (rows, cols, vals), each of length 36 M + 16 P + 3 N (M link slots, P pair
        slots). Inactive slots and padding contribute zeros.
    """
    n = free.shape[0]
    dt = h.link.dtype
    fd = jnp.repeat(free, 3).astype(dt)  # (3N,)
    three = jnp.arange(3, dtype=jnp.int32)
    idx6 = jnp.concatenate([3 * h.li[:, None] + three, 3 * h.lj[:, None] + three], axis=1)
    rows = [jnp.broadcast_to(idx6[:, :, None], h.link.shape).reshape(-1)]
    cols = [jnp.broadcast_to(idx6[:, None, :], h.link.shape).reshape(-1)]
    vals = [h.link.reshape(-1)]
    if h.pair is not None:
        two = three[:2]
        idx4 = jnp.concatenate([3 * h.pi[:, None] + two, 3 * h.pj[:, None] + two], axis=1)
        rows.append(jnp.broadcast_to(idx4[:, :, None], h.pair.shape).reshape(-1))
        cols.append(jnp.broadcast_to(idx4[:, None, :], h.pair.shape).reshape(-1))
        vals.append(h.pair.reshape(-1))
    rows, cols = jnp.concatenate(rows).astype(jnp.int32), jnp.concatenate(cols).astype(jnp.int32)
    vals = jnp.concatenate(vals) * fd[rows] * fd[cols]
    d = jnp.arange(3 * n, dtype=jnp.int32)
    sub = jnp.zeros((3 * n,), dt) if h.diag is None else h.diag.reshape(-1).astype(dt)
    rows = jnp.concatenate([rows, d])
    cols = jnp.concatenate([cols, d])
    vals = jnp.concatenate([vals, sub * fd + (1 - fd)])
    return rows, cols, vals


def _host_factor(token, rows, cols, vals):
    """Host: the factor under ``token`` (rebuilt if missing), or a new one for token 0."""
    import scipy.sparse as sp  # the loop's only SciPy use; imported where it runs
    from scipy.sparse.linalg import splu

    token = int(token)
    if token and token in _MEMO:
        _MEMO.move_to_end(token)
        return np.int32(token)
    rows, cols, vals = np.asarray(rows), np.asarray(cols), np.asarray(vals)
    n = int(rows[-1]) + 1  # the last 3N entries are the diagonal, in order
    nz = vals != 0  # inactive slots and pair padding: 2/3 of the entries at N = 400
    a = sp.csc_matrix((vals[nz], (rows[nz], cols[nz])), shape=(n, n))
    try:
        lu = splu(
            a,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options=dict(SymmetricMode=True),
        )
    except (RuntimeError, ValueError):  # exactly singular, or the empty factor's 1 x 1 zero
        return np.int32(0)
    spd = np.array_equal(lu.perm_r, lu.perm_c) and bool(np.all(lu.U.diagonal() > 0))
    if not spd:
        return np.int32(0)
    while not token or (token in _MEMO):
        token = secrets.randbelow(2**31 - 1) + 1
    _MEMO[token] = lu
    while len(_MEMO) > MEMO_SIZE:
        _MEMO.popitem(last=False)
    return np.int32(token)


def factorise(token, rows, cols, vals) -> jax.Array:
    """The token of the factor of the COO matrix (jittable; a host call).

    Args:
        token: () int32; 0 builds a new factor, a nonzero token returns itself after
            rebuilding its factor if the memo lacks it.
        rows, cols, vals: the COO matrix (:func:`restricted_coo`).

    Returns:
        () int32 token, 0 where the matrix is not symmetric positive definite.
    """
    return jax.pure_callback(
        _host_factor,
        jax.ShapeDtypeStruct((), jnp.int32),
        token,
        rows,
        cols,
        vals,
        vmap_method="sequential",
    )


def ensure_factor(factor):
    """Make sure the host holds ``factor``'s LU (rebuilt from its matrix if not).

    Anything but a :class:`Factor` (None, or the in-XLA :class:`._blocks.Blocks`, which
    needs no host state) is returned as it is.
    """
    if not isinstance(factor, Factor):
        return factor
    tok = jax.lax.cond(
        factor.token != 0,
        lambda: factorise(factor.token, factor.rows, factor.cols, factor.vals),
        lambda: factor.token,
    )
    return factor._replace(token=tok)


def _host_apply(token, v, inv):
    lu = _MEMO.get(int(token))
    if lu is None:
        if int(token):
            _MISSES[0] += 1
        return np.asarray(inv * v)
    return lu.solve(np.asarray(v).reshape(-1)).reshape(v.shape).astype(v.dtype)


def apply_factor(token, v, inv) -> jax.Array:
    """M⁻¹ v with the factor under ``token``; ``inv * v`` (Jacobi) where there is none.

    Args:
        token: () int32.
        v: (N, 3) vector.
        inv: (N, 3) inverse Jacobi diagonal, the fallback.
    """
    return jax.pure_callback(
        _host_apply,
        jax.ShapeDtypeStruct(v.shape, v.dtype),
        token,
        v,
        inv,
        vmap_method="sequential",
    )
