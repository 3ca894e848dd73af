"""MkDocs hook for the jaxnodule site (registered under ``hooks:`` in ``mkdocs.yml``).

Paper-equation citations. Docstrings (and the guide pages) cite the paper's equations by
their LaTeX labels: "eq. (link_adjust)", "eq. Hook", "eqs. link_removal, fl", "eq:alpha".
Each citation in the rendered HTML becomes a link to the anchor ``<a id="eq-LABEL"></a>``
in ``docs/model.md`` (label lower-cased, ``_`` -> ``-``). The known labels are exactly the
``eq-*`` anchors in ``docs/model.md``: a citation of any other label (a typo, an equation
number, a label that was never anchored) raises ``PluginError`` under ``--strict`` (a
warning otherwise), naming the page, the documented object, the label and its context.

Sphinx-style roles in docstrings (``:func:`simulate```) are handled before rendering, by
the griffe extension ``docs/griffe_roles.py``.
"""

from __future__ import annotations

import html
import logging
import re
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.utils import get_relative_url

log = logging.getLogger("mkdocs.hooks.jaxnodule")

MODEL_PAGE = "model.md"

# ---------------------------------------------------------------------------------------
# equation labels

#: Words that may follow "eq." / "eqs." without being a label ("the paper's eqs. for σ").
NOT_LABELS = frozenset(
    "for of and in the with above below see that this from as at to on by".split()
)

_ANCHOR_RE = re.compile(r"""<a\s+(?:[^>]*\s)?id=["']eq-([\w-]+)["']""")

_KW_RE = re.compile(r"\b(?:(?P<plural>[Ee]qs\.)|[Ee]q\.|[Ee]q(?=:))(?P<sep>\s+|:)")
_ONE_LABEL_RE = re.compile(r"(?P<open>\(\s*)?(?P<label>\w[\w-]*)(?(open)\s*\))")
_LIST_SEP_RE = re.compile(r"\s*(?:,\s*and\b|,|\band\b)\s*")

#: Elements whose text is never rewritten.
_SKIP_TAGS = frozenset({"code", "pre", "a", "script", "style", "autoref", "kbd", "samp"})
_TAG_RE = re.compile(r"(<!--.*?-->|<[^>]*>)", re.DOTALL)
_TAG_NAME_RE = re.compile(r"<\s*(/?)\s*([A-Za-z][\w-]*)[^>]*?(/?)\s*>", re.DOTALL)


def anchor_id(label: str) -> str:
    """The anchor id in docs/model.md for a paper label: ``link_adjust`` -> ``eq-link-adjust``."""
    return "eq-" + label.lower().replace("_", "-")


def known_anchors(model_md: Path) -> set[str]:
    """The ``eq-*`` anchor ids present in docs/model.md."""
    return {"eq-" + m for m in _ANCHOR_RE.findall(model_md.read_text(encoding="utf-8"))}


def link_citations(text: str, href_base: str, anchors: set[str], report) -> str:
    """Rewrite the equation citations in one HTML text node.

    Forms: ``eq. label``, ``eq. (label)``, ``eq:label``, and for ``eqs.`` a list
    ``eqs. a, b and (c)``. The first citation's link covers ``eq. (label)``; further
    labels of a list are linked one by one.
    """

    def link(label: str, shown: str, at: int) -> str:
        target = anchor_id(label)
        if target not in anchors:
            context = " ".join(text[max(0, at - 50) : at + len(shown) + 30].split())
            report(label, html.unescape(context))
            return shown
        return (
            f'<a class="eq-ref" href="{href_base}#{target}" '
            f'title="Paper equation ({html.escape(label)})">{shown}</a>'
        )

    out: list[str] = []
    pos = 0
    for kw in _KW_RE.finditer(text):
        if kw.start() < pos:
            continue
        m = _ONE_LABEL_RE.match(text, kw.end())
        if m is None or m.group("label").lower() in NOT_LABELS:
            continue
        out.append(text[pos : kw.start()])
        out.append(link(m.group("label"), text[kw.start() : m.end()], kw.start()))
        pos = m.end()
        while kw.group("plural"):
            sep = _LIST_SEP_RE.match(text, pos)
            if sep is None:
                break
            item = _ONE_LABEL_RE.match(text, sep.end())
            if item is None or item.group("label").lower() in NOT_LABELS:
                break
            out.append(text[pos : item.start()])
            out.append(link(item.group("label"), text[item.start() : item.end()], item.start()))
            pos = item.end()
    out.append(text[pos:])
    return "".join(out)


_HEADING_ID_RE = re.compile(r"""<h[1-6][^>]*\sid=["']([^"']+)["']""")


def rewrite_text_nodes(page_html: str, fn) -> str:
    """Apply ``fn(text, where)`` to the text outside tags and outside code/pre/links.

    ``where`` is the id of the last heading before the text (for mkdocstrings pages, the
    documented object, e.g. ``jaxnodule.Params``), for error messages.
    """
    parts = _TAG_RE.split(page_html)
    depth = 0  # inside a skipped element
    stack: list[str] = []
    where = ""
    for k, part in enumerate(parts):
        if k % 2 == 1:  # a tag or comment
            heading = _HEADING_ID_RE.match(part)
            if heading:
                where = html.unescape(heading.group(1))
            m = _TAG_NAME_RE.match(part)
            if not m:
                continue
            closing, name, selfclosing = m.group(1), m.group(2).lower(), m.group(3)
            if name not in _SKIP_TAGS or selfclosing:
                continue
            if closing:
                if stack and stack[-1] == name:
                    stack.pop()
                    depth -= 1
            else:
                stack.append(name)
                depth += 1
        elif depth == 0 and part:
            parts[k] = fn(part, where)
    return "".join(parts)


# ---------------------------------------------------------------------------------------
# MkDocs events

_state: dict = {}


def on_config(config, **kwargs):
    docs = Path(config["docs_dir"])
    model = docs / MODEL_PAGE
    _state["anchors"] = known_anchors(model) if model.exists() else set()
    _state["strict"] = bool(config.get("strict"))
    return config


def on_page_content(page_html, page, config, files, **kwargs):
    model_file = files.get_file_from_path(MODEL_PAGE)
    if model_file is None:
        raise PluginError(f"docs/hooks.py: {MODEL_PAGE} is not in the docs")
    if page.file.src_uri == MODEL_PAGE:
        href_base = ""
    else:
        href_base = get_relative_url(model_file.url, page.file.url)
    anchors = _state["anchors"]

    def cite(text: str, where: str) -> str:
        def report(label: str, context: str) -> None:
            msg = (
                f"docs/hooks.py: {page.file.src_uri}"
                + (f" ({where})" if where else "")
                + f" cites the paper equation '{label}' (\"...{context}...\"), but "
                f'{MODEL_PAGE} has no anchor <a id="{anchor_id(label)}"></a>. Known: '
                + (", ".join(sorted(anchors)) or "none")
                + ". Fix the citation (in the docstring) or add the anchor where "
                f"{MODEL_PAGE} describes the equation."
            )
            if _state["strict"]:
                raise PluginError(msg)
            log.warning(msg)

        return link_citations(text, href_base, anchors, report)

    return rewrite_text_nodes(page_html, cite)
