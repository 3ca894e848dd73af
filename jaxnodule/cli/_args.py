"""Shared command-line options: ``NAME=VALUE`` (``--set``, ``--init``, ``--fix``), executors."""

from __future__ import annotations

import difflib
import math


def parse_assignments(
    items,
    *,
    option: str = "--set",
    names=None,
    positive: bool = False,
    commas: bool = False,
    error: type[Exception] = ValueError,
) -> dict[str, float]:
    """Parse ``NAME=VALUE`` strings into a dict of floats.

    Args:
        items: the option's values, e.g. ``["F_star=2", "alpha=0.1"]``.
        option: the option's name, for the messages.
        names: the valid names (``None``: any; the caller checks them).
        positive: values must be > 0 (fit parameters are fitted in log space).
        commas: an item may hold several assignments, ``"F_star=2,alpha=0.1"``.
        error: the exception class to raise (``FitError`` for ``jaxnodule fit``).

    Raises:
        error: for a malformed assignment, an unknown name, or a value that is not a
            finite number (or not > 0 with ``positive``), naming the option and the fix.
    """
    out: dict[str, float] = {}
    for item in items:
        for part in item.split(",") if commas else [item]:
            part = part.strip()
            if not part and commas:
                continue
            if "=" not in part:
                form = "NAME=VALUE[,NAME=VALUE]" if commas else "NAME=VALUE"
                raise error(f"{option} expects {form}, got {part!r}")
            name, _, text = part.partition("=")
            name = name.strip()
            if names is not None and name not in names:
                close = difflib.get_close_matches(name, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise error(
                    f"unknown parameter {name!r} in {option}; valid names are "
                    f"{', '.join(names)}{hint}"
                )
            try:
                value = float(text)
            except ValueError:
                raise error(f"{option} {name}: value {text!r} is not a number") from None
            if not math.isfinite(value):
                raise error(f"{option} {name}: value {text!r} must be finite")
            if positive and not value > 0:
                raise error(f"{option} {name}={text}: the value must be a finite number > 0")
            out[name] = value
    return out


def add_executor_args(ap, description: str) -> None:
    """The executor options (``--executor``, ``--scheduler``, ...) of ``run`` and ``fit``."""
    ex = ap.add_argument_group("executor", description)
    ex.add_argument(
        "--executor",
        choices=("inprocess", "dask"),
        default=None,
        help="inprocess (default), or dask (implied by --scheduler, --scheduler-file, "
        "--jobqueue); without an address dask starts a local cluster",
    )
    ex.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler, e.g. tcp://host:8786")
    ex.add_argument(
        "--scheduler-file", metavar="FILE", help="from `dask scheduler --scheduler-file FILE`"
    )
    ex.add_argument(
        "--jobqueue",
        choices=("slurm", "pbs", "sge", "lsf", "htcondor"),
        help="submit Dask workers as batch jobs (dask-jobqueue; cores, memory, queue and "
        "account from ~/.config/dask/jobqueue.yaml)",
    )
    ex.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local Dask worker processes (default one per core) or --jobqueue jobs",
    )
    ex.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the Dask scheduler before giving up (default 10)",
    )
    ex.add_argument(
        "--compile-cache",
        metavar="DIR",
        default=None,
        help="persistent XLA compilation cache root, one folder per kind of CPU under it "
        "(default, in this process and on Dask workers: $JAXNODULE_COMPILE_CACHE, else "
        "$XDG_CACHE_HOME/jaxnodule/xla or ~/.cache/jaxnodule/xla); a second run of the "
        "same scene then loads its compiled loop instead of compiling it",
    )
    ex.add_argument(
        "--no-compile-cache", action="store_true", help="no persistent compilation cache"
    )


def executor_from_args(args):
    """The executor the options of :func:`add_executor_args` ask for."""
    from .._runner import enable_compile_cache, make_executor

    cache = None if args.no_compile_cache else (args.compile_cache or "default")
    executor = make_executor(
        args.executor,
        scheduler=args.scheduler,
        scheduler_file=args.scheduler_file,
        jobqueue=args.jobqueue,
        workers=args.workers,
        compile_cache=cache,
        connect_timeout=args.connect_timeout,
    )
    if executor.name == "inprocess" and cache is not None:
        # on by default in this process too (issue 16: the README's second run skips the
        # event loop's compile); before the first compilation, which run_scan triggers
        enable_compile_cache(None if cache == "default" else cache)
    return executor
