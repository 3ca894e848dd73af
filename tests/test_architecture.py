"""The layout holds what docs/architecture.md promises: layers, no cycles, small modules.

Each check names the mutant it catches:

* ``lint-imports`` (the contracts in pyproject.toml): a lower layer importing a higher one
  (e.g. ``_core`` importing ``_fit``), ``continuum`` importing ``jaxnodule``, matplotlib
  imported outside ``_plot``, PIL outside ``_plot``/``_io``.
* no import cycle between any two modules, lazy (function-level) imports included: the
  layers contract cannot see a cycle *inside* a subpackage, such as the old
  ``_scene`` ↔ ``_continuum_scene`` pair.
* no module over 600 lines.
* tests, benchmarks and notebooks import only public names or ``jaxnodule.internal``.
* only ``jaxnodule.cli`` parses argv (imports argparse).
"""

from __future__ import annotations

import ast
import json
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("jaxnodule", "continuum")
MAX_LINES = 600


def _package_files():
    for pkg in PACKAGES:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def test_import_contracts_hold():
    exe = shutil.which("lint-imports") or str(
        pathlib.Path(sys.executable).with_name("lint-imports")
    )
    if not pathlib.Path(exe).exists():
        pytest.fail("lint-imports not found: install the test extra (pip install -e '.[test]')")
    res = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-6000:] + res.stderr[-2000:]
    assert "broken" in res.stdout and " 0 broken" in res.stdout


def _module_graph():
    """Module → modules it imports (any import statement, at any depth), from the AST."""
    graph = {}
    names = {}
    for f in _package_files():
        rel = f.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        names[".".join(parts)] = (f, is_pkg)
    for mod, (f, is_pkg) in names.items():
        package = mod if is_pkg else mod.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module
                deps.add(target)
                # `from pkg import submodule` imports the submodule too
                for a in node.names:
                    if f"{target}.{a.name}" in names:
                        deps.add(f"{target}.{a.name}")
        graph[mod] = {d for d in deps if d in names and d != mod}
    return graph


def _cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    graph = _module_graph()
    # the root __init__s re-export everything and nothing inside imports them back (that
    # would be a cycle through the root, which the check below still sees)
    assert graph, "no modules found"
    cycles = _cycles(graph)
    assert not cycles, f"import cycles: {cycles}"


def test_cycle_check_catches_a_cycle():
    """The detector itself: a two-module and a three-module cycle are found."""
    g = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}}
    assert sorted(_cycles(g)) == [["a", "b"], ["c", "d", "e"]]


def test_modules_are_small():
    big = {
        str(f.relative_to(ROOT)): n
        for f in _package_files()
        if (n := len(f.read_text().splitlines())) > MAX_LINES
    }
    assert not big, f"modules over {MAX_LINES} lines (split them by concept): {big}"


def _user_code():
    for f in sorted((ROOT / "tests").glob("*.py")) + sorted((ROOT / "benchmarks").glob("*.py")):
        yield f, f.read_text()
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        code = "\n".join(ln for ln in code.splitlines() if not ln.lstrip().startswith(("%", "!")))
        yield nb, code


def _private_imports(source: str) -> list[str]:
    bad = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            top, *rest = node.module.split(".")
            if top in PACKAGES and any(p.startswith("_") for p in rest):
                bad.append(f"from {node.module} import ...")
            if top in PACKAGES and not rest:
                bad += [f"from {top} import {a.name}" for a in node.names if a.name[0] == "_"]
        elif isinstance(node, ast.Import):
            for a in node.names:
                top, *rest = a.name.split(".")
                if top in PACKAGES and any(p.startswith("_") for p in rest):
                    bad.append(f"import {a.name}")
    return bad


def test_private_import_detector():
    assert _private_imports("from jaxnodule._core import x") == ["from jaxnodule._core import ..."]
    assert _private_imports("from jaxnodule import _fit as F") == ["from jaxnodule import _fit"]
    assert _private_imports("import continuum._solve") == ["import continuum._solve"]
    assert not _private_imports("from jaxnodule.internal import _linked\nimport jaxnodule as jn")


def test_tests_benchmarks_notebooks_use_public_or_internal_names():
    bad = {str(f.relative_to(ROOT)): b for f, src in _user_code() if (b := _private_imports(src))}
    assert not bad, f"private imports (use jaxnodule.X or jaxnodule.internal.X): {bad}"


def test_only_the_cli_parses_argv():
    allowed = ("jaxnodule/cli/", "jaxnodule/_bench/_baseline_numpy.py")  # a runnable script
    offenders = []
    for f in _package_files():
        rel = str(f.relative_to(ROOT))
        if rel.startswith(allowed):
            continue
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            if "argparse" in names or any(
                isinstance(n, ast.Attribute) and n.attr == "argv" for n in [node]
            ):
                offenders.append(rel)
    assert not offenders, f"argv parsed outside jaxnodule.cli: {sorted(set(offenders))}"


def test_core_install_imports_without_test_extras():
    """The core install has no scipy (a test extra): importing
    jaxnodule, jaxnodule.internal and continuum must not need it. Catches a module-level
    `import scipy` (or of the SciPy baseline) anywhere below the public entry points."""
    code = (
        "import sys\n"
        "for m in ('scipy', 'hypothesis', 'pytest', 'nbclient'):\n"
        "    sys.modules[m] = None  # any import of them raises ImportError\n"
        "import jaxnodule, jaxnodule.internal, jaxnodule.cli, continuum\n"
        "assert 'scipy' not in [k for k, v in sys.modules.items() if v is not None]\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
