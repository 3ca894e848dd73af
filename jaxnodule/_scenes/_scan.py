"""The runs of a scene: a ``[scan]`` expanded into plain scenes, and their SimConfig.

A :class:`Scan` is one-dimensional: the i-th run uses the i-th value of every scanned
parameter (zipped, not a product), and tied parameters follow the single scanned one.
:func:`sim_config` gives the one :class:`jaxnodule.SimConfig` that serves every run of a
scene, scanned and scheduled values included.
"""

from __future__ import annotations

from .._core import TIME_UNIT_MIN, NewtonCG, Params, SimConfig
from ._particle import SIM_DEFAULTS, SOLVERS, Scan, Scene

__all__ = ["expand_scan", "scan_points", "sim_config"]


def scan_points(params: Params, scan: Scan | None) -> list[tuple[str, Params]]:
    """``(label, params)`` of every run of ``scan`` on the base ``params``.

    Without a scan this is ``[("", params)]``.
    """
    if scan is None:
        return [("", params)]
    points = []
    for i in range(scan.size):
        sub = {name: vals[i] for name, vals in scan.values}
        for t in scan.tied:
            sub[t] = scan.values[0][1][i]
        label = ",".join(f"{k}={v:g}" for k, v in sub.items())
        points.append((label, params._replace(**sub)))
    return points


def expand_scan(scene: Scene) -> list[tuple[str, Scene]]:
    """The runs of a scan as ``(label, scene)`` with the scanned values substituted.

    Labels are ``"F_star=4"`` (tied parameters included, e.g. ``"alpha=0.3,beta=0.3"``);
    the scenes have ``scan=None``. A scene without a scan gives ``[("", scene)]``.
    """
    return [
        (label, scene._replace(params=p, scan=None))
        for label, p in scan_points(scene.params, scene.scan)
    ]


def sim_config(scene: Scene) -> SimConfig:
    """The :class:`jaxnodule.SimConfig` of a scene.

    ``save_every`` = frame_interval_min / 10 time units; the solver is built from
    ``numerics`` (tol, max_iter, and NewtonCG's preconditioner); ``grid_cell`` is the
    default 3 d0, raised to 1.5 d_max if any scanned or scheduled d_max needs it.
    ``numerics.leap_tau`` is not passed.
    """
    num = scene.numerics
    d_max = max(
        p._replace(**dict(s.overrides)).d_max if s is not None else p.d_max
        for _, p in scan_points(scene.params, scene.scan)
        for s in (None, *scene.schedule)
    )
    return SimConfig(
        box=scene.box,
        mechanisms=scene.mechanisms,
        solver=SOLVERS[num.solver](tol=num.tol, max_iter=num.max_iter)
        if num.solver != "newton"
        else NewtonCG(tol=num.tol, max_iter=num.max_iter, preconditioner=num.preconditioner),
        dt_cap=num.dt_cap,
        save_every=scene.output.frame_interval_min / TIME_UNIT_MIN,
        cell_capacity=num.cell_capacity,
        per_sector=num.per_sector,
        s_bin=scene.output.s_bin,
        grid_cell=max(SIM_DEFAULTS.grid_cell, 1.5 * float(d_max)),
        skin=num.skin,
        leap_substeps=num.leap_substeps,
    )
