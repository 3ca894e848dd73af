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
# No persistent compilation cache (`jaxnodule run` turns it on by default; "off" keeps it
# off here and in the CLI subprocesses, which inherit the environment): with jax 0.10.2 on
# CPU a cache write segfaulted (compilation_cache.put_executable_and_time) in a CI trial
# run. test_cli_and_notebooks checks the default-on cache in a subprocess of its own.
os.environ.setdefault("JAXNODULE_COMPILE_CACHE", "off")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


import gc  # noqa: E402

import pytest  # noqa: E402

# Every XLA:CPU executable maps each of its ~1000 kernels as separate 4 KiB pages (code,
# rodata, data): one compiled event loop adds ~3,500 memory mappings, measured with
# /proc/self/maps. The whole suite compiles far more than the kernel's vm.max_map_count
# (65,530) allows, and once mmap fails LLVM aborts or segfaults inside
# backend_compile_and_load. Dropping the compiled executables unmaps them, so the cache is
# cleared whenever the count gets high (reuse across tests is kept below that).
_MAP_LIMIT = 30_000


def _n_maps() -> int:
    try:
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)
    except OSError:  # not Linux
        return 0


@pytest.fixture(autouse=True)
def _bounded_compiled_code():
    yield
    if _n_maps() > _MAP_LIMIT:
        from jaxnodule.internal import _jitted

        _jitted.cache_clear()
        jax.clear_caches()
        gc.collect()


# The longest test files run first, so that the two xdist workers (``--dist loadfile``
# hands out whole files in collection order) finish together instead of one worker
# starting a 7-minute file at the end.
_SLOW_FIRST = (
    "test_rules.py",
    "test_distributed.py",
    "test_stability_matrix.py",
    "test_particle_grad.py",
    "test_cli_and_notebooks.py",
    "test_fit.py",
    "test_paper_scenes.py",
    "test_simulation.py",
    "test_resume.py",
    "test_scene_compile.py",
)


def pytest_collection_modifyitems(config, items):
    def rank(item):
        name = item.path.name
        return _SLOW_FIRST.index(name) if name in _SLOW_FIRST else len(_SLOW_FIRST)

    items.sort(key=rank)  # stable: order within a file is kept
