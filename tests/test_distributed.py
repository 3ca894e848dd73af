"""Scans on Dask survive faults: a killed worker, a dead cluster (issue 20).

A real local Dask cluster (worker processes under nannies) runs the small scene for 4 h,
one frame per chunk, four seeds. The reference is the same scan in one plain process.

* ``test_killed_worker_...``: a worker is SIGKILLed while its task has written 3 or more
  of 25 frames. The scheduler reschedules the task, the retry resumes the partial file
  (its ``resumed_at`` records where), and every run file, the killed one included, is bit
  for bit the in-process result; so is ``summary.json``. Mutants caught: a task that
  restarts from frame 0 (no ``resumed_at``), a resume that is not bit-exact, a retry
  that is not made (the scan raises), a summary gathered differently on Dask.
* ``test_rerun_after_the_whole_cluster_died_...``: the CLI's whole process group (client,
  scheduler and worker) is SIGKILLed mid-scan; ``--skip-complete`` then leaves complete
  files byte for byte alone, resumes the partial one, and ends at the reference.
* The error paths: an unreachable scheduler, a missing optional dependency and a batch
  system that is not there each give a clear error within seconds.

The persistent compilation cache is shared by the reference and the workers (a fresh
folder per test session), so each worker process loads the event loop instead of
compiling it: that is also what makes this file cheap enough for CI.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import jaxnodule as jn
from jaxnodule.internal import Frames, cli_main, read_run

distributed = pytest.importorskip("distributed")

SEEDS = (0, 1, 2, 3)
TOTAL = 25  # 4 h at a frame per 10 min
ARGS = ["small", "--t-end", "4", "--chunk-frames", "1", "--seeds", "0,1,2,3", "--quiet"]


def _env(cache):
    return dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        OPENBLAS_NUM_THREADS="1",
        JAXNODULE_COMPILE_CACHE=str(cache),
    )


def _cli(args, cache, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "jaxnodule.cli", "run", *args],
        env=_env(cache),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _frames_done(path):
    try:
        return int(read_run(str(path)).meta["frames_done"])
    except (ValueError, OSError, KeyError):
        return 0


def _complete(path):
    try:
        return bool(read_run(str(path)).meta["complete"])
    except (ValueError, OSError, KeyError):
        return False


def _path(folder, seed):
    return folder / f"run_seed{seed}.npz"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("xla")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    """The scan in one process (writes the compilation cache the workers then load)."""
    folder = tmp_path_factory.mktemp("ref")
    res = _cli([*ARGS, "--out", str(folder), "--compile-cache", str(cache)], cache)
    assert res.returncode == 0, res.stderr[-3000:]
    for s in SEEDS:
        assert read_run(str(_path(folder, s))).meta["frames_done"] == TOTAL
    return folder


def _assert_same_run(a_path, b_path):
    a, b = read_run(str(a_path)), read_run(str(b_path))
    assert a.meta["complete"] and b.meta["complete"]
    for name in Frames._fields:
        np.testing.assert_array_equal(getattr(a.frames, name), getattr(b.frames, name), name)
    assert len(a.carry_leaves) == len(b.carry_leaves)
    for x, y in zip(a.carry_leaves, b.carry_leaves, strict=True):
        np.testing.assert_array_equal(x, y)


def _summary(folder):
    with open(folder / "summary.json") as fh:
        return json.load(fh)


def _scene():
    base = jn.load_scene("small")
    return jn.validate_scene(base._replace(seeds=SEEDS, output=base.output._replace(t_end_h=4.0)))


def _wait_for_partial(folder, alive, at_least=3, timeout=400):
    """A seed whose file is partial with ``at_least`` frames (polled every 20 ms)."""
    t0 = time.time()
    while True:
        for s in SEEDS:
            if at_least <= _frames_done(_path(folder, s)) < TOTAL:
                return s
        if not alive() or time.time() - t0 > timeout:
            pytest.fail("the scan ended or stalled before a task could be interrupted")
        time.sleep(0.02)


@pytest.mark.slow
def test_killed_worker_loses_only_its_task_and_the_retry_is_bit_identical(
    tmp_path, reference, cache, capsys
):
    folder = tmp_path / "scan"
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    try:
        executor = jn.DaskExecutor(cluster=cluster, compile_cache=str(cache))
        box: dict = {}

        def scan():
            try:
                box["outs"] = jn.run_scan(
                    _scene(), str(folder), chunk_frames=1, quiet=False, executor=executor
                )
            except BaseException as exc:  # noqa: BLE001 - reported by the test
                box["exc"] = exc

        thread = threading.Thread(target=scan)
        thread.start()
        victim = _wait_for_partial(folder, thread.is_alive)
        with distributed.Client(cluster) as client:
            holder = [
                addr
                for addr, keys in client.processing().items()
                if any(f"seed_{victim}-" in str(k) for k in keys)
            ]
            assert len(holder) == 1, client.processing()
            pid = client.run(os.getpid, workers=holder)[holder[0]]
            killed_at = _frames_done(_path(folder, victim))
            os.kill(pid, signal.SIGKILL)
        thread.join(timeout=600)
        assert not thread.is_alive(), "the scan did not finish after the worker was killed"
        assert "exc" not in box, repr(box.get("exc"))
    finally:
        cluster.close()

    # the one progress line (a line per change when stderr is not a terminal) counted the
    # retry, read from the scheduler (a worker may hold a second, queued task: >= 1)
    progress = [ln for ln in capsys.readouterr().err.splitlines() if " done, " in ln]
    assert progress and "4/4 done, 0 failed" in progress[-1], progress[-3:]
    assert int(progress[-1].split(" failed, ")[1].split(" retried")[0]) >= 1, progress[-1]
    assert 3 <= killed_at < TOTAL
    resumed = read_run(str(_path(folder, victim))).meta.get("resumed_at")
    assert resumed is not None and resumed[0] >= killed_at, resumed  # resumed, not restarted
    for s in SEEDS:
        _assert_same_run(_path(folder, s), _path(reference, s))
    assert _summary(folder) == _summary(reference)


@pytest.mark.slow
def test_rerun_after_the_whole_cluster_died_skips_complete_files_and_resumes(
    tmp_path, reference, cache
):
    folder = tmp_path / "scan"
    args = [*ARGS, "--executor", "dask", "--workers", "1", "--out", str(folder)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxnodule.cli", "run", *args],
        env=_env(cache),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # client, scheduler and worker in one process group
    )
    try:
        t0 = time.time()
        while not (
            any(_complete(_path(folder, s)) for s in SEEDS)
            and any(3 <= _frames_done(_path(folder, s)) < TOTAL for s in SEEDS)
        ):
            if proc.poll() is not None or time.time() - t0 > 400:
                pytest.fail(f"scan ended before the cluster was killed: {proc.stderr.read()}")
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the whole cluster dies
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    complete = {s: _path(folder, s).read_bytes() for s in SEEDS if _complete(_path(folder, s))}
    partial = [s for s in SEEDS if 3 <= _frames_done(_path(folder, s)) < TOTAL]
    assert complete and partial

    res = _cli([*args, "--skip-complete"], cache)
    assert res.returncode == 0, res.stderr[-3000:]
    for s, data in complete.items():
        assert f"run_seed{s}.npz is complete; skipped" in res.stdout
        assert _path(folder, s).read_bytes() == data  # not rewritten
    for s in partial:
        assert read_run(str(_path(folder, s))).meta.get("resumed_at"), s
    for s in SEEDS:
        _assert_same_run(_path(folder, s), _path(reference, s))
    assert _summary(folder) == _summary(reference)


def test_unreachable_scheduler_is_a_clear_error_within_seconds(tmp_path, capsys):
    t0 = time.time()
    with pytest.raises(jn.ExecutorError, match=r"tcp://127\.0\.0\.1:9 within 2 s"):
        with jn.DaskExecutor("127.0.0.1:9", connect_timeout=2):
            pass
    assert time.time() - t0 < 30  # a hang guard, not a benchmark
    rc = cli_main(
        [
            "run",
            "small",
            "--scheduler",
            "tcp://127.0.0.1:9",
            "--out",
            str(tmp_path / "x"),
            "--quiet",
        ]
    )
    assert rc != 0
    assert "tcp://127.0.0.1:9" in capsys.readouterr().err


def test_missing_engine_names_the_install_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(jn.ExecutorError, match=r"pip install 'jaxnodule\[dask\]'"):
        with jn.DaskExecutor():
            pass


def test_batch_system_and_option_errors_name_the_fix(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(jn.ExecutorError, match="`sbatch` is not on PATH"):
        with jn.DaskExecutor(jobqueue="slurm"):
            pass
    with pytest.raises(jn.ExecutorError, match="one of slurm"):
        jn.DaskExecutor(jobqueue="torque")
    with pytest.raises(jn.ExecutorError, match="at most one of scheduler, jobqueue"):
        jn.DaskExecutor("tcp://a:1", jobqueue="slurm")
    from jaxnodule.internal import make_executor

    with pytest.raises(jn.ExecutorError, match="need --executor dask"):
        make_executor("inprocess", scheduler="tcp://a:1")


def test_machine_key_separates_cpus_with_different_features():
    """Two machines that differ only in one CPU flag get different cache folders."""
    from jaxnodule.internal import machine_key

    a = machine_key("Some CPU|avx2 fma sse4_2")
    b = machine_key("Some CPU|avx2 avx512f fma sse4_2")
    assert a != b and machine_key("Some CPU|avx2 fma sse4_2") == a
    assert machine_key() == machine_key()  # this machine, stable
