"""Model rates of every condition of a rate data set through the particle model.

:func:`particle_rates` maps a :class:`jaxnodule.RateData` set's per-condition overrides
(``*_factor``, absolute values, ``t0_h``/``t1_h``, ``width_um``) onto the fitted θ, the
fixed :class:`~jaxnodule.Params` and the :class:`~._particle_grad.PatchSetup`, groups the
conditions that differ only in their rate window (one simulation per seed serves them
all) and returns the ensemble-mean rates, their Monte-Carlo errors and the gradient
estimates of :func:`~._particle_grad.rates_and_gradients`, optionally per seed.
"""

from __future__ import annotations

import numpy as np

from .._core import Params
from .._errors import FitError
from ._data import _FACTOR
from ._particle_grad import PatchSetup, rates_and_gradients

__all__ = ["particle_rates", "particle_condition"]


def particle_condition(theta: dict, fixed: Params, ov: dict, setup: PatchSetup):
    """Per-condition parameters, base and setup; and which fitted names it overrides.

    An empty ``width_um``, ``t0_h``, ``t1_h`` keeps ``setup``'s patch and window, whose
    defaults are the shared :data:`~._data.DEFAULT_AGGREGATE`."""
    th = dict(theta)
    base = fixed
    absolute = set()
    window = list(setup.window_h)
    for key, v in ov.items():
        if key.endswith(_FACTOR):
            name = key[: -len(_FACTOR)]
            if name in th:
                th[name] = th[name] * v
            else:
                base = base._replace(**{name: getattr(base, name) * v})
        elif key in th:
            th[key] = v
            absolute.add(key)
        elif key in Params._fields:
            base = base._replace(**{key: v})
        elif key == "t0_h":
            window[0] = v
        elif key == "t1_h":
            window[1] = v
        elif key == "width_um":
            setup = setup.with_patch(v / 10.0)
        else:  # pragma: no cover - the data readers validate keys
            raise FitError(f"override {key!r} does not enter the particle route")
    if not (0 <= window[0] < window[1] <= setup.hours):
        raise FitError(
            f"rate window t0_h={window[0]}, t1_h={window[1]} must satisfy 0 <= t0_h < t1_h <= "
            f"{setup.hours} h (PatchSetup.hours); lengthen the simulation or the window"
        )
    return th, base, setup._replace(window_h=tuple(window)), absolute


def particle_rates(
    theta: dict,
    data,
    *,
    fixed: Params = Params(),
    setup=PatchSetup(),
    seeds,
    executor=None,
    per_seed: bool = False,
):
    """Model rates and gradient estimates for every condition of ``data``.

    ``executor``: where the seeds run (see :func:`jaxnodule.rates_and_gradients`).

    Returns:
        (rates (M,), rate_se (M,), grads (M, P) with respect to log θ of the fitted names);
        with ``per_seed=True`` also the per-seed rates (M, S) and per-seed gradient terms
        (M, S, P) whose means over the S seeds are ``rates`` and ``grads`` (the seeds are
        common to every condition, so column s of each is one simulation seed).
    """
    names = tuple(theta)
    # conditions that differ only in their rate window share one simulation per seed
    groups: dict = {}
    for c, ov in enumerate(data.overrides):
        th, base, st, absolute = particle_condition(theta, fixed, dict(ov), setup)
        key = (
            tuple(float(th[k]) for k in names),
            tuple(float(np.asarray(v)) for v in base),
            st._replace(window_h=None),
        )
        groups.setdefault(key, []).append((c, th, base, st, absolute))
    m = len(data.overrides)
    rates, ses, grads = np.zeros(m), np.zeros(m), np.zeros((m, len(names)))
    n_s = len(list(seeds))
    rates_s, grads_s = np.zeros((m, n_s)), np.zeros((m, n_s, len(names)))
    for members in groups.values():
        _, th, base, st, _ = members[0]
        ests = rates_and_gradients(
            {k: th[k] for k in names},
            seeds,
            st,
            base,
            [mb[3].window_h for mb in members],
            executor=executor,
        )
        for (c, _, _, _, absolute), est in zip(members, ests, strict=True):
            rates[c] = est.rate
            ses[c] = est.rate_se
            keep = np.asarray([k not in absolute for k in names], float)
            grads[c] = est.grad * keep
            rates_s[c] = est.rates
            grads_s[c] = est.per_seed * keep
    if per_seed:
        return rates, ses, grads, rates_s, grads_s
    return rates, ses, grads
