"""RunLogger: one typed epoch log in, metrics.csv and clusters.jsonl out, later epochs dropped on restart."""

from __future__ import annotations

import json

from grimgep.training import runs
from grimgep.training.logger import EpochLog, RunLogger


def epoch_log(epoch: int, clusters: bool = True) -> EpochLog:
    row = {"epoch": epoch, "env_steps": 10 * epoch, "test_success": 0.5 * epoch, "time_sac": 1.0}
    return EpochLog(row, {"probs": [0.25, 0.75], "sizes": [3, 1]} if clusters else None)


def test_an_epoch_log_becomes_a_row_and_a_line(tmp_path):
    with RunLogger(tmp_path, 0, ["a", "b"], tensorboard=False) as log:
        given = epoch_log(1)
        row = log.write(1, given, wall=12.5)
        log.write(2, epoch_log(2), wall=20.0)
    assert list(row) == ["epoch", "env_steps", "wall_time", "test_success", "time_sac"]
    assert given.row == epoch_log(1).row  # the caller's log is left as it was
    rows = runs.read_metrics(tmp_path / runs.METRICS)
    assert [(r["epoch"], r["env_steps"], r["wall_time"], r["test_success"]) for r in rows] == [
        ("1", "10", "12.5", "0.5"),
        ("2", "20", "20.0", "1.0"),
    ]
    lines = [json.loads(x) for x in (tmp_path / runs.CLUSTERS).read_text().splitlines()]
    assert lines[0] == {"epoch": 1, "categories": ["a", "b"], "probs": [0.25, 0.75], "sizes": [3, 1]}
    assert [x["epoch"] for x in lines] == [1, 2]


def test_a_restart_drops_the_epochs_after_the_checkpoint(tmp_path):
    with RunLogger(tmp_path, 0, [], tensorboard=False) as log:
        for e in (1, 2, 3):
            log.write(e, epoch_log(e), wall=float(e))
    with RunLogger(tmp_path, 2, [], tensorboard=False) as log:  # the checkpoint was after epoch 2
        assert [r["epoch"] for r in runs.read_metrics(tmp_path / runs.METRICS)] == ["1", "2"]
        log.write(3, epoch_log(3, clusters=False), wall=3.5)
    assert [r["wall_time"] for r in runs.read_metrics(tmp_path / runs.METRICS)] == ["1.0", "2.0", "3.5"]
    assert [json.loads(x)["epoch"] for x in (tmp_path / runs.CLUSTERS).read_text().splitlines()] == [1, 2]
