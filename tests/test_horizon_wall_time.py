"""docs/horizon/wall_time.py: the experiment's stretches and their sum, on a hand-built log."""

from __future__ import annotations

import datetime as dt
import importlib.util
import os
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


def test_a_stretch_left_open_is_closed_at_its_runs_last_row_or_at_the_last_commit(tmp_path) -> None:
    lines = LOG.splitlines()  # its last stretch (12:00, b:1) is open
    commit = dt.datetime(2026, 12, 18, 15, 0, 1, tzinfo=dt.UTC)
    row = dt.datetime(2026, 12, 18, 14, 50, 7, tzinfo=dt.UTC)
    line = wall_time.closing_line(lines, row, commit)
    assert line.startswith("2026-12-18T14:50:07Z stretch ended with its session") and "b:1; resumed" in line
    s = wall_time.stretches([*lines, line])
    assert s[-1].end == row and s[-1].seconds() == 2 * 3600 + 50 * 60 + 7
    gone = wall_time.closing_line(lines, None, commit)  # no sweep folder left: the machine did not live on
    assert gone.startswith("2026-12-18T15:00:01Z stretch ended with its session, and the machine did not outlive it")
    assert "b:1 start again from epoch 0" in gone
    early = dt.datetime(2026, 12, 18, 11, 0, tzinfo=dt.UTC)  # a row older than the stretch is not one of its rows
    assert wall_time.closing_line(lines, early, commit) == gone
    assert wall_time.closing_line(lines[:-1], row, commit) is None  # nothing open
    # the newest metrics.csv of the sweep folders
    assert wall_time.last_write(tmp_path / "gone") is None
    for name, t in (("sweep-a/a/seed0", 1000), ("sweep-b/b/seed1", 3000), ("sweep-b/b/seed2", 2000)):
        (tmp_path / name).mkdir(parents=True)
        (tmp_path / name / "metrics.csv").write_text("epoch\n")
        os.utime(tmp_path / name / "metrics.csv", (t, t))
    assert wall_time.last_write(tmp_path) == dt.datetime.fromtimestamp(3000, dt.UTC)
