"""The metrics columns, defined once (grimgep.training.columns): their names by hand, and a sampler
that reports a loop column's name is refused."""

from __future__ import annotations

import pytest
from fake_envs import dotworld
from test_loop import UniformGoals, loop_config

from grimgep.imgep.samplers import EpochReport
from grimgep.training import columns as C
from grimgep.training import runs
from grimgep.training.lifecycle import train


def test_column_names_and_parts_by_hand() -> None:
    assert C.GOAL_ROOM.name(room="office") == "goal_room_office" and C.GOAL_ROOM.prefix == "goal_room_"
    assert C.GOAL_ROOM.parts("goal_room_tv_room") == {"room": "tv_room"}
    assert C.EVAL_ROOM.parts("eval_objects_room_gallery") == {"set": "objects", "room": "gallery"}
    assert C.EVAL_ROOM.matches("eval_objects_room_gallery") and not C.EVAL_ROOM.matches("eval_objects_distance")
    assert C.TEST.of(["epoch", "test_success", "test_object", "q_loss"]) == ["test_success", "test_object"]
    assert C.loop_column("time_sac") is C.TIME and C.loop_column("grim_n_clusters") is None
    assert C.is_timing("wall_time") and C.is_timing("time_log") and not C.is_timing("test_success")
    with pytest.raises(ValueError, match="'epoch' is not a goal_room_"):
        C.GOAL_ROOM.parts("epoch")
    table = C.markdown_table()
    assert table.count("\n| `") == len(C.LOOP_COLUMNS) and "| `goal_room_{room}` |" in table


def test_a_sampler_metric_named_as_a_loop_column_is_refused() -> None:
    C.check_sampler_metrics({"grim_n_clusters": 3, "uniform_seen": 1}, "Mine")  # its own names: fine
    with pytest.raises(ValueError, match=r"'test_success' \(the loop's test_success\), 'time_sac'"):
        C.check_sampler_metrics({"test_success": 1.0, "time_sac": 0.0, "mine": 2}, "Mine")


class Overwriting(UniformGoals):
    """A sampler whose metrics would overwrite the loop's test score."""

    def end_epoch(self, outcome):
        super().end_epoch(outcome)
        return EpochReport({"test_success": 1.0})


@pytest.mark.integration
def test_a_run_whose_sampler_would_overwrite_a_loop_column_stops_and_says_so(tmp_path) -> None:
    with pytest.raises(ValueError, match="metrics named as the training loop's columns: 'test_success'"):
        train(loop_config(), tmp_path / "run", env=dotworld, sampler=lambda ctx: Overwriting(ctx.space), progress=False)
    assert not (tmp_path / "run").exists()  # a new run that failed before its first checkpoint leaves nothing


@pytest.mark.integration
def test_every_column_a_run_writes_is_defined_once(tmp_path) -> None:
    """A tiny GRIMGEP run on PlaygroundRGB: each column of its metrics.csv is a loop column or GRIMGEP's own."""
    from grimgep.training import config

    cfg = config.tiny()
    cfg.sampler.name, cfg.epochs = "grim-countbased", 2
    train(cfg, tmp_path / "r", progress=False)
    header = list(runs.read_metrics(tmp_path / "r" / runs.METRICS)[0])
    undefined = [c for c in header if C.loop_column(c) is None and not c.startswith("grim_")]
    assert undefined == []
    assert {C.loop_column(c).pattern for c in header if C.loop_column(c)} >= {
        "test_{set}",
        "goal_room_{room}",
        "time_{phase}",
    }
