"""Griffe extension for the API pages (mkdocs.yml loads it into mkdocstrings-python).

Three things the docstrings and the package layout need that griffe does not do alone:

* **The folders installed under ``cone_env``.** pyproject's ``package-dir`` installs the
  repository's ``agents/`` and ``baselines/`` as ``cone_env.agents`` and
  ``cone_env.baselines``; griffe looks for submodules inside ``cone_env/`` only. When
  ``cone_env`` has been loaded, both folders are loaded too and mounted as its members.
* **Docstrings set at run time.** ``cone_env.pz_env`` builds its classes' docstrings
  (``__doc__ = ... + _DOC_TABLE``), which griffe's static visit does not see: a class
  without a static docstring takes its own run-time ``__doc__``.
* **reST in Markdown.** The docstrings are written in reST (``double backticks``, which
  Markdown reads as code already, and ``:class:`~cone_env.core.BatchGame``` roles,
  ``::`` literal blocks, ``===`` simple tables, literal stars as in ``q* = P(x*)``).
  Roles become optional cross-references (a link where the target is documented, else
  code; never a warning), literal blocks fenced code, simple tables Markdown tables, and
  stars that are not reST emphasis are escaped (Python-Markdown would pair them).
"""

from __future__ import annotations

import importlib
import re
from typing import Any

import griffe

# the folders of the repository that install as cone_env.<name> (pyproject's package-dir)
MOUNTED = ("agents", "baselines")

_ROLE = re.compile(
    r":(?:py:)?(?P<role>class|func|meth|attr|mod|data|exc|obj|const|ref):"
    r"`(?P<tilde>~?)(?P<body>[^`]+)`"
)
_BORDER = re.compile(r"^\s*=+(\s+=+)+\s*$")


class ConeEnvDocs(griffe.Extension):
    """Mounts ``agents``/``baselines`` under ``cone_env`` and turns reST into Markdown."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if pkg.name != "cone_env":
            return
        for name in MOUNTED:
            if name in pkg.members:
                continue
            sub = loader.load(name, try_relative_path=False)
            loader.modules_collection.del_member(name)
            pkg.set_member(name, sub)  # type: ignore[arg-type]
        for obj in _walk(pkg):
            _runtime_docstring(obj, loader)
            if obj.docstring is not None:
                obj.docstring.value = rest_to_markdown(obj.docstring.value, obj)


def _walk(obj: griffe.Object) -> list[griffe.Object]:
    out = [obj]
    for member in obj.members.values():
        if member.is_alias or not isinstance(member, griffe.Object):
            continue
        out.extend(_walk(member))
    return out


def _runtime_docstring(obj: griffe.Object, loader: griffe.GriffeLoader) -> None:
    """A class without a static docstring takes its own ``__doc__`` set at run time."""
    if obj.docstring is not None or not obj.is_class:
        return
    try:
        runtime: Any = importlib.import_module(obj.module.path)
        for part in obj.path[len(obj.module.path) + 1 :].split("."):
            runtime = getattr(runtime, part)
    except (ImportError, AttributeError):
        return
    doc = vars(runtime).get("__doc__")
    if not isinstance(doc, str) or not doc.strip() or doc.startswith(f"{obj.name}("):
        return  # none, or the signature dataclasses and namedtuples write as __doc__
    obj.docstring = griffe.Docstring(
        doc,
        parent=obj,
        parser=loader.docstring_parser,
        parser_options=loader.docstring_options,
    )
    if "__doc__" in obj.members:
        obj.del_member("__doc__")


# ------------------------------------------------------------------ reST -> Markdown
def rest_to_markdown(text: str, context: griffe.Object | None = None) -> str:
    """The docstring ``text`` with its reST roles, literal blocks and tables in Markdown."""
    text = _tables(text)
    text = _literal_blocks(text)
    text = _stars(text)
    return _ROLE.sub(lambda m: _role(m, context), text)


# code spans, roles, HTML, fenced blocks and list bullets: left as they are by _stars
_PROTECTED = re.compile(
    r"(``.+?``|`[^`\n]+`|<[^>\n]+>|^```.*?^```$|^[ \t]*\*(?=[ \t]))", re.S | re.M
)
# reST emphasis and strong: the opening star(s) after a space or an opening bracket and
# before a word; the closing ones after a word or punctuation and before a space
_EMPHASIS = re.compile(
    r"(?<![\w\"')\]*\\])(\*{1,2})(?=[\w(\[\"'])(.+?)(?<=[\w)\]\"'.!?])\1(?![\w*])"
)


def _stars(text: str) -> str:
    """Escape every ``*`` that is not reST emphasis: ``q* = P(x*)`` and ``"tangent"*``
    are literal stars in reST, which Python-Markdown would pair into emphasis."""
    parts = _PROTECTED.split(text)
    for k in range(0, len(parts), 2):  # the text between protected spans
        part, out, pos = parts[k], [], 0
        for m in _EMPHASIS.finditer(part):
            out += [part[pos : m.start()].replace("*", "\\*"), m.group(0)]
            pos = m.end()
        out.append(part[pos:].replace("*", "\\*"))
        parts[k] = "".join(out)
    return "".join(parts)


def _role(match: re.Match[str], context: griffe.Object | None) -> str:
    body = match["body"].strip()
    explicit = re.fullmatch(r"(?P<title>.+?)\s*<(?P<target>[^>]+)>", body)
    target = explicit["target"] if explicit else body
    target = target.lstrip("~.")
    if explicit:
        label = explicit["title"]
    elif match["tilde"]:
        label = target.rsplit(".", 1)[-1]
    else:
        label = target
    full = _resolve(target, context)
    code = f"<code>{_escape(label)}</code>"
    return f'<autoref optional identifier="{full}">{code}</autoref>'


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _resolve(target: str, context: griffe.Object | None) -> str:
    """The absolute path of ``target`` as written in ``context``'s docstring: already
    absolute, a member of the enclosing class or module, or a name the module imports."""
    if target.startswith("cone_env") or context is None:
        return target
    head, _, rest = target.partition(".")
    scope: griffe.Object | None = context
    while scope is not None:
        member = scope.members.get(head)
        if member is not None:
            base = member.target_path if member.is_alias else member.path  # type: ignore[union-attr]
            return f"{base}.{rest}" if rest else base
        scope = scope.parent
    return target


def _literal_blocks(text: str) -> str:
    """``para::`` + indented block -> ``para:`` + a fenced ``text`` block."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.rstrip().endswith("::"):
            out.append(line)
            i += 1
            continue
        stripped = line.rstrip()[:-2].rstrip()
        if stripped:
            out.append(stripped + ":")
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        indent = len(line) - len(line.lstrip())
        block: list[str] = []
        while j < len(lines) and (
            not lines[j].strip() or len(lines[j]) - len(lines[j].lstrip()) > indent
        ):
            block.append(lines[j])
            j += 1
        while block and not block[-1].strip():
            block.pop()
        if not block:
            i += 1
            continue
        pad = min(len(b) - len(b.lstrip()) for b in block if b.strip())
        out += ["", "```text", *(b[pad:] for b in block), "```", ""]
        i = j
    return "\n".join(out)


