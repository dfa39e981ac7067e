"""Sphinx configuration of the warp-pcisph documentation (Markdown through myst-parser).

Build: ``sphinx-build -W docs docs/_build`` from the repository root.
"""

import importlib
import os
import re
import sys
import unicodedata

# The package from this checkout (an editable install finds it too); importing it is cheap:
# everything but the version and the error classes loads on first use, Warp included.
sys.path.insert(0, os.path.abspath(".."))
warp_pcisph = importlib.import_module("warp_pcisph")

project = "warp-pcisph"
author = "the warp-pcisph authors"
copyright = "the warp-pcisph authors"
release = warp_pcisph.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# Google-style docstrings (Args:, Returns:, Attributes:).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"

html_theme = "alabaster"
html_title = f"warp-pcisph {release}"


# --- Docstrings -------------------------------------------------------------------------------
# The package's docstrings are plain text with reStructuredText inline literals, and they write
# absolute values as |g| and |x_ib| (the boundary models' formulas). reST reads |...| as a
# substitution reference (an error: "Undefined substitution referenced"), and an inline literal
# followed directly by a letter or digit (``f``²) as one without an end-string. Rather than
# silencing those warnings,
# this hook makes the docstrings render as written: every "|" outside inline literals and
# literal blocks is escaped, and an escaped space is put after an inline literal that is
# followed by something other than whitespace or punctuation.

_INLINE_LITERAL = re.compile(r"(``[^`]+?``)")


def _ends_literal(char: str) -> bool:
    return char.isspace() or char in "\\/" or unicodedata.category(char).startswith("P")


def _plain_text_docstring(app, what, name, obj, options, lines):
    # the indentation of the paragraph that opened a literal block (::), while in one
    block_indent = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if block_indent is not None:
            if not stripped or indent > block_indent:
                continue
            block_indent = None
        parts = _INLINE_LITERAL.split(line)
        for k in range(0, len(parts), 2):
            parts[k] = parts[k].replace("|", r"\|")
            if k and parts[k] and not _ends_literal(parts[k][0]):
                parts[k] = "\\ " + parts[k]
        lines[i] = "".join(parts)
        if stripped.endswith("::"):
            block_indent = indent


# Docstrings cross-reference each other by the module a name is defined in
# (:class:`~warp_pcisph.sim.settle.SettleConfig`); this reference documents the public names
# of the top-level package (warp_pcisph.SettleConfig). A reference that does not resolve is
# retried as the public name: from the first public name in its dotted path on, or, for a
# bare name, under the package.


def _public_target(target: str) -> str | None:
    parts = target.split(".")
    if parts[0] == "warp_pcisph":
        for i, part in enumerate(parts[1:], start=1):
            if part in warp_pcisph.__all__:
                return ".".join(["warp_pcisph", *parts[i:]])
        return None
    if parts[0] in warp_pcisph.__all__:
        return "warp_pcisph." + target
    return None


def _resolve_public_name(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    target = _public_target(node.get("reftarget", ""))
    if target is None or target == node.get("reftarget"):
        return None
    domain = env.get_domain("py")
    return domain.resolve_xref(
        env,
        node.get("refdoc"),
        app.builder,
        node.get("reftype"),
        target,
        node,
        contnode,
    )


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text_docstring)
    app.connect("missing-reference", _resolve_public_name)
