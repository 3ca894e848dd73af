"""JAX's persistent compilation cache, one folder per kind of machine.

A scan's tasks all run the same compiled event loop; without a cache every worker process
compiles it again (about 25 s of XLA time for the small scene on one core of this project's
CI machine, most of the first task). With JAX's persistent cache the second process that
needs an executable loads it from disk instead.

**Why the folder is keyed by the CPU.** XLA:CPU compiles for the host's instruction set
(AVX2, AVX-512, ...). On a cluster the cache folder usually sits on a shared home
directory, and an executable compiled on a node with AVX-512 would crash with SIGILL on a
node without it. JAX's own cache key names the backend and the compile options, not every
CPU feature, so :func:`machine_key` adds the processor model and feature flags (Linux
``/proc/cpuinfo``), the architecture, and the jax/jaxlib versions: machines that could not
share an executable never share a folder; identical nodes share one.
"""

from __future__ import annotations

import hashlib
import os
import platform

__all__ = ["default_cache_root", "enable_compile_cache", "machine_key"]

ENV_VAR = "JAXNODULE_COMPILE_CACHE"


def _cpu_description() -> str:
    """Processor model and feature flags (Linux), else what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as fh:
            text = fh.read()
    except OSError:
        return f"{platform.processor()}|{platform.machine()}"
    model = flags = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Processor", "cpu model") and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = " ".join(sorted(value.split()))
    return f"{model}|{flags}"


def machine_key(cpu: str | None = None) -> str:
    """A folder name shared exactly by machines that can share XLA:CPU executables.

    Args:
        cpu: the CPU description to key on (default this machine's model and flags).

    Returns:
        ``"<arch>-<16 hex digits>"``, a hash of the CPU model and feature flags, the
        architecture, the OS, and the jax and jaxlib versions.
    """
    import jax
    import jaxlib

    parts = [
        platform.machine(),
        platform.system(),
        _cpu_description() if cpu is None else cpu,
        jax.__version__,
        getattr(jaxlib, "__version__", "?"),
    ]
    digest = hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]
    return f"{platform.machine()}-{digest}"


#: Values of ``$JAXNODULE_COMPILE_CACHE`` that switch the cache off (the test suite sets
#: one: a cache write segfaulted once in a CI trial with jax 0.10.2 on CPU).
OFF_VALUES = ("off", "none", "0")


def default_cache_root() -> str | None:
    """``$JAXNODULE_COMPILE_CACHE``, else ``$XDG_CACHE_HOME/jaxnodule/xla`` (``~/.cache``).

    Returns ``None`` (no cache) when the variable is one of :data:`OFF_VALUES`.
    """
    if os.environ.get(ENV_VAR):
        if os.environ[ENV_VAR].strip().lower() in OFF_VALUES:
            return None
        return os.environ[ENV_VAR]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxnodule", "xla")


def enable_compile_cache(
    root: str | None = None, *, min_compile_seconds: float = 1.0
) -> str | None:
    """Point JAX's persistent compilation cache at ``root/machine_key()``.

    Call it before the first compilation of the process (a worker calls it at the start of
    its first task). Executables that took less than ``min_compile_seconds`` to compile are
    not written: the small helper jits are cheaper to rebuild than to load.

    Args:
        root: the cache root (default :func:`default_cache_root`).
        min_compile_seconds: the smallest compile time worth caching.

    Returns:
        The folder used, or ``None`` when no root is given and ``$JAXNODULE_COMPILE_CACHE``
        switches the cache off.
    """
    import jax

    root = root or default_cache_root()
    if root is None:
        return None
    path = os.path.join(root, machine_key())
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
