"""docs/horizon/wall_time.py: the experiment's stretches and their sum, on a hand-built log."""

from __future__ import annotations

import datetime as dt
import importlib.util
import pathlib
import sys

import pytest

PATH = pathlib.Path(__file__).parents[1] / "docs" / "horizon" / "wall_time.py"
spec = importlib.util.spec_from_file_location("wall_time", PATH)
wall_time = sys.modules["wall_time"] = importlib.util.module_from_spec(spec)  # dataclasses look it up
spec.loader.exec_module(wall_time)

LOG = """\
2026-12-18T08:00:00Z start abc abc a:0 b:0 | Some CPU
2026-12-18T08:30:00Z stretch ended with its session: a:0 at epoch 9 (checkpoint 0)
2026-12-18T09:00:00Z start abc abc a:0 b:0 | Some CPU
2026-12-18T10:00:00Z end a seed0
2026-12-18T11:15:00Z sweep exit 0
2026-12-18T12:00:00Z start abc abc b:1 | Some CPU
"""


def test_stretches_by_hand() -> None:
    s = wall_time.stretches(LOG.splitlines())
    assert [x.runs for x in s] == ["a:0 b:0", "a:0 b:0", "b:1"]
    assert [x.seconds() for x in s] == [1800.0, 8100.0, 0.0]  # an `end` line ends no stretch; the open one: 0
    now = dt.datetime(2026, 12, 18, 12, 20, tzinfo=dt.UTC)
    assert s[2].end is None and s[2].seconds(now) == 1200.0
    assert wall_time.hours(1800 + 8100) == "2 h 45 min"


def test_a_start_inside_an_open_stretch_is_refused() -> None:
    lines = LOG.splitlines()[:1] + ["2026-12-18T09:00:00Z start abc abc a:0 | Some CPU"]
    with pytest.raises(ValueError, match="line 2: a start inside the stretch of 2026-12-18T08:00:00Z"):
        wall_time.stretches(lines)


def test_the_experiment_log_parses() -> None:
    """The committed log: every stretch closed but maybe the last, each of positive length."""
    s = wall_time.stretches(wall_time.LOG.read_text().splitlines())
    assert s and all(x.end is not None and x.seconds() > 0 for x in s[:-1])
