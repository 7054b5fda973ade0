"""The suite runs on two pytest-xdist workers (``make test``: ``-n 2 --dist loadgroup``). Tests
that start sweeps (Ray clusters, local pools, killed drivers and workers) form one group, run one
after another on one worker, so two Ray clusters or two process-killing tests never overlap;
every other test goes to whichever worker is free."""

from __future__ import annotations

import os

import pytest

# One OpenMP thread per process, set before any test imports torch, and inherited by every process
# a test starts (CLI runs, local sweep workers; Ray sets its own). Two workers on two cores
# already use every core: a second thread each only makes OpenMP's barriers wait for threads
# the other processes have descheduled (docs/development.md gives the measured cost).
os.environ.setdefault("OMP_NUM_THREADS", "1")

#: Modules whose tests start sweeps: one xdist group, run serially.
SWEEP_MODULES = {"test_sweep", "test_archive", "test_docs_extending"}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.module is not None and item.module.__name__ in SWEEP_MODULES:
            item.add_marker(pytest.mark.xdist_group("sweeps"))
