"""Every exception and warning jaxnodule raises, in one module (exported from :mod:`jaxnodule`).

Each class keeps the built-in base it had before this module existed (``ValueError`` for bad
input, ``RuntimeError`` for a run that stopped), so ``except ValueError`` in user code still
works, and all share :class:`JaxnoduleError`, so ``except jn.JaxnoduleError`` catches any of
them. Messages name the cause and the fix; the status codes behind the run-time ones are
:class:`jaxnodule.RESULTS`.
"""

from __future__ import annotations

import enum


class JaxnoduleError(Exception):
    """Base of every jaxnodule error; the message names the cause and the fix."""


class PackingError(JaxnoduleError, ValueError):
    """The requested N, L and d_min cannot be packed at random."""


class SceneError(JaxnoduleError, ValueError):
    """A scene file is invalid; the message names the table, key, bad value and the fix."""


class FitError(JaxnoduleError, ValueError):
    """Bad fitting input (data file, overrides, options); the message names the cause and fix."""


class KymographError(JaxnoduleError, ValueError):
    """Bad kymograph input (file, image, parameters); the message names the cause and fix."""


class SimulationError(JaxnoduleError, RuntimeError):
    """A run stopped because a flag was raised; the message names the cause and the fix."""


class GeometryError(JaxnoduleError, RuntimeError):
    """A geometry kernel's flags were raised (capacity, grid, witnesses); names the fix."""


class ExecutorError(JaxnoduleError, RuntimeError):
    """A scan's executor could not start or run (engine missing, scheduler unreachable)."""


class GeometryWarning(UserWarning):
    """Some steps used an uncertified Voronoi-neighbour row (see Counters)."""


class RESULTS(enum.IntFlag):
    """Status bits of the particle model: the one result scheme of jaxnodule.

    The event loop can raise several at once (``Status.error`` is their bitwise or), and
    the geometry kernels report theirs through boolean fields that
    :func:`geometry_result` folds into the same bits. Every bit's :attr:`message` names
    the cause and the fix. :meth:`error_if` is the one place where a code becomes an
    exception, under the ``throw=`` flag that every host-side check takes (as in diffrax
    and optimistix: ``throw=True`` raises, ``throw=False`` returns the code for the caller
    to inspect). The continuum solver's outcomes are :class:`continuum.RESULTS`.
    """

    successful = 0
    # the event loop (Status.error)
    link_capacity = 1
    geometry = 2
    equilibrium = 4
    nonfinite = 8
    # the geometry kernels (DelaunayPairs, DelaunayMask, NeighborList fields)
    pair_capacity = 16
    cell_overflow = 32
    out_of_grid = 64
    insufficient_witnesses = 128
    degenerate = 256
    fallback_capacity = 512

    @property
    def messages(self) -> list[str]:
        """One message per set bit, each naming the cause and the fix."""
        return [_MESSAGES[bit] for bit in _BITS if self & bit]

    @classmethod
    def error_if(
        cls,
        code,
        *,
        throw: bool = True,
        where: str,
        exception: type[Exception] | None = None,
    ) -> RESULTS:
        """Return ``RESULTS(code)``; under ``throw=True`` raise if any bit is set.

        Args:
            code: a concrete integer (or array of codes: any set bit in any member counts).
            throw: raise on a nonzero code; ``False`` returns it.
            where: what stopped, named at the start of the message.
            exception: the class to raise (default :class:`SimulationError` for loop bits,
                :class:`GeometryError` for geometry-kernel bits).
        """
        import numpy as np

        result = cls(int(np.bitwise_or.reduce(np.asarray(code, np.int64).reshape(-1), initial=0)))
        if throw and result:
            if exception is None:
                exception = SimulationError if result & _LOOP else GeometryError
            raise exception(f"{where}: " + "; ".join(result.messages))
        return result


_BITS = [b for b in RESULTS if b.value]
_LOOP = RESULTS.link_capacity | RESULTS.geometry | RESULTS.equilibrium | RESULTS.nonfinite
_MESSAGES = {
    RESULTS.link_capacity: "the link table is full: an insertion found no free slot; rerun "
    "with a larger link capacity (init_state(capacity=...))",
    RESULTS.geometry: "the neighbour search overflowed: a grid cell held more than "
    "SimConfig.cell_capacity particles, a particle left the grid (box + 0.5 d0), or the "
    "soft-core pair list held more than SimConfig.pair_capacity pairs per particle; rerun "
    "with a larger SimConfig(cell_capacity=..., pair_capacity=...) or box",
    RESULTS.equilibrium: "the mechanical equilibrium did not converge to the tolerance; "
    "raise SimConfig.solver max_iter or relax its tol",
    RESULTS.nonfinite: "a non-finite value (NaN/inf) appeared in positions, rest lengths or "
    "tensions",
    RESULTS.pair_capacity: "pair capacity exceeded: raise `capacity`",
    RESULTS.cell_overflow: "a grid cell exceeded CellGrid.capacity: raise `capacity` of the grid",
    RESULTS.out_of_grid: "particles outside the cell grid (or non-finite): enlarge the grid",
    RESULTS.insufficient_witnesses: "witness coverage insufficient (an empty circle reaches "
    "unseen space): raise `per_sector` and/or CellGrid.cell_size, or use the exact "
    "jaxnodule.delaunay_pairs",
    RESULTS.degenerate: "near co-circular (degenerate) pairs left undecided",
    RESULTS.fallback_capacity: "exact completion capacity exceeded (some pairs may be "
    "missing): raise `fallback_rows`, `global_rows` and/or `fallback_pairs`",
}


def geometry_result(result, *, degenerate: bool = False) -> RESULTS:
    """Fold a geometry kernel's boolean flags into :class:`RESULTS` bits (host side).

    Args:
        result: anything with some of the fields ``pair_overflow``, ``cell_overflow``,
            ``out_of_grid``, ``insufficient_witnesses``, ``fallback_overflow``,
            ``degenerate`` (concrete,
            unbatched or batched: a flag set in any member counts).
        degenerate: count ``degenerate`` as a problem (it is informational by default).
    """
    import numpy as np

    fields = {
        "pair_overflow": RESULTS.pair_capacity,
        "cell_overflow": RESULTS.cell_overflow,
        "out_of_grid": RESULTS.out_of_grid,
        "insufficient_witnesses": RESULTS.insufficient_witnesses,
        "fallback_overflow": RESULTS.fallback_capacity,
    }
    if degenerate:
        fields["degenerate"] = RESULTS.degenerate
    code = RESULTS.successful
    for name, bit in fields.items():
        if bool(np.any(getattr(result, name, False))):
            code |= bit
    return code
