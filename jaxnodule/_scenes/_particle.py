"""The particle scene types: :class:`Scene` and its parts, their defaults and constants.

A scene fixes everything a run needs: the size (N, L), the mechanism switches, the physical
parameters, the numerics, a schedule of piecewise-constant parameter changes (e.g. a drug
that lowers F* between day 3 and day 7), the output and the seeds. These NamedTuples hold
a validated scene; :mod:`._validate` builds them from a file's tables.

Units follow :class:`jaxnodule.Params`: length d0 = 10 µm, force F0, model time 1/B = 10 min.
Times a user compares with experiments are in wall-clock units: the schedule and the output
use hours (``*_h``) and minutes (``frame_interval_min``); numerics that mirror
:class:`jaxnodule.SimConfig` (``dt_cap``, ``leap_tau``) use model time units (1/B).
"""

from __future__ import annotations

from typing import NamedTuple

from .._core import FIRE, LBFGS, Mechanisms, NewtonCG, Params, SimConfig

__all__ = [
    "DEFAULT_TOL",
    "FLOAT32_MIN_TOL",
    "INIT_ONLY",
    "SIM_DEFAULTS",
    "SOLVERS",
    "SUMMARIES",
    "KymographLine",
    "Numerics",
    "Output",
    "Scan",
    "Scene",
    "ScheduleStep",
]

#: Summary observables a scene may request in ``[output] summaries``.
SUMMARIES = (
    "S",  # coarse-grained density standard deviation per frame
    "n_links",  # number of active links per frame
    "events",  # cumulative removals / insertions / refreshes per frame
    "residual",  # equilibrium residual per frame
    "clusters",  # connected components of the link graph (count, size distribution)
    "tension_histogram",  # histogram of link tensions F∥ per frame, F0
)

#: Solver names of ``[numerics] solver`` and their minimisers.
SOLVERS = {"newton": NewtonCG, "lbfgs": LBFGS, "fire": FIRE}

#: Parameters that only shape the initial condition; a schedule cannot change them.
INIT_ONLY = ("d_min", "fixed_band")

#: Default equilibrium tolerance (max |force|, |torque|; F0, F0·d0) per dtype. In float32
#: positions up to L = 20 d0 are quantised at ~2e-6 d0, which with k_rep = 50 F0/d0 and
#: several contacts gives a force floor of ~1e-4 F0: measured, NewtonCG at tol 1e-4 failed
#: to converge in some 16 h runs (benchmarks/speed_accuracy.py), so float32 uses 1e-3.
DEFAULT_TOL = {"float64": 1e-8, "float32": 1e-3}
#: Smallest tolerance accepted in float32 (see ``DEFAULT_TOL``).
FLOAT32_MIN_TOL = 1e-4
#: The SimConfig defaults that scenes inherit (cell_capacity, per_sector, skin, s_bin, ...).
SIM_DEFAULTS = SimConfig()


class Numerics(NamedTuple):
    """Numerical settings of a run.

    Attributes:
        dtype: ``"float64"`` or ``"float32"``.
        solver: equilibrium minimiser: ``"newton"`` (NewtonCG), ``"lbfgs"`` or ``"fire"``.
        tol: equilibrium tolerance on max |force|, |torque| (F0, F0·d0).
        max_iter: iteration cap of the solver.
        dt_cap: cap on each waiting time Δt, model time units (1/B = 10 min); ``None`` =
            no cap (the paper's scheme). Written ``dt_cap = "none"`` or left out in files.
        leap_tau: leap size for approximate event leaping, model time units; 0 = exact
            event-by-event simulation. Kept on the scene only (not on ``SimConfig``).
        cell_capacity: particles per grid cell of the neighbour search.
        per_sector: witnesses per angular sector of the neighbour search.
        skin: witness-list rebuild distance, d0.
        preconditioner: CG preconditioner of ``solver = "newton"``: ``"jacobi"`` (the
            diagonal estimate, default) or ``"lu"`` (a sparse LU of the Hessian reused
            over many events: 3.6x fewer evaluations per solve, but not faster per step)
            or ``"blocks"`` (inverse Hessian blocks inside XLA: 1.1-1.2x per exact-mode
            step, single runs only); measured in docs/speed_accuracy.md.
        leap_substeps: leap mode: rest-length adaptation, noise and anchor drift of a
            window in this many sub-steps, each with its own equilibrium solve, and the
            window's events at its midpoint (``SimConfig.leap_substeps``). 1 (default) is
            one solve per window. The default scene uses τ = 0.2 with 2, the fastest
            setting measured within one seed s.d. of exact mode on it
            (docs/speed_accuracy.md).
    """

    dtype: str = "float64"
    solver: str = "newton"
    tol: float = DEFAULT_TOL["float64"]
    max_iter: int = NewtonCG().max_iter
    dt_cap: float | None = None
    leap_tau: float = 0.0
    cell_capacity: int = SIM_DEFAULTS.cell_capacity
    per_sector: int = SIM_DEFAULTS.per_sector
    skin: float = SIM_DEFAULTS.skin
    preconditioner: str = "jacobi"
    leap_substeps: int = 1


