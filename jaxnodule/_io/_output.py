"""Run files: self-describing ``.npz`` written incrementally and atomically.

A run file holds the frames finished so far, the metadata needed to rebuild the run (the
scene as TOML, seed, dtype, versions, platform), and the full loop state (``Carry``
leaves) at the last finished frame, so that ``jaxnodule run --resume FILE`` continues it
bit for bit. Every write goes to ``FILE.tmp`` first and is then renamed over ``FILE``
(``os.replace`` is atomic on POSIX), so an interrupted or killed run always leaves a
complete, readable file with every finished chunk.

Layout (keys of the npz):

* ``meta``: JSON string (``format``, ``complete``, ``frames_done``, scene TOML, seed, ...).
* one array per :class:`~jaxnodule.Frames` field (``t``, ``r``, ..., ``S``), leading
  axis = frames done.
* ``fixed``: (N,) fixed-band mask of the initial state.
* ``carry_000``, ``carry_001``, ...: the leaves of the loop state, in tree order.
"""

from __future__ import annotations

import json
import os
from typing import NamedTuple

import numpy as np

from .._core import Frames

FORMAT = "jaxnodule-run/1"


class RunFile(NamedTuple):
    """A run file read back.

    Attributes:
        meta: metadata dict (see module docstring).
        frames: :class:`Frames` of NumPy arrays (frames done so far).
        fixed: (N,) bool fixed-band mask.
        carry_leaves: list of NumPy arrays, the loop state at the last saved frame.
    """

    meta: dict
    frames: Frames
    fixed: np.ndarray
    carry_leaves: list


def write_run(path: str, meta: dict, frames: Frames, fixed, carry_leaves) -> None:
    """Write (or overwrite) a run file atomically.

    Args:
        path: destination ``.npz``.
        meta: JSON-serialisable metadata; ``format`` is added.
        frames: :class:`Frames` of host arrays, leading axis = frames done.
        fixed: (N,) fixed mask.
        carry_leaves: leaves of the loop ``Carry`` (host arrays).
    """
    meta = dict(meta, format=FORMAT)
    arrays = {name: np.asarray(getattr(frames, name)) for name in Frames._fields}
    arrays.update({f"carry_{i:03d}": np.asarray(a) for i, a in enumerate(carry_leaves)})
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        np.savez(fh, meta=json.dumps(meta), fixed=np.asarray(fixed), **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_run(path: str) -> RunFile:
    """Read a run file written by :func:`write_run` (complete or interrupted).

    Raises:
        ValueError: the file is missing, not a run file, or of an unknown format.
    """
    if not os.path.exists(path):
        raise ValueError(f"run file {path!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            frames = Frames(*(z[name] for name in Frames._fields))
            fixed = z["fixed"]
            keys = sorted(k for k in z.files if k.startswith("carry_"))
            leaves = [z[k] for k in keys]
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f"{path!r} is not a readable jaxnodule run file ({exc})") from exc
    if meta.get("format") != FORMAT:
        raise ValueError(
            f"{path!r} has format {meta.get('format')!r}; this version reads {FORMAT!r}"
        )
    return RunFile(meta, frames, fixed, leaves)
