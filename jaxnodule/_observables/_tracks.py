"""Segmentation of kymograph rows into aggregates, and tracks that split at fusion and fission.

A kymograph row (one frame) is cut into *runs*: intervals of above-threshold pixels. A
*track* follows one aggregate from frame to frame: a run continues the track whose
previous run it overlaps. Runs and tracks form a bipartite overlap graph per frame, and
each connected component of it is one of:

* one track, one run: the aggregate goes on;
* no track, one or more runs: aggregates appear (each run starts a track);
* one or more tracks, no run: they vanish (end);
* several tracks and one run: **fusion**; one track and several runs: **fission**; several
  of both: a **rearrangement**. In each case every track of the component ends and every
  run starts a new track, and a :class:`TopologyEvent` records the parents and children.

So an aggregate's extent (right − left edge) never jumps: fusing does not hand the merged
extent to one of the fusing tracks, and splitting does not make one track span both
pieces and the gap between them. (Before, both happened: a fusion or fission put a step
into the extent series, and the fitted slope took it for contraction or spreading.)

A noisy dip inside one aggregate is not a fission: runs separated by at most
``merge_gap_px`` pixels below the threshold are one run. A real fission opens a gap that
keeps growing; it is recorded once the gap is wider than that.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class TopologyEvent(NamedTuple):
    """A change in the number of aggregates between two frames.

    Attributes:
        frame: index of the first frame after the event (the children's first frame).
        t_h: its time, hours.
        kind: ``"fusion"`` (several parents, one child), ``"fission"`` (one parent,
            several children) or ``"rearrangement"`` (several of both).
        parents, children: aggregate indices in the :class:`RateResult` (ordered by mean
            position); -1 for a track too short to be fitted (fewer than ``min_frames``
            usable frames), which the result does not list.
    """

    frame: int
    t_h: float
    kind: str
    parents: tuple[int, ...]
    children: tuple[int, ...]


def runs(mask_row: np.ndarray, min_width: int, merge_gap: int) -> list[tuple[int, int]]:
    """Runs [start, end) of True pixels; gaps of <= ``merge_gap`` pixels are bridged
    first, then runs narrower than ``min_width`` pixels are dropped as noise."""
    m = np.concatenate([[False], mask_row, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1).tolist()
    ends = np.flatnonzero(d == -1).tolist()  # exclusive
    merged: list[list[int]] = []
    for a, b in zip(starts, ends, strict=True):
        if merged and a - merged[-1][1] <= merge_gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if b - a >= min_width]


def _crossing(row, x, thr, k_out, k_in):
    """Sub-pixel position where the row crosses thr between neighbours k_out, k_in
    (linear interpolation; half way where the two are equal)."""
    v0, v1 = row[k_out], row[k_in]
    f = (thr - v0) / (v1 - v0) if v1 != v0 else 0.5
    return x[k_out] + min(max(f, 0.0), 1.0) * (x[k_in] - x[k_out])


def edges(row: np.ndarray, x: np.ndarray, thr: float, a: int, b: int):
    """Sub-pixel left/right threshold crossings of the run [a, b), and whether it touches
    the image border (then that edge is clipped to the border pixel)."""
    X = row.size
    touch = a == 0 or b == X
    left = x[0] if a == 0 else _crossing(row, x, thr, a - 1, a)
    right = x[-1] if b == X else _crossing(row, x, thr, b, b - 1)
    return float(left), float(right), touch


def _outermost(row, a, e, lim, lv):
    """Index k of the outermost pixel of the run [a, e) region at or above lv, walking
    out from its first such pixel (not before ``lim``); None if none is."""
    above = row[a:e] >= lv
    if not above.any():
        return None
    k = a + int(np.argmax(above))
    while k - 1 >= lim and row[k - 1] >= lv:
        k -= 1
    return k


def _half_height_edge(row, x, a, e, lim, w, fallback):
    """Left edge of the run [a, e) at half height between the local background and the
    brightness of the aggregate's edge itself (its first cells, not its interior).

    Background: the median of the ``w`` pixels before the run (not before ``lim``, the
    neighbour's end). The edge's brightness: the 90th percentile of the ``w`` pixels
    from an anchor inwards, the anchor being where the row first reaches 20 % of the
    run's own brightness (its 90th percentile) above the background. The anchor scales
    with the signal, so fading or a noisier frame does not move it up the blurred ramp,
    as a start found at a fixed number of noise widths would (measured: a steady band
    fading as exp(−t/4 h) read 0.65 µm/h with that start, tests/test_rate.py).
    """
    b0 = max(lim, a - w)
    if a <= b0:
        return fallback
    bg = float(np.median(row[b0:a]))
    k0 = _outermost(row, a, e, lim, bg + 0.2 * (float(np.percentile(row[a:e], 90)) - bg))
    if k0 is None:
        return fallback
    lv = 0.5 * (bg + float(np.percentile(row[k0 : min(e, k0 + w)], 90)))
    k = _outermost(row, a, e, lim, lv)
    if k is None or k - 1 < 0:
        return fallback
    return float(_crossing(row, x, lv, k - 1, k))


def local_edges(row, x, thr, rr, b, window: int):
    """Edges of run ``rr[b]`` at half height between the local background and the local
    plateau, each edge on its own.

    With one global threshold, an aggregate's edge moves with its brightness: where the
    illumination is dimmer, or before it has compacted (brightened), the global level
    cuts into it (measured on rendered movies: the right edge of a patch in a field 30 %
    dimmer on that side sat 17 µm inside its outermost cells). Here each edge sits at
    half height between the background just outside it (``window`` pixels, stopping at
    the neighbouring run) and the brightness of the aggregate's first ``window`` pixels
    inside it (:func:`_half_height_edge`), a level that a slow multiplicative or
    additive change moves with the signal. The threshold only finds the runs. An edge at
    the image border keeps the threshold crossing (:func:`edges`); the right edge is
    the left edge of the mirrored row.
    """
    X = row.size
    a, e = rr[b]
    left, right, touch = edges(row, x, thr, a, e)
    lo_lim = rr[b - 1][1] if b > 0 else 0
    hi_lim = rr[b + 1][0] if b + 1 < len(rr) else X
    if a > lo_lim:
        left = _half_height_edge(row, x, a, e, lo_lim, window, left)
    if e < hi_lim:
        # the right edge is the left edge of the mirrored row
        xr = x[-1] + x[0] - x[::-1]
        right = (
            x[-1]
            + x[0]
            - _half_height_edge(
                row[::-1], xr, X - e, X - a, X - hi_lim, window, x[-1] + x[0] - right
            )
        )
    return left, right, touch


class Track:
    """One aggregate followed over frames (host-side bookkeeping of :func:`track`).

    ``origin`` is how it began: ``"first frame"``, ``"appeared"``, ``"fusion"``,
    ``"fission"`` or ``"rearrangement"``; ``fate`` how it ended: ``"last frame"``,
    ``"vanished"`` or one of the three events.
    """

    __slots__ = ("frames", "left", "right", "touch", "last", "alive", "origin", "fate")

    def __init__(self, origin: str):
        self.frames, self.left, self.right, self.touch = [], [], [], []
        self.last = None
        self.alive = True
        self.origin = origin
        self.fate = "last frame"


def _components(ov: np.ndarray):
    """Connected components (track set, run set) of the bipartite overlap graph ov > 0,
    one per run group (tracks overlapping no run are left out)."""
    n_runs = ov.shape[1]
    seen_r: set[int] = set()
    groups = []
    for b0 in range(n_runs):
        if b0 in seen_r:
            continue
        ts, rs, stack = set(), {b0}, [("r", b0)]
        while stack:
            kind, k = stack.pop()
            if kind == "r":
                for a in np.flatnonzero(ov[:, k] > 0).tolist():
                    if a not in ts:
                        ts.add(a)
                        stack.append(("t", a))
            else:
                for b in np.flatnonzero(ov[k] > 0).tolist():
                    if b not in rs:
                        rs.add(b)
                        stack.append(("r", b))
        seen_r |= rs
        groups.append((sorted(ts), sorted(rs)))
    return groups


def track(sm: np.ndarray, x: np.ndarray, thr, min_width: int, merge_gap: int, local: int = 0):
    """Tracks of the above-threshold runs of every row of ``sm`` (see module docstring).

    Args:
        sm: (T, X) smoothed kymograph.
        x: (X,) pixel positions, µm.
        thr: threshold (pixels > thr are foreground), one for all rows or (T,) per row.
        min_width: narrowest run kept, pixels.
        merge_gap: widest gap bridged inside one run, pixels.
        local: 0 = edges at the global threshold (:func:`edges`); > 0 = half-height edges
            with windows of this many pixels (:func:`local_edges`).

    Returns:
        ``(tracks, events)``: the :class:`Track` list in order of creation, and the
        topology events as ``(frame, kind, parent track indices, child track indices)``.
    """
    T = sm.shape[0]
    thr_rows = np.broadcast_to(np.asarray(thr, float), (T,))
    tracks: list[Track] = []
    events = []
    for i in range(T):
        thr = float(thr_rows[i])
        rr = runs(sm[i] > thr, min_width, merge_gap)
        live = [k for k, tr in enumerate(tracks) if tr.alive]
        ov = np.zeros((len(live), len(rr)))
        for a, k in enumerate(live):
            la, lb = tracks[k].last
            for b, (ra, rb) in enumerate(rr):
                ov[a, b] = max(0, min(lb, rb) - max(la, ra))
        groups = _components(ov)
        continued = set()
        for ts, rs in groups:
            if len(ts) == 1 and len(rs) == 1:
                k = live[ts[0]]
                continued.add(k)
                targets = [(k, rs[0])]
            else:
                if not ts:
                    kind = "first frame" if i == 0 else "appeared"
                elif len(ts) > 1 and len(rs) > 1:
                    kind = "rearrangement"
                else:
                    kind = "fusion" if len(ts) > 1 else "fission"
                parents = [live[a] for a in ts]
                for k in parents:
                    tracks[k].alive = False
                    tracks[k].fate = kind
                    continued.add(k)
                targets = []
                for b in rs:
                    tracks.append(Track(kind))
                    targets.append((len(tracks) - 1, b))
                if parents:
                    events.append((i, kind, parents, [k for k, _ in targets]))
            for k, b in targets:
                tr = tracks[k]
                if local > 0:
                    lft, rgt, tch = local_edges(sm[i], x, thr, rr, b, local)
                else:
                    lft, rgt, tch = edges(sm[i], x, thr, *rr[b])
                tr.frames.append(i)
                tr.left.append(lft)
                tr.right.append(rgt)
                tr.touch.append(tch)
                tr.last = rr[b]
        for k in live:
            if k not in continued:
                tracks[k].alive = False
                tracks[k].fate = "vanished"
    return tracks, events
