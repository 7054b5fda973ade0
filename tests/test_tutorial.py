"""The tutorial notebook, docs/tutorial.ipynb: committed without outputs, and every cell runs.

The notebook is executed with nbclient rather than nbmake: nbmake collects ``.ipynb`` files as
tests only when pytest is pointed at them (``--nbmake docs/``), outside ``testpaths`` and the
``make test`` command line, whereas nbclient runs it from an ordinary test, so it gets the suite's
marker, its xdist scheduling and the ``tmp_path`` working directory, and the executed notebook
stays in memory (the copy in docs/ is never written)."""

from __future__ import annotations

import hashlib
import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = pathlib.Path(__file__).resolve().parents[1] / "docs" / "tutorial.ipynb"
#: Seconds any one cell may run: the longest (a GRIMGEP training) takes under a minute on an idle
#: 2-core CPU; the bound leaves room for a loaded or slower machine.
CELL_TIMEOUT = 600
#: ipykernel's own kernel: jupyter_client starts it with sys.executable (a spec whose command is
#: `python` is launched with the running interpreter), so the kernel has this test's packages.
KERNEL = "python3"


def _read() -> nbformat.NotebookNode:
    return nbformat.read(NOTEBOOK, as_version=nbformat.NO_CONVERT)


def test_committed_without_outputs():
    """Outputs hold images (MBs in git, rewritten at every run) and numbers that differ across CPUs in
    their last digits: the notebook is committed stripped, and this test executes it instead."""
    nb = _read()
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{NOTEBOOK} has no code cell"
    dirty = [
        i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count is not None)
    ]
    assert not dirty, f"{NOTEBOOK}: cells {dirty} keep outputs or an execution count; clear them before committing"
    assert not [i for i, c in enumerate(nb.cells) if c.get("attachments")], f"{NOTEBOOK}: cell attachments"
    assert "widgets" not in nb.metadata, f"{NOTEBOOK}: widget state in the notebook's metadata"


# integration: it trains (three short runs in the kernel). No xdist group: it starts no sweep, Ray
# cluster or process killer, so like the suite's other trainings it runs on whichever worker is free
# (tests/conftest.py groups only the sweep tests).
@pytest.mark.integration
def test_notebook_runs(tmp_path, monkeypatch):
    """Every cell runs without an error, from a temporary working folder; the notebook's
    temporary run folders go under ``tmp_path`` too (the kernel inherits TMPDIR)."""
    before = hashlib.sha256(NOTEBOOK.read_bytes()).hexdigest()
    nb = _read()
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name=KERNEL,
        allow_errors=False,  # the first cell that raises fails the test (CellExecutionError names it)
        resources={"metadata": {"path": str(tmp_path)}},  # the kernel's working directory
    )
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors, errors
    last = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    assert "notebook ran in" in last, f"the last cell printed {last!r}"
    assert hashlib.sha256(NOTEBOOK.read_bytes()).hexdigest() == before, f"{NOTEBOOK} was written"
