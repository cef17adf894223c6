"""mkdocs hook: docstrings cite code with reST roles (:class:`X`, :func:`f`), which
Markdown renders as the role's name beside the code; keep only the code."""

import re

_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|obj|exc):\s*(?=<code)")


def on_page_content(html, page, config, files):
    return _ROLE.sub("", html)
