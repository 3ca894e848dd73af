"""High-level simulation API: chunks of jitted frames, progress, ensembles via ``vmap``."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .._errors import GeometryWarning, SimulationError
from .._geometry import BUILD_FAILED, NEEDS_REBUILD, build_code, host_triangulation
from .._misc import renamed
from ._carry import ERR_GEOMETRY, Carry, Frames, Status, check_status, empty_frames
from ._config import SimConfig, n_frames_for
from ._init import init_state
from ._loop import initial_carry, run_frames
from ._params import PER_HOUR, Params, validate_params
from ._state import State

_BATCH_AXIS = "ensemble"


class Trajectory(NamedTuple):
    """Result of :func:`simulate`.

    Attributes:
        frames: :class:`Frames` with leading axis F (or (B, F) for ensembles).
        final: the loop :class:`Carry` at the end (state, counters, status).
    """

    frames: Frames
    final: Carry


# Bounded: each compiled event loop holds ~3,500 memory mappings (XLA:CPU maps every kernel
# separately) until it is dropped, and a process that keeps compiling new configurations
# (scans over box sizes, capacities, ...) would otherwise reach the kernel's
# vm.max_map_count (65,530), where compilation aborts. 8 configurations stay compiled.
@lru_cache(maxsize=8)
def _jitted(config: SimConfig, n_frames: int, batched: bool, mesh=None):
    if config.rebuild == "auto":  # the host rebuild needs simulate's driver loop
        config = config._replace(rebuild="callback" if batched else "host")
    if batched and config.rebuild == "host":
        raise ValueError(
            "SimConfig.rebuild='host' needs jaxnodule.simulate's driver loop; ensembles "
            "rebuild inside the loop: use rebuild='auto' or 'callback'"
        )

    def run(carry, params, frame0, n_valid):
        return run_frames(carry, params, config, n_frames, frame0, n_valid)

    def init(state, params):
        return initial_carry(state, params, config)

    if batched:
        run = jax.vmap(run, in_axes=(0, 0, None, None))
        init = jax.vmap(init)
    if mesh is not None:
        # shard_map, not a sharded jit: each device runs its own batched while_loop to its
        # own slowest member, with no cross-device reduction of the loop predicate
        # (check_vma=False: the loops mix per-member and replicated carries, which is
        # correct here because no collective is ever taken over the batch axis)
        batch = P(_BATCH_AXIS)
        run = jax.shard_map(
            run,
            mesh=mesh,
            in_specs=(batch, batch, P(), P()),
            out_specs=batch,
            check_vma=False,
        )
        init = jax.shard_map(
            init, mesh=mesh, in_specs=(batch, batch), out_specs=batch, check_vma=False
        )
    return jax.jit(init), jax.jit(run)


def _frames_done(carry: Carry, config: SimConfig, frame0: int, n_valid: int) -> int:
    """Frames a loop call saved before it stopped early: those due at or before ``t``.

    Frame f is saved with t set to ``f · save_every`` exactly, in the state's dtype (see
    :func:`run_frames`), so the same product on the host counts them without rounding.
    """
    t = np.asarray(carry.state.t)
    times = np.arange(frame0, frame0 + n_valid).astype(t.dtype) * t.dtype.type(config.save_every)
    return int(np.sum(times <= t))


def rebuild_on_host(carry: Carry) -> Carry | None:
    """Answer the loop's request for a triangulation rebuild (``SimConfig.rebuild="host"``).

    The flag: with the host rebuild, a step whose flips cannot certify the kinetic
    triangulation (an inverted triangle, a reflex hull vertex, ``max_flips`` reached; and
    the first step of a run, whose triangulation is a placeholder) is not taken. The
    loop ends its call with the state, key included, unchanged and the
    ``NEEDS_REBUILD`` bit in ``carry.tri.status``. The driver (:func:`simulate`'s chunk
    loop) then builds the Delaunay triangulation at the carried positions with Qhull,
    flagged ``FRESH`` so that the next step uses it without repair, and calls the loop
    again from the next unsaved frame: the step is taken exactly as the in-loop rebuild
    takes it. Where Qhull fails the geometry bit is set instead, as in the loop.

    Returns:
        The carry to continue with, or None if no rebuild was requested.
    """
    tri = carry.tri
    if tri is None or not int(tri.status) & NEEDS_REBUILD:
        return None
    new = host_triangulation(carry.state.particles.r, tri)
    carry = carry._replace(tri=jax.tree_util.tree_map(jnp.asarray, new))
    if int(build_code(new.status)) == BUILD_FAILED:
        st = carry.status
        err = jnp.asarray(int(st.error) | ERR_GEOMETRY, jnp.int32)
        carry = carry._replace(status=Status(err, carry.state.t, st.residual))
    return carry


def carry_treedef(state: State, params: Params, config: SimConfig):
    """Tree structure of the loop :class:`Carry` for ``state`` (to restore saved leaves)."""
    init, _ = _jitted(config, 1, False)
    return jax.tree_util.tree_structure(jax.eval_shape(init, state, _as_dtype(params, state)))


def _as_dtype(params: Params, state: State) -> Params:
    dtype = state.particles.r.dtype
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)


def _normalise_schedule(params: Params, schedule, save_every: float, t_end: float):
    """[(t_from, Params), ...] → sorted list of (first frame index, Params), validated."""
    segs = [(0, params)]
    for t_from, p in sorted(schedule or (), key=lambda tp: tp[0]):
        validate_params(p)
        f = t_from / save_every
        if abs(f - round(f)) > 1e-9 or t_from < 0:
            raise ValueError(
                f"schedule time {t_from} must be >= 0 and a multiple of save_every="
                f"{save_every} (parameters change only at frame times)"
            )
        if t_from <= t_end:
            segs.append((int(round(f)), p))
    return segs


def simulate(
    params: Params = Params(),
    state: State | None = None,
    *,
    seed: int = 0,
    n: int = 400,
    t_end_h: float | None = None,
    config: SimConfig = SimConfig(),
    chunk_frames: int = 16,
    on_chunk: Callable[[Frames, Carry], None] | None = None,
    throw: bool = True,
    schedule_h=None,
    resume: tuple[Carry, int] | None = None,
    t_end: float | None = None,
    check: bool | None = None,
    schedule=None,
) -> Trajectory:
    """Run the event-driven model from ``state`` (default: the paper's initial state).

    Args:
        params: physical parameters.
        state: initial state; default ``init_state(seed, n, config.box, params)``.
        seed: seed of the default initial state and its PRNG key.
        n: number of particles of the default initial state.
        t_end_h: end time in **hours** (default 16 h, the paper's default run), the unit
            of the CLI, the scene files and the run files' metadata.
        config: static settings (mechanisms, solver, Δt cap, leap τ, frame interval, ...).
        chunk_frames: frames per jitted chunk; the host regains control (progress,
            incremental output) after each chunk. Results do not depend on it.
        on_chunk: callback ``(frames_of_chunk, carry)`` after each chunk, e.g. to write
            output incrementally or update a progress bar.
        throw: raise :class:`SimulationError` if a flag stopped the run (the
            :class:`jaxnodule.RESULTS` bits of ``final.status.error``); ``False`` returns
            the frames up to the stop for the caller to inspect.
        schedule_h: optional piecewise-constant parameter schedule ``[(t_from_h,
            Params), ...]``: from ``t_from_h`` hours on (a multiple of the frame interval)
            the given parameters apply (e.g. F* lowered by an inhibitor). Parameters are
            array leaves, so a change does not recompile.
        resume: ``(carry, frames_done)`` from a saved run (see ``jaxnodule run
            --resume``): continue from frame ``frames_done``; the result equals an
            uninterrupted run bit for bit.
        t_end: deprecated: the end time in model units of 1/B = 10 min (``t_end=96.0``
            is 16 h). It differed from the CLI's hours; use ``t_end_h``.
        check: deprecated name of ``throw``.
        schedule: deprecated: ``schedule_h`` with times in model units of 1/B.

    Frame times ``frames.t`` and ``SimConfig``'s ``save_every``, ``dt_cap`` and
    ``leap_tau`` are in the model's own unit 1/B = 10 min (:data:`PER_HOUR` = 6 per
    hour), as in the paper's equations.

    Returns:
        :class:`Trajectory` with frames at 0, save_every, …, ≤ t_end (host NumPy arrays;
        with ``resume``, only the frames from ``frames_done`` on).
    """
    validate_params(params)
    _validate_config(config, params)
    t_end = _end_time("simulate", t_end_h, t_end)
    throw = renamed("simulate", "check", check, "throw", throw if check is None else None)
    schedule = renamed(
        "simulate",
        "schedule",
        schedule,
        "schedule_h",
        None if schedule_h is None else [(t * PER_HOUR, p) for t, p in schedule_h],
    )
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames={chunk_frames} must be >= 1")
    if state is None:
        state = init_state(seed, n, config.box, params)
    segs = _normalise_schedule(params, schedule, config.save_every, t_end)
    for _, p in segs:
        _validate_config(config, p)
    total = n_frames_for(t_end, config.save_every)
    init, run = _jitted(config, chunk_frames, False)
    if resume is None:
        carry = init(state, _as_dtype(params, state))
        done = 0
    else:
        carry, done = resume
    chunks = []
    last_request = -1  # the step count at the last rebuild request (a guard)
    while done < total and not int(carry.status.error):
        # the segment in force for the steps that lead to frame `done`: a change at
        # frame f applies to the steps after frame f was saved
        seg = max(i for i, (f, _) in enumerate(segs) if f < done or i == 0)
        nxt = [f for f, _ in segs[1:] if f >= done]
        last = min([total - 1] + nxt)  # a chunk never crosses a change
        n_valid = min(chunk_frames, last - done + 1)
        p = _as_dtype(segs[seg][1], state)
        carry, frames = run(carry, p, jnp.asarray(done, jnp.int32), n_valid)
        got = n_valid
        rebuilt = rebuild_on_host(carry)
        if rebuilt is not None:  # the call stopped early, asking for a rebuild
            got = _frames_done(carry, config, done, n_valid)
            steps = int(carry.counters.solves)
            if steps == last_request:  # a FRESH build is always used: a bug, not a state
                raise SimulationError(
                    "the kinetic triangulation asked for a rebuild twice at "
                    f"t = {float(carry.state.t):.6g} with no step between; rerun with "
                    "SimConfig(rebuild='callback') and report this"
                )
            carry, last_request = rebuilt, steps
        if got:
            frames = jax.tree_util.tree_map(lambda a, nv=got: np.asarray(a)[:nv], frames)
            chunks.append(frames)
            done += got
            if on_chunk is not None:
                on_chunk(frames, carry)
    if throw:
        check_status(carry)
    n_unc = int(carry.counters.geometry_uncertain)
    if n_unc:
        warnings.warn(
            f"{n_unc} of {int(carry.counters.solves)} steps had Voronoi-neighbour pairs that "
            "even the exact fallback could not settle (an insertion candidate may be "
            "missing in those steps); raise SimConfig.per_sector or lower SimConfig.skin",
            GeometryWarning,
            stacklevel=2,
        )
    if chunks:
        frames = jax.tree_util.tree_map(lambda *a: np.concatenate(a, axis=0), *chunks)
    else:
        frames = jax.tree_util.tree_map(np.asarray, empty_frames(0, carry))
    return Trajectory(frames=frames, final=carry)


def simulate_ensemble(
    params: Params,
    states: State,
    *,
    t_end_h: float | None = None,
    config: SimConfig = SimConfig(),
    throw: bool = True,
    devices=None,
    t_end: float | None = None,
    check: bool | None = None,
) -> Trajectory:
    """Run a batch of independent simulations in one ``vmap``-ed call.

    Args:
        params: :class:`Params` whose leaves have a leading batch axis B (use
            :func:`stack` to build it from a list, or broadcast scalars).
        states: :class:`State` with a leading batch axis B (e.g. :func:`init_ensemble`).
        t_end_h: end time in hours (default 16 h).
        config: static settings, shared by the batch.
        throw: raise if any member stopped on a flag.
        devices: ``None`` (default) runs on the default device. A sequence of devices,
            or ``"all"`` for ``jax.devices()``, splits the batch over them with
            ``jax.shard_map``: each device runs its share as its own batched loop.
            B need not divide evenly; the last share is padded with copies of member 0,
            which are dropped from the result. Members are independent, so the result
            equals the single-device run.

    Returns:
        :class:`Trajectory` with frames of shape (B, F, ...).

    ``t_end`` (model units of 1/B) and ``check`` are the deprecated names of ``t_end_h``
    and ``throw``, as in :func:`simulate`.
    """
    b = states.particles.r.shape[0]
    dtype = states.particles.r.dtype
    t_end = _end_time("simulate_ensemble", t_end_h, t_end)
    throw = renamed("simulate_ensemble", "check", check, "throw", throw if check is None else None)
    try:
        params = jax.tree_util.tree_map(
            lambda v: jnp.broadcast_to(jnp.asarray(v, dtype), (b,)), params
        )
    except ValueError as e:
        raise ValueError(
            f"params must be scalars or have a leading batch axis of length {b} (the number "
            f"of states); build them with jaxnodule.stack([...]): {e}"
        ) from None
    for k in range(b):
        row = jax.tree_util.tree_map(lambda v, k=k: v[k], params)
        try:
            validate_params(row)
            _validate_config(config, row)
        except ValueError as e:
            raise ValueError(f"ensemble member {k}: {e}") from None
    total = n_frames_for(t_end, config.save_every)
    mesh = _ensemble_mesh(devices)
    if mesh is not None:
        n_dev = mesh.devices.size
        pad = -b % n_dev
        if pad:
            states, params = jax.tree_util.tree_map(
                lambda a: jnp.concatenate([a, jnp.repeat(a[:1], pad, axis=0)]), (states, params)
            )
        sharding = NamedSharding(mesh, P(_BATCH_AXIS))
        states, params = jax.device_put((states, params), sharding)
    init, run = _jitted(config, total, True, mesh)
    carry = init(states, params)
    carry, frames = run(carry, params, jnp.asarray(0, jnp.int32), jnp.asarray(total, jnp.int32))
    if mesh is not None:
        carry, frames = jax.tree_util.tree_map(lambda a: a[:b], (carry, frames))
    if throw:
        for k in range(b):
            try:
                check_status(jax.tree_util.tree_map(lambda a, k=k: a[k], carry))
            except SimulationError as e:
                raise SimulationError(f"ensemble member {k}: {e}") from None
    n_unc = np.asarray(carry.counters.geometry_uncertain)
    if n_unc.any():
        warnings.warn(
            f"ensemble members {np.flatnonzero(n_unc).tolist()} had "
            f"{n_unc[n_unc > 0].tolist()} steps with Voronoi-neighbour pairs that even the "
            "exact fallback could not settle (an insertion candidate may be missing in "
            "those steps); raise SimConfig.per_sector or lower SimConfig.skin",
            GeometryWarning,
            stacklevel=2,
        )
    return Trajectory(jax.tree_util.tree_map(np.asarray, frames), carry)


def _ensemble_mesh(devices) -> Mesh | None:
    if devices is None:
        return None
    if isinstance(devices, str):
        if devices != "all":
            raise ValueError(f'devices={devices!r}: use None, "all" or a list of jax devices')
        devices = jax.devices()
    devices = list(devices)
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise ValueError(
            f"devices={devices!r} must be a non-empty list of jax devices (jax.devices())"
        )
    return Mesh(np.asarray(devices), (_BATCH_AXIS,))


def init_ensemble(seeds, n: int = 400, box: float = 20.0, params: Params = Params()) -> State:
    """Stack initial states for several seeds along a leading batch axis."""
    states = [init_state(int(s), n, box, params) for s in seeds]
    m = max(s.links.i.shape[0] for s in states)
    if any(s.links.i.shape[0] != m for s in states):
        raise ValueError("states have different link capacities; pass capacity= explicitly")
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)


def stack(params_list: list[Params]) -> Params:
    """Stack parameter sets along a leading batch axis for :func:`simulate_ensemble`."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *params_list)


def _end_time(where: str, t_end_h, t_end) -> float:
    """End time in model units from ``t_end_h`` (hours) or the deprecated ``t_end``."""
    hours = renamed(where, "t_end", t_end, "t_end_h", t_end_h, lambda t: t / PER_HOUR)
    hours = 16.0 if hours is None else hours
    if not (np.isfinite(hours) and hours >= 0):
        raise ValueError(f"{where}: t_end_h={hours} must be a finite number of hours >= 0")
    # t_end passed through unconverted (not t_end / 6 * 6), so old calls keep their exact
    # frame count
    return float(t_end) if t_end is not None else float(hours) * PER_HOUR


def _validate_config(config: SimConfig, params: Params) -> None:
    if config.save_every <= 0:
        raise ValueError(f"save_every={config.save_every} must be > 0 (units of 1/B)")
    if config.dt_cap is not None and not config.dt_cap > 0:
        raise ValueError(f"dt_cap={config.dt_cap} must be > 0 or None (no cap)")
    if config.grid_cell < float(np.max(params.d_max)):
        raise ValueError(
            f"SimConfig.grid_cell={config.grid_cell} must be >= d_max={params.d_max}; "
            f"use grid_cell={1.5 * float(np.max(params.d_max))}"
        )
    if config.box <= 0:
        raise ValueError(f"box (L)={config.box} must be > 0")
