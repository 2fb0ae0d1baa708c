"""A griffe extension for the API reference: Sphinx roles in docstrings become inline code.

The docstrings are Google style with Sphinx cross-reference roles (:func:`fit`,
:class:`~cdsp.Demonstration`, :mod:`.columns`); Markdown knows no roles, so each becomes
```fit``` (``~`` keeps the last name, as Sphinx shows it), and a paragraph's closing ``::``
(a reStructuredText literal block) becomes ``:``. An argument entry that documents several
parameters at once (``xbar_prev, xbar: the palm states``) becomes one entry per parameter, so
that griffe checks every name against the signature.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|obj|exc|const):`(~?)\.?([^`]+)`")
_LITERAL = re.compile(r"::$", re.MULTILINE)
_SECTION = re.compile(r"^(\s*)(Args|Arguments|Parameters|Attributes|Other Parameters):\s*$")
_GROUPED = re.compile(r"^(\s*)([A-Za-z_]\w*(?:,\s*[A-Za-z_]\w*)+)(\s*\([^)]*\))?:(\s.*)?$")


def _role(match: re.Match) -> str:
    short, target = match.groups()
    return f"`{target.rsplit('.', 1)[-1] if short else target}`"


def convert(text: str) -> str:
    """The docstring text with its roles as inline code and its grouped arguments split."""
    return _split_grouped(_LITERAL.sub(":", _ROLE.sub(_role, text)))


def _split_grouped(text: str) -> str:
    lines = text.splitlines()
    out: list[str] = []
    section_indent: int | None = None
    i = 0
    while i < len(lines):
        line = lines[i]
        indent = len(line) - len(line.lstrip())
        if (header := _SECTION.match(line)) is not None:
            section_indent = len(header.group(1))
        elif line.strip() and section_indent is not None and indent <= section_indent:
            section_indent = None
        grouped = _GROUPED.match(line) if section_indent is not None and indent > section_indent else None
        if grouped is None:
            out.append(line)
            i += 1
            continue
        lead, names, kind, rest = grouped.groups()
        block = [i + 1]
        while block[-1] < len(lines) and (not lines[block[-1]].strip() or
                                          len(lines[block[-1]]) - len(lines[block[-1]].lstrip()) > len(lead)):
            block.append(block[-1] + 1)
        continuation = lines[i + 1:block[-1]]
        for name in (n.strip() for n in names.split(",")):
            out.append(f"{lead}{name}{kind or ''}:{rest or ''}")
            out.extend(continuation)
        i = block[-1]
    return "\n".join(out)


class SphinxRoles(griffe.Extension):
    """Rewrite the docstring of every loaded object (see :func:`convert`)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        _rewrite(pkg)


def _rewrite(obj: griffe.Object) -> None:
    if obj.docstring is not None:
        obj.docstring.value = convert(obj.docstring.value)
    for member in obj.members.values():
        if not member.is_alias:
            _rewrite(member)
