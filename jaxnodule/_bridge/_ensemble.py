"""Seed-ensemble summaries of the bridge's virtual experiments.

Each coefficient is one number per independent layer (seed); the error bar is the standard
error over seeds, so correlations inside a run (frames, modes of one layer) never enter it
as if they were independent.
"""

from __future__ import annotations

import math

import numpy as np


def mean_se(values) -> tuple[float, float]:
    """(mean, standard error of the mean) over independent seeds; s.e. 0 for one seed."""
    v = np.asarray(values, float)
    if v.size == 0:
        raise ValueError("mean_se needs at least one value")
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    return float(v.mean()), se


def summarise(per_seed: list[dict], skip=("seed",)) -> dict:
    """{key: (mean, s.e.)} over a list of per-seed dicts with the same numeric keys."""
    keys = [k for k in per_seed[0] if k not in skip]
    return {k: mean_se([row[k] for row in per_seed]) for k in keys}
