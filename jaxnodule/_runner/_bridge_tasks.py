"""The bridge's seed ensembles as tasks, on any executor (in process or Dask).

A coefficient of the continuum limit is a mean over independent layers (issue 15 asks
for ≥ 32 seeds per density); each (density, seed) is one task. :func:`modulus_ensemble`
runs :func:`jaxnodule.internal.layer_modulus` over a grid of densities and seeds on an
executor and returns the results in grid order, so the benchmark
(``benchmarks/bridge_modulus.py --executor dask``) and a notebook get the same numbers
wherever the layers were measured.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["ModulusTask", "modulus_ensemble", "run_modulus_task"]


class ModulusTask(NamedTuple):
    """One layer of a modulus ensemble, as plain data.

    Attributes:
        params: the :class:`jaxnodule.Params` fields as floats.
        n: cells N.
        density: cells per d0² (sets L = (N/ρ)^(1/2)).
        seed: placement seed.
        options: keyword arguments for :func:`jaxnodule.internal.elastic_modulus`, as
            ``(name, value)`` pairs.
    """

    params: tuple
    n: int
    density: float
    seed: int
    options: tuple = ()


def run_modulus_task(task: ModulusTask):
    """Measure one layer in float64 (the bridge's accuracy needs it); a ModulusResult."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from .._bridge import layer_modulus
    from .._core import Params

    return layer_modulus(
        Params(**dict(task.params)),
        n=task.n,
        density=task.density,
        seed=task.seed,
        **dict(task.options),
    )


def modulus_ensemble(
    params,
    *,
    n: int,
    densities,
    seeds,
    executor=None,
    quiet: bool = True,
    **options,
) -> list[list]:
    """:func:`jaxnodule.internal.layer_modulus` for every (density, seed), on an executor.

    Args:
        params: :class:`jaxnodule.Params`.
        n: cells N (the same at every density: one compilation).
        densities: cells per d0².
        seeds: placement seeds (independent layers).
        executor: :class:`jaxnodule.InProcessExecutor` (default) or
            :class:`jaxnodule.DaskExecutor` (entered here if it is not already).
        quiet: no progress line.
        **options: passed to :func:`jaxnodule.internal.elastic_modulus` (``strain``,
            ``margin``, ...).

    Returns:
        ``results[i][j]``: the ModulusResult at ``densities[i]``, ``seeds[j]``.

    Raises:
        ExecutorError: some tasks failed after their retries (the message names them).
    """
    from .._errors import ExecutorError
    from ._executor import InProcessExecutor, connected

    executor = InProcessExecutor() if executor is None else executor
    fields = tuple((k, float(v)) for k, v in params._asdict().items())
    opts = tuple(sorted(options.items()))
    grid = [(float(rho), int(s)) for rho in densities for s in seeds]
    tasks = [ModulusTask(fields, int(n), rho, s, opts) for rho, s in grid]
    names = [f"modulus rho={rho:g} seed {s}" for rho, s in grid]
    with connected(executor):
        flat = executor.map(run_modulus_task, tasks, names=names, quiet=quiet)
    lost = [r for r in flat if isinstance(r, dict) and r.get("status") == "failed"]
    if lost:
        raise ExecutorError(
            f"{len(lost)} of {len(flat)} modulus tasks failed after their retries: "
            + "; ".join(f"{r['name']}: {r['error']}" for r in lost)
        )
    k = len(seeds)
    return [flat[i * k : (i + 1) * k] for i in range(len(densities))]
