"""The documentation site: strict build, API coverage of the public names, docstring params.

* ``mkdocs build --strict`` (mkdocs.yml at the repo root) must pass with no warnings; its
  hook (docs/hooks.py) turns paper-equation citations into links to docs/model.md and
  fails the build on a label model.md has no anchor for.
* Every public name of ``jaxnodule/__init__.py`` and ``continuum/__init__.py`` must appear
  as a ``::: package.NAME`` identifier on some ``docs/api/*.md`` page, and those pages may
  only name public paths (code moves between private modules).
* Every parameter a docstring documents must be in the signature (griffe's own check is
  switched off in mkdocs.yml because it cannot read grouped entries such as
  ``rtol, atol: ...``).
* Every paper-equation citation anywhere in the two packages' source (also docstrings no
  page renders) has its anchor in docs/model.md.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
API_DIR = ROOT / "docs" / "api"
PACKAGES = ("jaxnodule", "continuum")
_IDENT_RE = re.compile(r"^:::\s+([\w.]+)", re.MULTILINE)


def _have(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


needs_mkdocs = pytest.mark.skipif(
    not (_have("mkdocs") and _have("mkdocstrings") and _have("mkdocstrings_handlers")),
    reason="mkdocs / mkdocstrings[python] not installed (pip install -e '.[test]')",
)


def public_names(package: str) -> list[str]:
    """Names ``package/__init__.py`` exports, parsed with ast (nothing is imported).

    Public = re-exported as ``from .x import y as y`` (or listed in ``__all__``) or defined
    there, without a leading underscore (so ``__version__`` is not an API page's business).
    """
    tree = ast.parse((ROOT / package / "__init__.py").read_text(encoding="utf-8"))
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


def api_identifiers() -> dict[str, str]:
    """``::: identifier`` -> the docs/api page that documents it."""
    found: dict[str, str] = {}
    for page in sorted(API_DIR.glob("*.md")):
        for ident in _IDENT_RE.findall(page.read_text(encoding="utf-8")):
            found.setdefault(ident, page.name)
    return found


def test_every_public_name_has_an_api_entry():
    documented = api_identifiers()
    missing = [
        f"{package}.{name}"
        for package in PACKAGES
        for name in public_names(package)
        if f"{package}.{name}" not in documented
    ]
    assert not missing, (
        "public names without an API entry; add '::: NAME' to the fitting docs/api/*.md "
        f"page: {missing}"
    )
    private = [i for i in documented if any(p.startswith("_") for p in i.split("."))]
    assert not private, f"docs/api pages must name public paths only (modules move): {private}"


@needs_mkdocs
def test_mkdocs_build_strict(tmp_path):
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--clean",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    output = proc.stdout + proc.stderr
    if proc.returncode != 0:
        print(output)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{output[-6000:]}"
    # the equation hook ran: the Params reference links its citations into model.md
    params_page = (site / "api" / "parameters" / "index.html").read_text(encoding="utf-8")
    assert 'href="../../model/#eq-link-removal"' in params_page
    model_page = (site / "model" / "index.html").read_text(encoding="utf-8")
    assert 'id="eq-link-removal"' in model_page


@pytest.mark.skipif(not _have("griffe"), reason="griffe (mkdocstrings[python]) not installed")
def test_documented_parameters_are_in_the_signature():
    import logging

    import griffe

    logging.getLogger("griffe").setLevel(logging.ERROR)
    loader = griffe.GriffeLoader(search_paths=[str(ROOT)], docstring_parser="google")
    for package in PACKAGES:
        loader.load(package)
    loader.resolve_aliases(implicit=False, external=False)
    modules = loader.modules_collection

    def functions(obj):
        if obj.is_function:
            yield obj
        elif obj.is_class:
            for member in obj.members.values():
                if not member.name.startswith("_") and member.is_function:
                    yield member
            init = obj.members.get("__init__")
            if init is not None and obj.docstring is not None:
                yield init, obj.docstring  # merge_init_into_class: params in the class doc

    problems = []
    for ident in api_identifiers():
        try:
            obj = modules.get_member(ident)
        except (KeyError, griffe.AliasResolutionError):
            continue  # the strict build reports objects it cannot find
        for item in functions(obj):
            func, docstring = item if isinstance(item, tuple) else (item, item.docstring)
            if docstring is None:
                continue
            sections = griffe.parse_google(
                docstring, warn_unknown_params=False, warn_missing_types=False
            )
            known = {p.name for p in func.parameters}
            for section in sections:
                if section.kind.value != "parameters":
                    continue
                for param in section.value:
                    for name in param.name.split(","):
                        name = name.strip().lstrip("*")
                        if name and name not in known:
                            problems.append(f"{ident} ({func.path}): documents '{name}'")
    assert not problems, "docstrings document parameters not in the signature:\n" + "\n".join(
        problems
    )


@needs_mkdocs
def test_every_equation_citation_in_the_source_has_an_anchor():
    """Also the docstrings and comments no API page renders (the hook sees only pages)."""
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "docs" / "hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    anchors = hooks.known_anchors(ROOT / "docs" / "model.md")
    assert anchors, 'docs/model.md has no <a id="eq-..."></a> anchors'
    bad = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            # whole files: a citation may wrap ("eq.\n    link_insert")
            hooks.link_citations(
                path.read_text(encoding="utf-8"),
                "",
                anchors,
                lambda label, context, p=path: bad.append(
                    f"{p.relative_to(ROOT)}: '{label}' in \"...{context}...\""
                ),
            )
    assert not bad, "citations of paper equations without an anchor in docs/model.md:\n" + (
        "\n".join(bad)
    )
