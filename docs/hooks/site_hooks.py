"""mkdocs hooks of the site.

* ``<!-- grimgep-help: CMD -->`` in a page becomes the output of ``grimgep CMD --help``
  (``<!-- grimgep-help: -->`` the top-level usage), so the CLI reference is generated from the
  commands' own help and cannot drift from them;
* ``<!-- grimgep-columns -->`` becomes the table of ``metrics.csv`` columns
  (:func:`grimgep.training.columns.markdown_table`), from their one definition;
* Sphinx roles left in rendered docstrings are tidied (:func:`on_page_content`)."""

from __future__ import annotations

import contextlib
import io
import os
import re

MARKER = re.compile(r"<!-- grimgep-help:\s*([a-z-]*)\s*-->")
#: ``<!-- grimgep-columns -->``: the table of ``metrics.csv`` columns, from their one definition.
COLUMNS = "<!-- grimgep-columns -->"
WIDTH = "100"


def command_help(command: str) -> str:
    """What ``grimgep COMMAND --help`` prints (``command=""``: the list of commands)."""
    os.environ["COLUMNS"] = WIDTH  # rich (tyro's help) and argparse wrap at this width
    os.environ["NO_COLOR"] = "1"
    from grimgep import cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        try:
            cli.main([command, "--help"] if command else ["--help"])
        except SystemExit as e:
            if e.code not in (0, None):
                raise RuntimeError(f"grimgep {command} --help exited with {e.code}") from None
    text = out.getvalue().rstrip()
    if not text:
        raise RuntimeError(f"grimgep {command} --help printed nothing")
    return text


def on_page_markdown(markdown: str, page, config, files) -> str:
    def block(m: re.Match) -> str:
        return "```text\n" + command_help(m.group(1)) + "\n```"

    if COLUMNS in markdown:
        from grimgep.training import columns

        markdown = markdown.replace(COLUMNS, columns.markdown_table())
    return MARKER.sub(block, markdown)


#: Sphinx roles in the docstrings (``:class:`~a.b.C```): mkdocstrings renders the backticked part as
#: code and leaves the role's name in front; drop the name, and a ``~`` keeps the last component.
ROLE = re.compile(r":(?:py:)?(?:class|func|meth|attr|data|mod|exc|obj|const):(?=<code)")
TILDE = re.compile(r"<code>~([\w.]+)</code>")


def on_page_content(html: str, page, config, files) -> str:
    html = ROLE.sub("", html)
    return TILDE.sub(lambda m: "<code>" + m.group(1).rsplit(".", 1)[-1] + "</code>", html)
