"""Slow learning checks (``make test-slow``): minutes of training on this CPU."""

import time

import pytest

from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train


@pytest.mark.slow
def test_onlinerig_quick_learns_start_room_goals(tmp_path):
    """`onlinerig` with the `quick` config reaches >= 0.7 on the Start-room test set in 30 min."""
    cfg = config_mod.quick()
    cfg.test_sets = ("start",)
    t0 = time.perf_counter()
    train(cfg, tmp_path / "run", progress=False)
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    curve = [(int(r["epoch"]), float(r["wall_time"]), float(r["test_start"])) for r in rows if r["test_start"]]
    print("epoch, wall s, start-room success:", curve)
    within = [s for _, wall, s in curve if wall <= 30 * 60]
    assert max(within) >= 0.7, curve
    assert time.perf_counter() - t0 < 40 * 60
