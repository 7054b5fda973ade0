"""What an epoch writes to the logs, made from its typed :class:`~grimgep.training.epoch.EpochResult`.

:class:`EpochRecorder` adds the ground truth of the sampler's clusters (rendered for the logs only:
the algorithm never sees it) and names every ``metrics.csv`` column of the epoch: the one place a
column name is made. :class:`grimgep.training.logger.RunLogger` writes what it returns.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from grimgep.imgep.samplers import EpochReport, GoalSampler
from grimgep.training.collect import outcome_columns
from grimgep.training.epoch import EpochResult, PhaseTimes
from grimgep.training.ground_truth import StoredGroundTruth
from grimgep.training.logger import EpochLog
from grimgep.training.tensorboard import EVAL_FRAMES

#: Stored states whose ground truth feeds the per-cluster composition and quality log.
COMPOSITION_SAMPLE = 2000
#: Third word of the logger's own generator seed ``[seed, epoch, LOG_STREAM]``: the logs never draw
#: from the run's generator, so what is logged cannot change what is trained.
LOG_STREAM = 0x106
#: SAC's statistics as ``metrics.csv`` columns.
SAC_COLUMNS = {
    "q_loss": "q_loss",
    "policy_loss": "policy_loss",
    "alpha": "entropy_coef",
    "entropy": "entropy",
    "q_mean": "q_mean",
}


class EpochRecorder:
    """Turns an epoch's result into its log: the metrics row, the clusters line, the TensorBoard frames.

    ``goal_names``: the category and label names of goals when a probe, not the stored ground
    truth, gives them (``(categories, label_names)``); ``tensorboard``: keep the evaluation's first
    frames for it.
    """

    def __init__(
        self,
        seed: int,
        sampler: GoalSampler,
        buffer,
        truth: StoredGroundTruth | None,
        states_per_episode: int,
        test_sets: list[str],
        evaluates: bool,
        goal_names: tuple[tuple[str, ...], tuple[str, ...]] | None = None,
        tensorboard: bool = False,
    ):
        self.seed, self.sampler, self.buffer, self.truth = seed, sampler, buffer, truth
        self.states_per_episode, self.test_sets, self.evaluates = states_per_episode, test_sets, evaluates
        if goal_names is None and truth is not None:
            goal_names = (truth.categories, truth.label_names)
        self.goal_names, self.tensorboard = goal_names, tensorboard

    def log_rng(self, epoch: int) -> np.random.Generator:
        """The logger's generator for epoch ``epoch``: its own stream, never the run's (resumable
        without state: it depends on the seed and the epoch alone)."""
        return np.random.default_rng([self.seed, epoch, LOG_STREAM])

    def cluster_truth(self, report: EpochReport, epoch: int) -> dict[str, float]:
        """Ground truth of the sampler's clusters on at most ``COMPOSITION_SAMPLE`` goal candidates
        drawn by the logger's own generator: added to the report's record; returns the quality columns."""
        if self.truth is None or report.record is None:
            return {}
        cand = np.flatnonzero(self.buffer.goal_candidates[: self.buffer.n_states])
        pick = self.log_rng(epoch).choice(len(cand), min(len(cand), COMPOSITION_SAMPLE), replace=False)
        sample = cand[np.sort(pick)]
        labelled = self.sampler.cluster_labels(sample)
        if labelled is None:
            return {}
        clusters, K = labelled
        gt = self.truth.cluster_record(sample, clusters, K)
        report.record.update(gt)
        return {
            f"grim_{k}": gt["quality"][k] if "quality" in gt else float("nan")
            for k in ("tv_isolation", "room_purity", "tv_clusters")
        }

    def record(self, r: EpochResult) -> EpochLog:
        """The epoch's log: the ground truth of its clusters first (timed as ``time_log``), then its row."""
        t0 = time.perf_counter()
        quality = self.cluster_truth(r.report, r.epoch)
        times = dataclasses.replace(r.times, log=time.perf_counter() - t0)
        row = self.row(r, quality, times)
        frames = {}
        if self.tensorboard:
            frames = {name: (t.goal_images[:EVAL_FRAMES], t.final_images[:EVAL_FRAMES]) for name, t in r.tests.items()}
        return EpochLog(row, r.report.record, r.collected.goal_images, frames)

    def row(self, r: EpochResult, quality: dict[str, float], times: PhaseTimes) -> dict[str, float]:
        """The epoch's ``metrics.csv`` row, column by column (``wall_time`` is the logger's)."""
        row: dict[str, float] = {"epoch": r.epoch, "env_steps": r.env_steps}
        test = {name: float(t.success.mean()) for name, t in r.tests.items()}
        if self.evaluates:
            for k, name in enumerate(self.test_sets):
                v = test.get(name, float("nan"))
                if k == 0:
                    row["test_success"] = v
                row[f"test_{name}"] = v
        row.update(self.goal_columns(r))
        row.update({f"vae_{k}": v for k, v in r.vae_stats.items()})
        for attr, column in SAC_COLUMNS.items():
            row[column] = getattr(r.sac_stats, attr) if r.sac_stats else float("nan")
        row.update(r.report.metrics)
        row.update(quality)
        for t in r.tests.values():
            row.update(outcome_columns(t))
        row.update(times.columns())
        return row

    def goal_columns(self, r: EpochResult) -> dict[str, float]:
        """What the epoch's goals show (ground truth) and where the agent went."""
        got, out = r.collected, {}
        if got.goal_categories is not None:
            categories, label_names = self.goal_names
            for i, c in enumerate(categories):
                out[f"goal_frac_{c}"] = float(np.mean(got.goal_categories == i))  # exclusive: one per goal
            for i, c in enumerate(label_names):
                out[f"goal_share_{c}"] = float(np.mean(got.goal_labels[:, i]))  # every label the goal shows
        if got.goal_rooms is not None:
            for i, room in enumerate(self.truth.room_names):
                out[f"goal_room_{room}"] = float(np.mean(got.goal_rooms == i))  # where the goal's agent stands
        if self.truth is not None:  # where the agent went: stored states and episodes outside the start room
            out.update(self.truth.where_stored(self.states_per_episode, got.flat_idx))
        return out


__all__ = ["COMPOSITION_SAMPLE", "LOG_STREAM", "EpochRecorder"]
