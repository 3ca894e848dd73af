"""Writing scenes back to TOML: :func:`scene_to_toml`, for both scene kinds.

The particle writer lives here; a :class:`ContinuumScene` goes to
:func:`continuum_scene_to_toml`. Every value is written explicitly, so a written file
does not depend on future defaults, and reading it back gives an equal scene.
"""

from __future__ import annotations

from typing import Any

from ._continuum import ContinuumScene, continuum_scene_to_toml
from ._particle import Scene
from ._toml import toml_key, toml_value

__all__ = ["scene_to_toml"]


def scene_to_toml(scene: Scene) -> str:
    """Write a scene as a complete TOML document (every value explicit).

    ``load_scene``/``loads_scene`` of the result gives back an equal scene. Every
    parameter and switch is written, so the file does not depend on future defaults.
    """
    if isinstance(scene, ContinuumScene):
        return continuum_scene_to_toml(scene)
    lines = [f"# jaxnodule scene {scene.name!r}, written by jaxnodule.scene_to_toml", ""]

    def table(header: str, items: dict) -> None:
        lines.append(header)
        lines.extend(f"{toml_key(k)} = {toml_value(v)}" for k, v in items.items())
        lines.append("")

    table(
        "[scene]",
        {"name": scene.name, "description": scene.description, "seeds": list(scene.seeds)},
    )
    table("[size]", {"n": scene.n, "box": float(scene.box)})
    table("[mechanisms]", {k: bool(v) for k, v in scene.mechanisms._asdict().items()})
    table("[parameters]", {k: float(v) for k, v in scene.params._asdict().items()})
    num = scene.numerics._asdict()
    num["dt_cap"] = "none" if num["dt_cap"] is None else num["dt_cap"]
    table("[numerics]", num)
    out = scene.output
    table(
        "[output]",
        {
            "frame_interval_min": float(out.frame_interval_min),
            "t_end_h": float(out.t_end_h),
            "snapshots_h": [float(t) for t in out.snapshots_h],
            "summaries": list(out.summaries),
            "s_bin": float(out.s_bin),
        },
    )
    for k in out.kymograph_lines:
        table(
            "[[output.kymograph_lines]]",
            {
                "origin": [float(c) for c in k.origin],
                "direction": [float(c) for c in k.direction],
                "length": float(k.length),
                "band_width": float(k.band_width),
                "bin_width": float(k.bin_width),
            },
        )
    for s in scene.schedule:
        table(
            "[[schedule.step]]",
            {
                "start_h": float(s.t_start_h),
                "end_h": float(s.t_end_h),
                **{k: float(v) for k, v in s.overrides},
            },
        )
    if scene.scan is not None:
        items: dict[str, Any] = {k: [float(x) for x in v] for k, v in scene.scan.values}
        if scene.scan.tied:
            items["tied"] = list(scene.scan.tied)
        table("[scan]", items)
    return "\n".join(lines)
