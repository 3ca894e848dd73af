"""Loading scenes: from TOML text, a file or a built-in name, for both scene kinds.

Built-in scenes live in ``jaxnodule/scenes/*.toml`` (package data); :func:`list_scenes`
names them and :func:`load_scene` loads a built-in by name or any file by path. A file
whose ``[scene]`` table says ``model = "continuum"`` becomes a :class:`ContinuumScene`
(:mod:`._continuum`); any other a particle :class:`Scene` (:mod:`._validate`).
"""

from __future__ import annotations

import os
from importlib import resources

from .._errors import SceneError
from ._continuum import continuum_scene_from_dict
from ._particle import Scene
from ._toml import NAME_RE, read_toml, suggest
from ._validate import particle_scene_from_dict
from ._write import scene_to_toml

__all__ = ["list_scenes", "load_scene", "loads_scene", "validate_scene"]


def loads_scene(text: str, *, source: str | None = None, default_name: str = "scene") -> Scene:
    """Parse and validate a scene from TOML text.

    Args:
        text: the TOML document.
        source: shown before error messages (e.g. the file name); ``None`` shows nothing.
        default_name: the scene name when ``[scene] name`` is absent.

    Returns:
        The validated :class:`Scene`.

    Raises:
        SceneError: for invalid TOML or any invalid value (message names table and key).
    """
    prefix = f"{source}: " if source else ""
    data = read_toml(text, prefix)
    try:
        model = (
            data.get("scene", {}).get("model", "particle")
            if isinstance(data.get("scene", {}), dict)
            else "particle"
        )
        if model == "continuum":
            return continuum_scene_from_dict(data, default_name)
        return particle_scene_from_dict(data, default_name)
    except SceneError as exc:
        if not prefix:
            raise
        raise SceneError(f"{prefix}{exc}") from None


def _scene_dir():
    return resources.files("jaxnodule").joinpath("scenes")


def _builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in _scene_dir().iterdir() if p.name.endswith(".toml"))


def load_scene(path_or_name: str | os.PathLike) -> Scene:
    """Load a scene from a ``.toml`` file or by the name of a built-in scene.

    Args:
        path_or_name: a path to an existing file (or any string ending in ``.toml``), or
            the name of a built-in scene in ``jaxnodule/scenes`` (see :func:`list_scenes`).

    Returns:
        The validated :class:`Scene`; its name defaults to the file's stem.

    Raises:
        SceneError: if the file or built-in does not exist or is invalid.
    """
    text_path = os.fspath(path_or_name)
    is_path = (
        isinstance(path_or_name, os.PathLike)
        or text_path.endswith(".toml")
        or os.sep in text_path
        or os.path.isfile(text_path)
    )
    if is_path:
        try:
            with open(text_path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            raise SceneError(f"scene file {text_path!r} does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"cannot read scene file {text_path!r}: {exc}") from None
        stem = os.path.splitext(os.path.basename(text_path))[0]
        default = stem if NAME_RE.match(stem) else "scene"
        return loads_scene(text, source=text_path, default_name=default)
    names = _builtin_names()
    if text_path not in names:
        raise SceneError(
            f"no scene file or built-in scene named {text_path!r}{suggest(text_path, names)} "
            f"(built-in scenes: {', '.join(names)}; a file path must end in .toml)"
        )
    text = _scene_dir().joinpath(f"{text_path}.toml").read_text(encoding="utf-8")
    return loads_scene(text, source=f"built-in scene {text_path!r}", default_name=text_path)


def list_scenes() -> list[tuple[str, str]]:
    """``(name, description)`` of every built-in scene, sorted by name."""
    out = []
    for name in _builtin_names():
        scene = load_scene(name)
        out.append((scene.name, scene.description))
    return out


def validate_scene(scene: Scene) -> Scene:
    """Validate a scene built in Python (e.g. with ``_replace``) by the file rules.

    Returns:
        The normalised scene (ints in float fields become floats, steps sorted).

    Raises:
        SceneError: naming the first invalid table and key.
    """
    return loads_scene(scene_to_toml(scene), default_name=scene.name)
