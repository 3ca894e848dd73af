"""Physical parameters of the particle model, in one documented place.

Units (paper, section "Simulation Parameters"):

* length: the cell size ``d0`` = 10 µm, so the default layer has 1 cell per d0²;
* time: ``1/B`` = 10 min, the time two adjacent cells need to form a link;
* force: the Bell threshold ``F0`` of eq. (link_removal).

Every field is a pytree leaf (a Python float or a JAX array), so parameter sweeps, ``vmap``
and gradients never recompile. Sizes (N, L, capacities) and mechanism switches are static
and live elsewhere (:class:`jaxnodule.Mechanisms`, :func:`jaxnodule.init_state`).

Table I of the paper is missing; the values chosen where the text is silent, and why, are
documented on each field and in ``docs/parameters.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Unit length d0 in micrometres.
D0_UM = 10.0
#: Time unit 1/B in minutes.
TIME_UNIT_MIN = 10.0
#: Time units per hour.
PER_HOUR = 60.0 / TIME_UNIT_MIN


class Params(NamedTuple):
    """Physical parameters (paper symbols), in units of d0, F0 and 1/B.

    Attributes:
        A: Bell-rule removal prefactor (eq. link_removal), per time unit. ``1/A`` = 1 day
            = 144 time units is the lifetime of an unloaded link (the printed "1/B ≈ 1 day"
            is a typo for 1/A). A link under force F0 then lasts 1/(A e) ≈ 9 h ("~10 h").
        B: insertion prefactor (eq. link_insert), per time unit; 1 by the choice of unit.
        C: rest-length feedback rate (eq. link_adjust), per time unit; 1/C = 1 h = 6 units.
        D: rest-length noise intensity (eq. noise), d0² per time unit. The paper's
            D ≈ 1 µm²/h is (0.1 d0)² per 6 units = 1/600.
        k: link (Hooke) stiffness, F0/d0 (eq. Hook). Chosen so that a link under F0
            stretches by 10 % of d0: k = 10.
        g: bending rigidity, F0·d0 per radian (eq. Mbend). Chosen as k d0²/10 = 1: a lateral
            offset δ of a d0-long link then costs a shear force 2gδ/d0² = 2δ, one fifth of
            the axial stiffness, so cell layers are softer in shear than in tension.
        k0: substrate spring, F0/d0. Chosen as 5: a cell under a net force F0 sits 0.2 d0
            from its anchor, so deformations stay well within one cell size.
        g0: angular substrate spring, F0·d0 per radian; chosen equal to g.
        F0: Bell threshold force; 1 by the choice of unit.
        F_star: target tension F* of the rest-length feedback, F0. Default F*/F0 = 2.
        alpha: anchor drift coefficient α (eq. alpha), dimensionless per time unit:
            dr0/dt = α d0/F0 · k0 (r − r0).
        beta: angular anchor drift coefficient β, dimensionless per time unit:
            dφ0/dt = β/(d0 F0) · g0 (φ − φ0). Chosen equal to α, so positions and angles
            of anchors relax at the same relative rate.
        d_min: minimum distance of two particles in the initial condition, d0.
        d_max: longest link that can be inserted (eq. link_insert), d0.
        fixed_band: width of the fixed boundary band, d0. Particles closer than this to the
            square's perimeter are fixed in position and angle; 1 d0 is one cell row.
        k_rep: stiffness of the soft core (volume exclusion), F0/d0. Not in the printed
            rules; see ``d_core``. 50 = 5 k: a core overlap of 0.05 d0 already resists a
            full link tension of F* = 2.5 F0, so clusters compress but never collapse.
        d_core: soft-core diameter, d0: any two particles, linked or not, closer than this
            repel with energy k_rep (d_core − d)²/2. The printed rules let compressed links
            shrink without bound (F_t = 0 < F*), so cells would collapse onto each other;
            Fig. model b of the paper implies such a repulsion.
        ell_min: floor on rest lengths, d0. Rest lengths never drop below it.
    """

    A: float = 1.0 / 144.0
    B: float = 1.0
    C: float = 1.0 / 6.0
    D: float = 1.0 / 600.0
    k: float = 10.0
    g: float = 1.0
    k0: float = 5.0
    g0: float = 1.0
    F0: float = 1.0
    F_star: float = 2.0
    alpha: float = 0.1
    beta: float = 0.1
    d_min: float = 0.8
    d_max: float = 2.0
    fixed_band: float = 1.0
    k_rep: float = 50.0
    d_core: float = 0.5
    ell_min: float = 0.1


# name -> (lower bound, lower inclusive?, description for the error message)
PARAM_RANGES: dict[str, tuple[float, bool, str]] = {
    "A": (0.0, False, "removal rate per time unit (1/A = unloaded link lifetime)"),
    "B": (0.0, False, "insertion rate per time unit"),
    "C": (0.0, True, "rest-length feedback rate per time unit"),
    "D": (0.0, True, "rest-length noise, d0^2 per time unit"),
    "k": (0.0, False, "link stiffness, F0/d0"),
    "g": (0.0, True, "bending rigidity, F0*d0"),
    "k0": (0.0, True, "substrate stiffness, F0/d0"),
    "g0": (0.0, True, "angular substrate stiffness, F0*d0"),
    "F0": (0.0, False, "Bell threshold force"),
    "F_star": (0.0, False, "target tension, F0"),
    "alpha": (0.0, True, "anchor drift coefficient"),
    "beta": (0.0, True, "angular anchor drift coefficient"),
    "d_min": (0.0, True, "minimum initial spacing, d0"),
    "d_max": (0.0, False, "maximum link length, d0"),
    "fixed_band": (0.0, True, "fixed boundary band width, d0"),
    "k_rep": (0.0, True, "soft-core stiffness, F0/d0"),
    "d_core": (0.0, True, "soft-core diameter, d0"),
    "ell_min": (0.0, True, "rest-length floor, d0"),
}


def validate_params(params: Params) -> Params:
    """Check every parameter on the host and raise a clear error for bad values.

    Args:
        params: the parameters; leaves must be concrete (not traced).

    Returns:
        The same parameters, for chaining.

    Raises:
        ValueError: naming the parameter, its value and the accepted range.
        TypeError: if ``params`` is not a :class:`Params`.
    """
    if not isinstance(params, Params):
        raise TypeError(f"expected jaxnodule.Params, got {type(params).__name__}")
    for name, (lo, inclusive, what) in PARAM_RANGES.items():
        value = np.asarray(getattr(params, name), dtype=float)
        shown = value.item() if value.ndim == 0 else value.tolist()
        if not np.all(np.isfinite(value)):
            raise ValueError(f"parameter {name}={shown} ({what}) must be finite")
        bad = value < lo if inclusive else value <= lo
        if np.any(bad):
            rel = ">=" if inclusive else ">"
            raise ValueError(f"parameter {name}={shown} ({what}) must be {rel} {lo}")
    if np.any(np.asarray(params.d_min) >= np.asarray(params.d_max)):
        raise ValueError(
            f"parameter d_min={params.d_min!r} must be smaller than d_max={params.d_max!r}"
        )
    if np.any(np.asarray(params.ell_min) >= np.asarray(params.d_min)):
        raise ValueError(
            f"parameter ell_min={params.ell_min!r} must be smaller than d_min="
            f"{params.d_min!r} so that initial links are above the rest-length floor"
        )
    return params


def replace_params(params: Params, **overrides: float) -> Params:
    """Return ``params`` with some fields replaced, with a clear error on unknown names."""
    unknown = sorted(set(overrides) - set(Params._fields))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown}; valid names are: {', '.join(Params._fields)}"
        )
    return params._replace(**overrides)
