"""Opt-in helper against BLAS thread oversubscription on small shared CPUs."""

from __future__ import annotations

import ctypes
import glob
import os

__all__ = ["limit_blas_threads"]


def limit_blas_threads(n: int = 1) -> list[str]:
    """Sets the thread count of the OpenBLAS copies bundled with numpy and scipy.

    jaxlib's CPU LU/solve kernels call scipy's LAPACK. On a 2-core machine shared with
    other processes, multithreaded OpenBLAS made a 256×256 LU (the Newton matrix of the
    implicit solvers at N = 128) ~100× slower (0.14 s instead of 1 ms). Setting
    ``OPENBLAS_NUM_THREADS=1`` before Python starts has the same effect; this function
    does it at run time.

    Args:
        n: number of threads (>= 1).

    Returns:
        The library paths that were changed (empty if none were found).
    """
    if int(n) < 1:
        raise ValueError(f"limit_blas_threads: n={n!r} must be >= 1.")
    import numpy

    changed = []
    roots = [os.path.dirname(numpy.__file__) + ".libs"]
    try:
        import scipy

        roots.append(os.path.dirname(scipy.__file__) + ".libs")
    except ImportError:
        pass
    for root in roots:
        for path in glob.glob(os.path.join(root, "*openblas*.so*")):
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
                    fn(ctypes.c_int(int(n)))
                    changed.append(path)
                    break
    return changed
