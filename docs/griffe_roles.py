"""Griffe extension: Sphinx roles in docstrings -> links to the objects' PUBLIC paths.

Many docstrings use ``:func:`simulate```, ``:class:`~jaxnodule._x.Y``` or
``:attr:`RESULTS.message```. Google-style rendering would show these literally, and the
parser even reads a leading ``:class:`` of a Returns entry as a "type: description"
separator. Before griffe parses a docstring, each role becomes an optional autorefs
cross-reference to ``jaxnodule.NAME`` / ``continuum.NAME`` (whatever private module the
role spells out: code moves between them), or plain code if the name is not public. The
public names are read from the curated ``__init__.py`` files, never imported.

Registered in mkdocs.yml (``plugins.mkdocstrings.handlers.python.options.extensions``).
"""

from __future__ import annotations

import ast
import html
import re
from pathlib import Path

import griffe

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("jaxnodule", "continuum")

_ROLE_RE = re.compile(
    r":(?:py:)?(?P<role>func|class|meth|attr|mod|data|obj|exc|const):"
    r"`(?P<tilde>~?)(?P<target>[\w.]+)`"
)


def public_names(init_file: Path) -> list[str]:
    """Names a curated ``__init__.py`` re-exports (``from .x import y as y``) or defines."""
    tree = ast.parse(init_file.read_text(encoding="utf-8"))
    names: list[str] = []
    explicit_all = None
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            names += [a.asname for a in node.names if a.asname == a.name]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    if target.id == "__all__":
                        explicit_all = list(ast.literal_eval(node.value))
                    else:
                        names.append(target.id)
    if explicit_all is not None:
        names = explicit_all
    return [n for n in dict.fromkeys(names) if not n.startswith("_")]


def public_map() -> dict[str, str]:
    """Public name -> public identifier (``simulate`` -> ``jaxnodule.simulate``)."""
    out: dict[str, str] = {}
    for package in PACKAGES:
        init = ROOT / package / "__init__.py"
        if init.exists():
            for name in public_names(init):
                out.setdefault(name, f"{package}.{name}")  # no name is in both today
    return out


def convert_roles(text: str, public: dict[str, str]) -> str:
    """Rewrite the Sphinx roles of one docstring (Markdown with inline HTML)."""

    def repl(m: re.Match) -> str:
        target = m.group("target")
        parts = target.split(".")
        shown = parts[-1] if m.group("tilde") else target
        code = f"<code>{html.escape(shown)}</code>"
        if m.group("role") == "mod":
            if target in (*PACKAGES, "jaxnodule.internal"):
                return f'<autoref identifier="{target}" optional>{code}</autoref>'
            return code
        # the first public name in the dotted path, plus any member after it
        for k, name in enumerate(parts):
            if not name.startswith("_") and name in public:
                identifier = ".".join([public[name], *parts[k + 1 :]])
                return f'<autoref identifier="{identifier}" optional>{code}</autoref>'
        return code

    return _ROLE_RE.sub(repl, text)


class SphinxRoles(griffe.Extension):
    """Convert Sphinx roles in every loaded docstring (before it is parsed)."""

    def __init__(self) -> None:
        super().__init__()
        self.public = public_map()

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None and ":" in obj.docstring.value:
            obj.docstring.value = convert_roles(obj.docstring.value, self.public)
