"""One result enumeration for the continuum solver (the counterpart of ``jaxnodule.RESULTS``).

A solve ends in exactly one of these outcomes, so this is an ``IntEnum`` (jaxnodule's
particle loop can raise several flags at once and uses an ``IntFlag``). Each member's
:attr:`~RESULTS.message` names the cause and the fix; :meth:`RESULTS.error_if` is the
single place where a code turns into an exception under ``throw=True``.
"""

from __future__ import annotations

import enum


class RESULTS(enum.IntEnum):
    """Outcome of :func:`continuum.solve` (``ConcentrationReport.code``)."""

    successful = 0
    density_cap = 1
    nonfinite = 2
    dt_min = 3
    max_steps = 4
    solver_failure = 5

    @property
    def message(self) -> str:
        """What happened, and what to change."""
        return _MESSAGES[self]

    @classmethod
    def error_if(cls, code, *, throw: bool = True, where: str = "continuum.solve") -> RESULTS:
        """Return ``RESULTS(code)``; with ``throw=True`` raise ``RuntimeError`` if unsuccessful.

        Args:
            code: a concrete integer code (host side; not traceable).
            throw: raise on anything but :attr:`successful`.
            where: the caller, named in the message.
        """
        result = cls(int(code))
        if throw and result is not cls.successful:
            raise RuntimeError(f"{where}: {result.message}")
        return result


_MESSAGES = {
    RESULTS.successful: "completed: reached t_end",
    # the first three are how an unstable layer ends (aggregation), not solver trouble:
    # ConcentrationReport.concentrated is True for them
    RESULTS.density_cap: "density cap reached (aggregation/concentration); to follow the "
    "aggregate further raise rho_cap",
    RESULTS.nonfinite: "non-finite state (numerical blow-up); lower rtol/atol or use "
    "solver='kvaerno5'",
    RESULTS.dt_min: "step-size collapse (dt < dtmin); the density is concentrating faster "
    "than the grid resolves: refine the grid or lower dtmin",
    RESULTS.max_steps: "max_steps reached; raise max_steps, or use solver='kvaerno5' for "
    "stiff parameters",
    RESULTS.solver_failure: "solver failure; try solver='kvaerno5' and float64",
}