class KymographLine(NamedTuple):
    """A line along which particle density is recorded for a kymograph (all in d0).

    Attributes:
        origin: (x, y) start point, d0, inside the box.
        direction: (dx, dy) direction (any non-zero length; normalised when used).
        length: line length, d0; the end point must lie inside the box.
        band_width: full width of the band across the line whose particles count, d0.
        bin_width: bin width along the line, d0.

    The fields are the keyword arguments of :func:`jaxnodule.line_density`
    and ``particle_kymograph``: ``particle_kymograph(frames, **line._asdict())``.
    """

    origin: tuple[float, float]
    direction: tuple[float, float]
    length: float
    band_width: float = 1.0
    bin_width: float = 1.0


class Output(NamedTuple):
    """What a run saves.

    Attributes:
        frame_interval_min: time between saved frames, minutes (10 = one time unit).
        t_end_h: end time, hours.
        snapshots_h: times (h) of figure snapshots; each must be a saved frame time.
        kymograph_lines: lines for kymographs (see :class:`KymographLine`).
        summaries: observables to summarise, names from :data:`SUMMARIES`.
        s_bin: bin size of the density S, d0.
    """

    frame_interval_min: float = 10.0
    t_end_h: float = 16.0
    snapshots_h: tuple[float, ...] = ()
    kymograph_lines: tuple[KymographLine, ...] = ()
    summaries: tuple[str, ...] = ("S", "n_links")
    s_bin: float = SIM_DEFAULTS.s_bin


class ScheduleStep(NamedTuple):
    """Parameters overridden on ``t_start_h <= t < t_end_h`` (hours), restored after.

    Attributes:
        t_start_h: start of the step, h.
        t_end_h: end of the step, h (may lie past the run's end).
        overrides: ``(name, value)`` pairs of :class:`jaxnodule.Params` fields, in field
            order.
    """

    t_start_h: float
    t_end_h: float
    overrides: tuple[tuple[str, float], ...]


class Scan(NamedTuple):
    """A one-dimensional scan: the i-th run uses the i-th value of every listed parameter.

    Attributes:
        values: ``(name, values)`` pairs; all value tuples have the same length (zipped,
            not a product).
        tied: parameters that take the value of the (single) scanned parameter, e.g.
            ``("beta",)`` so that β follows α.
    """

    values: tuple[tuple[str, tuple[float, ...]], ...]
    tied: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of runs (per seed) of the scan."""
        return len(self.values[0][1])


class Scene(NamedTuple):
    """An immutable, validated description of a run.

    Attributes:
        name: short identifier (letters, digits, ``_.-``).
        description: free text.
        n: number of particles N.
        box: side length L of the square, d0.
        mechanisms: switches (:class:`jaxnodule.Mechanisms`).
        params: base physical parameters (:class:`jaxnodule.Params`, Python floats).
        numerics: :class:`Numerics`.
        schedule: :class:`ScheduleStep` s, sorted by start, not overlapping.
        output: :class:`Output`.
        seeds: seeds of the independent runs.
        scan: optional :class:`Scan`; :func:`expand_scan` turns it into plain scenes.
    """

    name: str = "scene"
    description: str = ""
    n: int = 400
    box: float = 20.0
    mechanisms: Mechanisms = Mechanisms()
    params: Params = Params()
    numerics: Numerics = Numerics()
    schedule: tuple[ScheduleStep, ...] = ()
    output: Output = Output()
    seeds: tuple[int, ...] = (0,)
    scan: Scan | None = None
