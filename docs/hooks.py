"""MkDocs hook: the docstrings' Sphinx cross-reference roles read as plain code.

The docstrings write ``:func:`geodesic``` and ``:class:`~torchmanifold.planning.Foo```; Markdown
renders them as ``:func:<code>geodesic</code>``. This drops the role and, for a ``~`` target,
keeps the last name only, as Sphinx would show it.
"""
from __future__ import annotations

import re

_ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|exc|obj|py:\w+):<code>(~?)([^<]*)</code>")


def _plain(match: re.Match) -> str:
    tilde, target = match.groups()
    return f"<code>{target.rsplit('.', 1)[-1] if tilde else target}</code>"


def on_page_content(html, page, config, files):
    """Replace ``:role:<code>target</code>`` with ``<code>target</code>``."""
    return _ROLE.sub(_plain, html)
