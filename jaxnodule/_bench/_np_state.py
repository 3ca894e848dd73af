"""NumPy baseline, part 1: parameters, the NumPy state and the identical initial layer."""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

# One BLAS thread: scipy >= 1.15's L-BFGS-B calls BLAS on tiny vectors, and on a shared
# machine OpenBLAS threads contending for the cores made each solve ~15x slower (measured:
# 158 ms instead of 11 ms per solve on 2 busy cores). Set here for script use, and again at
# run time by :func:`limit_blas_threads` in case NumPy/SciPy were imported earlier.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial import Delaunay  # noqa: E402

TOL = 1e-8
#: A solve that stops above this residual is restarted (see :func:`equilibrate`).
STALL_TOL = 1e-6
#: Extra radius of the repulsion pair list (d0), as ``SimConfig.skin``.
SKIN = 0.2

PARAM_NAMES = (
    "A B C D k g k0 g0 F0 F_star alpha beta d_min d_max fixed_band k_rep d_core ell_min"
).split()


def limit_blas_threads(n_threads: int = 1) -> list[str]:
    """Set the thread count of every OpenBLAS loaded in this process (Linux); best effort.

    Returns:
        the paths of the libraries that were set.
    """
    try:
        with open("/proc/self/maps") as fh:
            maps = fh.read()
    except OSError:
        return []
    paths = sorted(
        {
            line.split()[-1]
            for line in maps.splitlines()
            if "openblas" in line.lower() and line.split()[-1].startswith("/")
        }
    )
    done = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in (
            "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "openblas_set_num_threads",
        ):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(n_threads))
                done.append(path)
                break
    return done


# --------------------------------------------------------------------------------------
# parameters and state
# --------------------------------------------------------------------------------------


def as_param_dict(params=None) -> dict[str, float]:
    """Parameters as plain floats; ``None`` gives the defaults of :class:`jaxnodule.Params`.

    Accepts a ``jaxnodule.Params``, any object with those attributes, or a dict (missing
    keys take the defaults).
    """
    from .._core import Params  # a NamedTuple of floats here; no JAX arrays involved

    base = Params()._asdict()
    if params is None:
        pass
    elif isinstance(params, dict):
        unknown = set(params) - set(base)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}")
        base.update(params)
    else:
        base.update({k: getattr(params, k) for k in base})
    return {k: float(np.asarray(v)) for k, v in base.items()}


@dataclass
class NPState:
    """Model state in plain NumPy arrays; links are compact arrays (no free slots).

    Links are stored with i < j; t_{i,l} = (cos(phi_i + th_i), sin(phi_i + th_i)).
    """

    r: np.ndarray  # (N, 2)
    phi: np.ndarray  # (N,)
    r0: np.ndarray  # (N, 2)
    phi0: np.ndarray  # (N,)
    fixed: np.ndarray  # (N,) bool
    li: np.ndarray  # (M,) int
    lj: np.ndarray  # (M,) int
    ell: np.ndarray  # (M,)
    thi: np.ndarray  # (M,)
    thj: np.ndarray  # (M,)
    t: float = 0.0

    @property
    def n(self) -> int:
        return self.r.shape[0]

    @property
    def n_links(self) -> int:
        return self.li.shape[0]

    def copy(self) -> NPState:
        return NPState(
            *(np.array(getattr(self, f)) for f in "r phi r0 phi0 fixed li lj ell thi thj".split()),
            t=self.t,
        )


def initial_state(seed: int = 0, n: int = 400, box: float = 20.0, params=None) -> NPState:
    """The identical initial layer as :func:`jaxnodule.init_state`, as NumPy arrays.

    This is the only place JAX is used (once, before any timing).
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from .._core import Params, init_state

    p = Params(**as_param_dict(params))
    st = init_state(seed, n, box, p, dtype=jnp.float64)
    pa, lk = st.particles, st.links
    act = np.asarray(lk.active)
    i = np.asarray(lk.i)[act].astype(np.int64)
    j = np.asarray(lk.j)[act].astype(np.int64)
    thi = np.asarray(lk.theta_i, np.float64)[act]
    thj = np.asarray(lk.theta_j, np.float64)[act]
    swap = i > j  # keep i < j (swapping the ends swaps their directions)
    i[swap], j[swap] = j[swap], i[swap].copy()
    thi[swap], thj[swap] = thj[swap], thi[swap].copy()
    return NPState(
        r=np.array(pa.r, np.float64),
        phi=np.array(pa.phi, np.float64),
        r0=np.array(pa.r0, np.float64),
        phi0=np.array(pa.phi0, np.float64),
        fixed=np.array(pa.fixed, bool),
        li=i,
        lj=j,
        ell=np.array(lk.ell, np.float64)[act],
        thi=thi,
        thj=thj,
        t=0.0,
    )


def initial_state_numpy(seed: int = 0, n: int = 400, box: float = 20.0, params=None) -> NPState:
    """The same initial layer without JAX compilation: jaxnodule's NumPy RSA packing
    (:func:`jaxnodule.random_packing`, identical positions) and links between
    scipy Delaunay neighbours closer than d_max, stress-free (as ``make_links``).

    Equal to :func:`initial_state` except for degenerate (co-circular) Delaunay edges,
    which jaxnodule leaves out; a few seconds faster, for tests.
    """
    from .._core import boundary_mask, random_packing

    p = as_param_dict(params)
    r = random_packing(n, box, p["d_min"], seed)
    e = delaunay_edges(r)
    dv = r[e[:, 1]] - r[e[:, 0]]
    d = np.sqrt(np.einsum("ij,ij->i", dv, dv))
    keep = d < p["d_max"]
    e, dv, d = e[keep], dv[keep], d[keep]
    ang = np.arctan2(dv[:, 1], dv[:, 0])
    return NPState(
        r=r,
        phi=np.zeros(n),
        r0=r.copy(),
        phi0=np.zeros(n),
        fixed=boundary_mask(r, box, p["fixed_band"]),
        li=e[:, 0].astype(np.int64),
        lj=e[:, 1].astype(np.int64),
        ell=d,
        thi=ang,
        thj=ang + np.pi,
        t=0.0,
    )


def delaunay_edges(r) -> np.ndarray:
    """(E, 2) unique Delaunay edges (i < j) of all positions."""
    s = Delaunay(r).simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)
