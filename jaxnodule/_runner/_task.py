"""One task of a scan: one (scene point, seed) run to its own atomic file.

:func:`run_task` is what every executor runs, in process or on a Dask worker, so a scan's
results do not depend on where it ran. A task is a plain, picklable :class:`RunTask` (the
scene travels as its TOML text), and running it is idempotent:

* a **complete** file is skipped under ``skip_complete`` (a rerun after the whole cluster
  died does only the missing work);
* a **partial** file written by this same scene point and seed (same scene TOML, label,
  seed, chunk size and package version) is resumed, bit for bit
  (tests/test_resume.py, tests/test_distributed.py). A worker killed mid-task therefore
  loses only the chunk it was computing: the retry continues from the last chunk written;
* anything else at the path is overwritten, as an in-process run always did.

A simulation that stops on a flag (:class:`jaxnodule.SimulationError`) is deterministic,
so retrying it elsewhere cannot help: the task returns it as ``status="failed"`` with the
message (the file records the error too) instead of raising. Any other exception (a full
disk, a lost file system) propagates, and the executor retries the task.
"""

from __future__ import annotations

import os
import platform
import time
from typing import NamedTuple

__all__ = ["RunTask", "run_task"]

# tasks this process has started: the first pays the compilation, later ones reuse it
_STARTED = [0]


class RunTask(NamedTuple):
    """One (scene point, seed) run, as plain data that pickles to any worker.

    Attributes:
        scene_toml: the scene point (scan already expanded), :func:`jaxnodule.scene_to_toml`.
        label: the scan label (``""`` without a scan), e.g. ``"F_star=4"``.
        seed: the random seed.
        out: the ``.npz`` path to write (on a file system the worker can reach).
        chunk_frames: frames per chunk written to disk.
        skip_complete: leave a complete file as it is.
        compile_cache: root of the persistent compilation cache, or ``None`` for none.
        quiet: no per-run progress bar (always on a worker, whose stderr nobody watches).
    """

    scene_toml: str
    label: str
    seed: int
    out: str
    chunk_frames: int = 8
    skip_complete: bool = False
    compile_cache: str | None = None
    quiet: bool = True


def _resumable(task: RunTask, version: str):
    """The partial run file at ``task.out`` if it belongs to this task, else ``None``."""
    from .._io import read_run

    if not os.path.exists(task.out):
        return None
    try:
        rf = read_run(task.out)
    except ValueError:
        return None
    m = rf.meta
    same = (
        m.get("scene_toml") == task.scene_toml
        and m.get("label", "") == task.label
        and int(m.get("seed", -1)) == task.seed
        and int(m.get("chunk_frames", -1)) == task.chunk_frames
        and m.get("version") == version
    )
    return rf if same else None


def run_task(task: RunTask) -> dict:
    """Run one task (see the module docstring for skip, resume and failure rules).

    Returns:
        A dict with ``out``, ``label``, ``seed``, ``status`` (``"ran"``, ``"resumed"``,
        ``"skipped"`` or ``"failed"``), ``error`` (the message, or ``""``),
        ``frames_before`` (frames already on disk when the task started), ``wall_seconds``
        of this attempt, and where it ran: ``host``, ``pid`` and ``nth`` (1 for the first
        task this process ran, which pays the compilation).
    """
    t0 = time.time()
    _STARTED[0] += 1
    where = {"host": platform.node(), "pid": os.getpid(), "nth": _STARTED[0]}
    base = {"out": task.out, "label": task.label, "seed": task.seed, **where}

    import jax

    from .._scenes import loads_scene

    sub = loads_scene(task.scene_toml)
    if _STARTED[0] == 1 and task.compile_cache:
        from ._cache import enable_compile_cache

        enable_compile_cache(task.compile_cache)
    if sub.numerics.dtype == "float64":
        jax.config.update("jax_enable_x64", True)

    from .._errors import SimulationError
    from .._version import __version__
    from ._run import is_complete, run_one

    if task.skip_complete and is_complete(task.out):
        return dict(base, status="skipped", error="", frames_before=-1, wall_seconds=0.0)
    rf = _resumable(task, __version__)
    if rf is not None and rf.meta.get("complete"):
        rf = None  # complete but not skipped: run again, as an in-process scan does
    before = 0 if rf is None else int(rf.meta["frames_done"])
    try:
        run_one(
            sub,
            task.seed,
            task.out,
            label=task.label,
            chunk_frames=task.chunk_frames,
            quiet=task.quiet,
            resume_file=rf,
        )
    except SimulationError as exc:
        return dict(
            base,
            status="failed",
            error=str(exc),
            frames_before=before,
            wall_seconds=time.time() - t0,
        )
    return dict(
        base,
        status="resumed" if rf is not None else "ran",
        error="",
        frames_before=before,
        wall_seconds=time.time() - t0,
    )
