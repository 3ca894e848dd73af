"""Where a scan's tasks run: in this process (the default), or on a Dask cluster.

An executor maps a picklable function over a list of picklable items and returns one
result per item, in order. Scans (:func:`jaxnodule.run_scan`), the bridge's seed ensembles
and anything else made of independent (point, seed) tasks take ``executor=``; the task
itself (:func:`._task.run_task`) is the same wherever it runs, so results are too.

**Why Dask, not Ray.** Our users are biophysics groups on university clusters first and
cloud users second. Dask runs where they already are: ``dask-jobqueue`` submits workers as
ordinary SLURM/PBS/SGE/LSF/HTCondor jobs from a login node with no administrator help, and
``dask scheduler --scheduler-file`` with ``srun dask worker`` works inside one allocation;
cloud users get the same ``tcp://`` scheduler from Coiled, Kubernetes or a VM. It is pure
Python (the ``dask`` extra adds ~10 MB), its scheduler retries a task whose worker died
(``distributed.scheduler.allowed-failures``) and, with ``retries=``, one that raised.
Ray serves the cloud case as well, but on SLURM it needs a hand-written head/worker job
script and a ~100 MB wheel per environment, and its strengths (actors, a shared object
store for large arrays) are not what independent file-writing tasks need.

**Flags, next to the loop that handles them** (:meth:`DaskExecutor.map`):

* a task that *raised* is resubmitted by the scheduler up to ``retries`` times (counted
  as *retried*); then it counts as *failed* and its exception is returned in its result;
* a task whose *worker died* (killed, out of memory, node lost) is rescheduled on another
  worker up to ``allowed-failures`` times (Dask's default 3; counted as *retried*); then
  it fails with ``KilledWorker``. The retry resumes the dead worker's partial file;
* a deterministic simulation stop is not an exception: the task returns
  ``status="failed"`` and is never retried (:mod:`._task`).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
import time
import uuid

from .._errors import ExecutorError

__all__ = ["DaskExecutor", "InProcessExecutor", "connected", "make_executor"]

_SLUG = re.compile(r"[^\w=.,-]+")
_INSTALL = "pip install 'jaxnodule[dask]'"
_JOBQUEUE = {
    "slurm": ("SLURMCluster", "sbatch"),
    "pbs": ("PBSCluster", "qsub"),
    "sge": ("SGECluster", "qsub"),
    "lsf": ("LSFCluster", "bsub"),
    "htcondor": ("HTCondorCluster", "condor_submit"),
}


class InProcessExecutor:
    """Run the tasks one after another in this process (today's behaviour; nothing to start).

    The compiled event loop is reused from one task to the next, so only the first pays
    the compilation.
    """

    name = "inprocess"
    compile_cache = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, fn, items, *, names=None, quiet=False) -> list:
        """``[fn(item) for item in items]``, announcing each under ``names``."""
        out = []
        for i, item in enumerate(items):
            if names is not None and len(items) > 1 and not quiet:
                print(f"run {names[i]}", file=sys.stderr)
            out.append(fn(item))
        return out


@contextlib.contextmanager
def connected(executor):
    """``executor``, connected for the block: a DaskExecutor not yet entered is entered
    here and closed after; an entered one, or an in-process one, is used as it is."""
    if executor.name == "inprocess" or getattr(executor, "client", None) is not None:
        yield executor
        return
    with executor:
        yield executor


def _require(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ExecutorError(
            f"the Dask executor needs the optional dependency {module!r}, which is not "
            f"installed: {_INSTALL}"
        ) from None


def _task_state(dask_scheduler=None, keys=(), retries=0):
    """On the scheduler: how many of ``keys`` were retried (raised, or lost a worker)."""
    n = 0
    for k in keys:
        ts = dask_scheduler.tasks.get(k)
        if ts is not None and (ts.suspicious > 0 or (ts.retries or 0) < retries):
            n += 1
    return n


def _worker_check(probe):
    """On a worker: can it see ``probe`` (shared file system) and which jaxnodule is it?"""
    try:
        from .._version import __version__
    except ImportError:  # pragma: no cover - a worker without jaxnodule cannot unpickle this
        __version__ = None
    return {"sees_output": os.path.exists(probe), "version": __version__}


class DaskExecutor:
    """Run tasks on a Dask cluster: an existing scheduler, a batch-queue cluster, or a local one.

    Exactly one of ``scheduler``, ``scheduler_file``, ``cluster`` and ``jobqueue`` may be
    given; with none a local cluster of ``workers`` processes is started (and closed
    again). Use it as a context manager, or let :func:`jaxnodule.run_scan` enter it.

    Args:
        scheduler: a scheduler address, ``tcp://host:8786`` (``host:8786`` is taken as tcp).
        scheduler_file: the JSON file written by ``dask scheduler --scheduler-file F``
            (the usual pattern inside one SLURM allocation).
        cluster: a Dask cluster object built in Python, e.g. ``dask_jobqueue.SLURMCluster``
            with your account and queue (its ``scale`` is yours to call).
        jobqueue: ``"slurm"``, ``"pbs"``, ``"sge"``, ``"lsf"`` or ``"htcondor"``: build that
            dask-jobqueue cluster from ``~/.config/dask/jobqueue.yaml`` and ask for
            ``workers`` jobs.
        workers: local worker processes (default: one per core) or batch jobs (default 1).
        retries: resubmissions of a task that raised (see the module docstring).
        connect_timeout: seconds to wait for the scheduler before giving up.
        compile_cache: root of the per-machine persistent compilation cache the workers use
            (:func:`jaxnodule.internal.enable_compile_cache`); ``None`` for none. Default
            ``~/.cache/jaxnodule/xla`` (``$JAXNODULE_COMPILE_CACHE``).

    Raises:
        ExecutorError: (on entry) Dask is not installed, the scheduler cannot be reached
            within ``connect_timeout``, or the batch system is not configured.
    """

    name = "dask"

    def __init__(
        self,
        scheduler: str | None = None,
        *,
        scheduler_file: str | None = None,
        cluster=None,
        jobqueue: str | None = None,
        workers: int | None = None,
        retries: int = 2,
        connect_timeout: float = 10.0,
        compile_cache: str | None = "default",
    ):
        given = [
            n
            for n, v in (
                ("scheduler", scheduler),
                ("scheduler_file", scheduler_file),
                ("cluster", cluster),
                ("jobqueue", jobqueue),
            )
            if v is not None
        ]
        if len(given) > 1:
            raise ExecutorError(f"give at most one of {', '.join(given)} to DaskExecutor")
        if jobqueue is not None and jobqueue not in _JOBQUEUE:
            raise ExecutorError(
                f"jobqueue={jobqueue!r} is not one of {', '.join(_JOBQUEUE)} (dask-jobqueue)"
            )
        if workers is not None and workers < 1:
            raise ExecutorError(f"workers={workers} must be >= 1")
        if retries < 0:
            raise ExecutorError(f"retries={retries} must be >= 0")
        if scheduler is not None and "://" not in scheduler:
            scheduler = "tcp://" + scheduler
        if compile_cache == "default":
            from ._cache import default_cache_root

            compile_cache = default_cache_root()
        self.scheduler, self.scheduler_file, self.cluster = scheduler, scheduler_file, cluster
        self.jobqueue, self.workers, self.retries = jobqueue, workers, retries
        self.connect_timeout, self.compile_cache = connect_timeout, compile_cache
        self.client = None
        self._own_cluster = None

    # -- connecting ---------------------------------------------------------------------
    def _jobqueue_cluster(self):
        mod = _require("dask_jobqueue")
        cls_name, submit = _JOBQUEUE[self.jobqueue]
        if shutil.which(submit) is None:
            raise ExecutorError(
                f"--jobqueue {self.jobqueue}: `{submit}` is not on PATH; run this from a "
                f"login node of the {self.jobqueue.upper()} cluster"
            )
        try:
            cluster = getattr(mod, cls_name)()
        except ValueError as exc:
            raise ExecutorError(
                f"dask-jobqueue could not build a {cls_name}: {exc}. Set cores, memory (and "
                f"queue, account, walltime) under jobqueue.{self.jobqueue} in "
                "~/.config/dask/jobqueue.yaml (https://jobqueue.dask.org/en/latest/"
                "configuration.html)"
            ) from None
        cluster.scale(jobs=self.workers or 1)
        return cluster

    def __enter__(self):
        distributed = _require("distributed")
        timeout = f"{self.connect_timeout}s"
        try:
            if self.scheduler is not None:
                self.client = distributed.Client(self.scheduler, timeout=timeout)
            elif self.scheduler_file is not None:
                if not os.path.exists(self.scheduler_file):
                    raise ExecutorError(
                        f"scheduler file {self.scheduler_file!r} does not exist; start the "
                        f"scheduler with `dask scheduler --scheduler-file {self.scheduler_file}`"
                    )
                self.client = distributed.Client(
                    scheduler_file=self.scheduler_file, timeout=timeout
                )
            elif self.cluster is not None:
                self.client = distributed.Client(self.cluster, timeout=timeout)
            else:
                if self.jobqueue is not None:
                    self._own_cluster = self._jobqueue_cluster()
                else:
                    self._own_cluster = distributed.LocalCluster(
                        n_workers=self.workers or os.cpu_count() or 1,
                        threads_per_worker=1,  # one run per process: XLA threads its own work
                        processes=True,
                        dashboard_address=":0",
                    )
                self.client = distributed.Client(self._own_cluster, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            where = self.scheduler or self.scheduler_file or "the cluster"
            raise ExecutorError(
                f"could not reach the Dask scheduler at {where} within "
                f"{self.connect_timeout:g} s ({type(exc).__name__}: {exc}); check the "
                "address and that `dask scheduler` is running there, or leave --scheduler "
                "out to start a local cluster"
            ) from None
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._own_cluster is not None:
            self._own_cluster.close()
            self._own_cluster = None
        return False

    @property
    def dashboard_link(self) -> str | None:
        """The dashboard URL, when the scheduler serves one (Dask's needs bokeh)."""
        if self.client is None:
            return None
        try:
            if "dashboard" not in self.client.scheduler_info()["services"]:
                return None
            return self.client.dashboard_link
        except (KeyError, AttributeError):
            return None

    def check_workers(self, folder: str) -> None:
        """Every worker can write where the scan writes, and runs this jaxnodule version.

        Raises:
            ExecutorError: a worker cannot see ``folder`` (not a shared file system), or
                runs another jaxnodule version (or none).
        """
        from .._version import __version__

        os.makedirs(folder, exist_ok=True)
        probe = os.path.join(folder, f".jaxnodule-probe-{uuid.uuid4().hex}")
        with open(probe, "w") as fh:
            fh.write("probe\n")
        try:
            seen = self.client.run(_worker_check, probe)
        finally:
            os.remove(probe)
        blind = [w for w, r in seen.items() if not r["sees_output"]]
        if blind:
            raise ExecutorError(
                f"workers {', '.join(blind)} cannot see the output folder {folder!r}: write "
                "the scan to a file system shared by this machine and every worker (a "
                "cluster's shared home or scratch), with --out"
            )
        other = {w: r["version"] for w, r in seen.items() if r["version"] != __version__}
        if other:
            raise ExecutorError(
                f"workers run another jaxnodule than this {__version__}: {other}; install the "
                "same version in the workers' environment"
            )

    # -- running ------------------------------------------------------------------------
    def map(self, fn, items, *, names=None, quiet=False) -> list:
        """Submit ``fn(item)`` for every item; wait, with one progress bar for all of them.

        Returns:
            One result per item, in order. A task that failed after its retries returns
            ``{"status": "failed", "error": ...}`` in place of its result.
        """
        if self.client is None:
            raise ExecutorError("enter the DaskExecutor (`with DaskExecutor(...) as ex:`) first")
        names = names or [str(i) for i in range(len(items))]
        token = uuid.uuid4().hex[:8]
        # keys name the task on the dashboard: "jaxnodule-F_star=4_seed_3-<token>"
        keys = [f"jaxnodule-{_SLUG.sub('_', n)[:80]}-{token}" for n in names]
        futures = [
            self.client.submit(fn, item, key=k, retries=self.retries, pure=False)
            for item, k in zip(items, keys, strict=True)
        ]
        t0 = time.time()
        if not quiet and self.dashboard_link:
            print(f"Dask dashboard: {self.dashboard_link}", file=sys.stderr)
        shown, last_seen = None, time.time()
        try:
            while True:
                status = [f.status for f in futures]
                done = status.count("finished")
                failed = sum(s in ("error", "cancelled") for s in status)
                if done + failed < len(futures) and self.client.status != "running":
                    # the scheduler is gone (or reconnecting): give it connect_timeout
                    if time.time() - last_seen > self.connect_timeout:
                        raise ExecutorError(
                            f"lost the Dask scheduler ({self.client.status}) with {done} of "
                            f"{len(futures)} tasks done; finished runs are saved, rerun with "
                            "--skip-complete (skip_complete=True) to do only the rest"
                        )
                else:
                    last_seen = time.time()
                if not quiet and self.client.status == "running":
                    retried = self.client.run_on_scheduler(
                        _task_state, keys=keys, retries=self.retries
                    )
                    shown = _bar(done, failed, retried, len(futures), t0, shown)
                if done + failed == len(futures):
                    break
                time.sleep(0.5)
        except KeyboardInterrupt:
            self.client.cancel(futures)
            raise
        finally:
            if not quiet and sys.stderr.isatty():
                sys.stderr.write("\n")
        out = []
        for f, name in zip(futures, names, strict=True):
            if f.status == "finished":
                out.append(f.result())
            else:
                exc = f.exception()
                err = f"{type(exc).__name__}: {exc}"
                out.append({"status": "failed", "name": name, "error": err})
        return out


def _bar(done: int, failed: int, retried: int, total: int, t0: float, shown) -> tuple:
    """Redraw the one progress line on a terminal; in a log, write a line per change."""
    counts = (done, failed, retried)
    tty = sys.stderr.isatty()
    if not tty and counts == shown:
        return shown
    width = 30
    k = int(width * (done + failed) / max(total, 1))
    line = (
        f"[{'#' * k}{'-' * (width - k)}] {done}/{total} done, {failed} failed, "
        f"{retried} retried  {time.time() - t0:6.1f} s"
    )
    sys.stderr.write(("\r" + line) if tty else (line + "\n"))
    sys.stderr.flush()
    return counts


def make_executor(
    executor: str | None = None,
    *,
    scheduler: str | None = None,
    scheduler_file: str | None = None,
    jobqueue: str | None = None,
    workers: int | None = None,
    compile_cache: str | None = "default",
    connect_timeout: float = 10.0,
):
    """An executor from command-line style options (``executor`` None: dask if an address
    or batch system is given, else in process)."""
    remote = scheduler or scheduler_file or jobqueue
    if executor is None:
        executor = "dask" if remote else "inprocess"
    if executor == "inprocess":
        if remote or workers is not None:
            raise ExecutorError(
                "--scheduler, --scheduler-file, --jobqueue and --workers need --executor dask"
            )
        return InProcessExecutor()
    if executor == "dask":
        return DaskExecutor(
            scheduler,
            scheduler_file=scheduler_file,
            jobqueue=jobqueue,
            workers=workers,
            compile_cache=compile_cache,
            connect_timeout=connect_timeout,
        )
    raise ExecutorError(
        f"executor {executor!r} is not one of 'inprocess', 'dask' (why not Ray: "
        "docs/distributed.md)"
    )
