"""Test configuration.

Accuracy tests run in float64; ``jax_enable_x64`` must be set before any jax array is created,
so it is done here at import time. Tests that measure float32 error build float32 arrays
explicitly.
"""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# jaxlib's CPU LU calls scipy's OpenBLAS; on a small shared machine its threads oversubscribe
# the cores and make the implicit diffrax solvers ~100x slower (see continuum/_threads.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# No persistent compilation cache: with jax 0.10.2 on CPU a cache write segfaulted
# (compilation_cache.put_executable_and_time) in a CI trial run.

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
