"""A whole scan: every (scan point, seed) of a scene as a task, on an executor; the summary.

Tasks are :mod:`._task`, executors :mod:`._executor`; this module only builds the task
list, hands it over, reports skipped and failed runs, and gathers the summary, the same
way wherever the tasks ran.
"""

from __future__ import annotations

import os

from ._run import output_paths

__all__ = ["run_scan"]


def run_scan(
    scene,
    out: str | None = None,
    *,
    chunk_frames: int = 8,
    skip_complete: bool = False,
    summary: bool = True,
    quiet: bool = False,
    executor=None,
) -> list[str]:
    """Run every (scan point, seed) of a particle scene, each to its own atomic file.

    Every run is one task (:class:`jaxnodule.internal.RunTask`), run by ``executor``: in
    this process by default, or on a Dask cluster (:class:`jaxnodule.DaskExecutor`). A task
    resumes a partial file of the same run and, under ``skip_complete``, skips a complete
    one, so a scan interrupted anywhere (Ctrl-C, a killed worker, a lost cluster) continues
    with ``skip_complete=True`` and redoes only unfinished chunks.

    Args:
        scene: a validated :class:`jaxnodule.Scene`.
        out: a ``.npz`` path for a single run, or a folder for several (default
            ``out/SCENE``; see :func:`output_paths`).
        chunk_frames: frames per chunk written to disk.
        skip_complete: skip runs whose file is already complete (continue a scan).
        summary: write ``summary.json`` and the scene's figures after the runs.
        quiet: no progress bar.
        executor: an :class:`jaxnodule.InProcessExecutor` (default) or
            :class:`jaxnodule.DaskExecutor`, entered here if it is not already.

    Returns:
        The output paths, one per run, in scan order.

    Raises:
        SimulationError: some runs stopped on a flag (each file records it); the message
            lists them. The other runs' files and no summary are written.
        ExecutorError: the executor could not start, or some tasks failed after their
            retries (rerun with ``skip_complete=True`` to do only those).
    """
    from .._errors import ExecutorError, SimulationError
    from .._scenes import expand_scan, scene_to_toml
    from ._executor import InProcessExecutor, connected
    from ._task import RunTask, run_task

    executor = InProcessExecutor() if executor is None else executor
    runs = [(label, s) for label, _ in expand_scan(scene) for s in scene.seeds]
    subs = {label: scene_to_toml(sub) for label, sub in expand_scan(scene)}
    outs = output_paths(scene, runs, out)
    remote = executor.name != "inprocess"
    tasks = [
        RunTask(
            subs[label],
            label,
            seed,
            os.path.abspath(path) if remote else path,
            chunk_frames=chunk_frames,
            skip_complete=skip_complete,
            compile_cache=executor.compile_cache,
            quiet=quiet or remote,
        )
        for (label, seed), path in zip(runs, outs, strict=True)
    ]
    names = [f"{label or scene.name} seed {seed}" for label, seed in runs]
    if not remote:  # in process each run is announced with its file
        names = [f"{n} -> {p}" for n, p in zip(names, outs, strict=True)]
    with connected(executor):
        if remote:
            executor.check_workers(os.path.dirname(tasks[0].out))
        results = executor.map(run_task, tasks, names=names, quiet=quiet)
    for r in results:
        if r["status"] == "skipped":
            print(f"{r['out']} is complete; skipped")
    stopped = [r for r in results if r["status"] == "failed" and "out" in r]
    lost = [r for r in results if r["status"] == "failed" and "out" not in r]
    if lost:
        raise ExecutorError(
            f"{len(lost)} of {len(results)} tasks failed after their retries: "
            + "; ".join(f"{r['name']}: {r['error']}" for r in lost)
            + ". Finished runs are saved; rerun with --skip-complete to do only the rest"
        )
    if stopped:
        if len(results) == 1:
            raise SimulationError(stopped[0]["error"])
        raise SimulationError(
            f"{len(stopped)} of {len(results)} runs stopped on a flag (each file records "
            "it; no summary written): " + "; ".join(f"{r['out']}: {r['error']}" for r in stopped)
        )
    if summary:
        from .._plot import summarize_scene

        folder = os.path.dirname(os.path.abspath(outs[0]))
        prefix = "" if len(runs) > 1 else os.path.splitext(os.path.basename(outs[0]))[0] + "_"
        summarize_scene(
            scene, [(lab, s, o) for (lab, s), o in zip(runs, outs, strict=True)], folder, prefix
        )
        print(f"wrote {os.path.join(folder, prefix + 'summary.json')} and figures")
    return outs