def _tables(text: str) -> str:
    """reST simple tables (``===`` borders; the header is the rows before the second
    border) as Markdown tables. A text that runs over a column boundary spans those
    columns: it is repeated in each."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        if not _BORDER.match(lines[i]):
            out.append(lines[i])
            i += 1
            continue
        borders = [i]
        j = i + 1
        while j < len(lines) and len(borders) < 3:
            if _BORDER.match(lines[j]):
                borders.append(j)
            elif not lines[j].strip():
                break
            j += 1
        if len(borders) < 3:
            out.append(lines[i])
            i += 1
            continue
        cols = [(m.start(), m.end()) for m in re.finditer(r"=+", lines[i])]
        header = _rows(lines[borders[0] + 1 : borders[1]], cols)
        body = _rows(lines[borders[1] + 1 : borders[2]], cols)
        md = ["", _md_row(header[0] if header else [""] * len(cols))]
        md.append("| " + " | ".join("---" for _ in cols) + " |")
        md += [_md_row(r) for r in body]
        out += [*md, ""]
        i = borders[2] + 1
    return "\n".join(out)


def _rows(lines: list[str], cols: list[tuple[int, int]]) -> list[list[str]]:
    rows: list[list[str]] = []
    for line in lines:
        if not line.strip():
            continue
        cells = _cells(line, cols)
        if rows and not cells[0]:  # a blank first column continues the row above
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], cells, strict=True)]
        else:
            rows.append(cells)
    return rows


def _cells(line: str, cols: list[tuple[int, int]]) -> list[str]:
    cells: list[str] = []
    k = 0
    while k < len(cols):
        span = k + 1
        # text in the gap before the next column: the cell runs on into that column
        while span < len(cols) and line[cols[span - 1][1] : cols[span][0]].strip():
            span += 1
        hi = cols[span][0] if span < len(cols) else len(line)
        cells += [line[cols[k][0] : hi].strip()] * (span - k)
        k = span
    return cells


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"
