"""The schedule of a validated scene: which parameters hold when.

A ``[[schedule.step]]`` overrides parameters on ``start_h <= t < end_h`` (hours); outside
every step the base ``scene.params`` hold. These functions split a run into
constant-parameter segments; the runner simulates one segment after another.
"""

from __future__ import annotations

from itertools import pairwise

from .._core import PER_HOUR, Params
from ._particle import Scene

__all__ = ["params_at", "schedule_breakpoints", "schedule_segments", "t_end_units"]


def params_at(scene: Scene, t_h: float) -> Params:
    """The parameters in force at time ``t_h`` (hours) after applying the schedule.

    A step overrides its parameters on ``start_h <= t < end_h``; outside every step the base
    ``scene.params`` hold. A scan is not applied: call this on the scenes of
    :func:`expand_scan`.
    """
    for step in scene.schedule:
        if step.t_start_h <= t_h < step.t_end_h:
            return scene.params._replace(**dict(step.overrides))
    return scene.params


def schedule_breakpoints(scene: Scene) -> list[float]:
    """Sorted times (h) in (0, t_end_h) at which the parameters in force change.

    Steps that end where an identical one starts give no breakpoint. Together with 0 and
    ``t_end_h`` they split the run into constant-parameter segments
    (:func:`schedule_segments`). Every breakpoint is a multiple of the frame interval.
    """
    t_end = scene.output.t_end_h
    times = sorted({t for s in scene.schedule for t in (s.t_start_h, s.t_end_h)})
    out = []
    for t in times:
        if 0.0 < t < t_end and params_at(scene, t) != _params_before(scene, t):
            out.append(t)
    return out


def _params_before(scene: Scene, t_h: float) -> Params:
    for step in scene.schedule:
        if step.t_start_h < t_h <= step.t_end_h:
            return scene.params._replace(**dict(step.overrides))
    return scene.params


def schedule_segments(scene: Scene) -> list[tuple[float, float, Params]]:
    """``(t0_h, t1_h, params)`` segments covering [0, t_end_h] with constant parameters."""
    edges = [0.0, *schedule_breakpoints(scene), scene.output.t_end_h]
    return [(a, b, params_at(scene, a)) for a, b in pairwise(edges)]


def t_end_units(scene: Scene) -> float:
    """The run's end time in model time units (1/B = 10 min)."""
    return scene.output.t_end_h * PER_HOUR
