"""The suite runs on two pytest-xdist workers (``make test``: ``-n 2 --dist loadgroup``). Tests
that start sweeps (Ray clusters, local pools, killed drivers and workers) form one group, run one
after another on one worker, so two Ray clusters or two process-killing tests never overlap;
every other test goes to whichever worker is free."""

from __future__ import annotations

import pytest

#: Modules whose tests start sweeps: one xdist group, run serially.
SWEEP_MODULES = {"test_sweep", "test_archive", "test_docs_extending"}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.module is not None and item.module.__name__ in SWEEP_MODULES:
            item.add_marker(pytest.mark.xdist_group("sweeps"))
