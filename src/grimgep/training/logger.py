"""One logger for a run's epochs: an :class:`EpochLog` in, every output written.

The outputs are the run folder's ``metrics.csv`` (a row per epoch), ``clusters.jsonl`` (a line
per epoch of a sampler with clusters) and, with ``--tensorboard``, TensorBoard events of the
same values. The Trainer hands each finished epoch to :meth:`RunLogger.write` and never writes a
log file itself.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.training import runs
from grimgep.training.epoch import PhaseTimes
from grimgep.training.tensorboard import TensorBoardLog


@dataclasses.dataclass
class EpochLog:
    """What one epoch writes: its ``metrics.csv`` row and, for samplers with clusters, its
    ``clusters.jsonl`` line (without the epoch and category names :class:`RunLogger` adds)."""

    row: dict
    clusters: ClusterRecord | dict | None
    """GRIMGEP's :class:`~grimgep.grim.records.ClusterRecord`, or a sampler's own dict (None: no line)."""
    goal_images: np.ndarray | None = None
    """(n, H, W, 3) uint8: the epoch's exploration goals (for the TensorBoard log)."""
    eval_frames: dict[str, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)
    """Test set -> (goal images, final frames) of its first goals, at evaluation epochs."""
    times: PhaseTimes | None = None
    """The seconds of each phase, the log's own included (the ETA's input; the row's ``time_*``)."""
    tests: dict[str, float] = dataclasses.field(default_factory=dict)
    """Test set -> mean success, at evaluation epochs (the progress bar's; the row's ``test_*``)."""
    eval_videos: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    """Test set -> (F, H, W, 3) uint8: its first episodes side by side (``--tb-videos``), at evaluation epochs."""


class RunLogger:
    """Writes each epoch's :class:`EpochLog` to ``metrics.csv``, ``clusters.jsonl`` and TensorBoard.

    Made when a run (re)starts, after ``epochs_done`` epochs: the rows and lines of later epochs
    (work after the last checkpoint, lost in a crash) are dropped first.
    """

    def __init__(self, run_dir: pathlib.Path, epochs_done: int, categories: list[str], tensorboard: bool):
        self.metrics = runs.MetricsWriter(run_dir / runs.METRICS)
        self.clusters = runs.JsonLog(run_dir / runs.CLUSTERS)
        self.metrics.truncate_after(epochs_done)  # a run restarted before its first checkpoint: all
        self.clusters.truncate_after(epochs_done)
        self.categories = categories
        self.tb = TensorBoardLog(run_dir, epochs_done + 1) if tensorboard else None

    def write(self, epoch: int, log: EpochLog, wall: float) -> dict:
        """Write epoch ``epoch``'s log, its row led by ``epoch``, ``env_steps`` and ``wall_time``
        (seconds since the run began, every session's); returns that row."""
        rest = {k: v for k, v in log.row.items() if k not in ("epoch", "env_steps")}
        row = {"epoch": log.row["epoch"], "env_steps": log.row["env_steps"], "wall_time": wall, **rest}
        self.metrics.write(row)
        record = log.clusters
        if isinstance(record, ClusterRecord):  # GRIMGEP's: typed, its epoch and categories set
            self.clusters.write(record.to_json())
        elif record is not None:  # a dict of a sampler's own
            self.clusters.write({"epoch": row["epoch"], "categories": self.categories, **record})
        if self.tb is not None:
            probs = record.probs if isinstance(record, ClusterRecord) else (record or {}).get("probs")
            self.tb.epoch(epoch, row, log.goal_images, log.eval_frames, probs, log.eval_videos)
        return row

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
            self.tb = None

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["EpochLog", "RunLogger"]
