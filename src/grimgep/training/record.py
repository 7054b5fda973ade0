"""What an epoch writes to the logs, made from its typed :class:`~grimgep.training.epoch.EpochResult`.

:class:`EpochRecorder` adds the ground truth of the sampler's clusters (rendered for the logs only:
the algorithm never sees it) and names every ``metrics.csv`` column of the epoch: the one place a
column name is made. :class:`grimgep.training.logger.RunLogger` writes what it returns.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.imgep.samplers import EpochReport
from grimgep.training import columns as C
from grimgep.training import episode_video as ev
from grimgep.training.collect import outcome_columns
from grimgep.training.epoch import EpochResult, PhaseTimes
from grimgep.training.ground_truth import composition
from grimgep.training.logger import EpochLog
from grimgep.training.parts import RunParts
from grimgep.training.tensorboard import EVAL_FRAMES

#: Stored states whose ground truth feeds the per-cluster composition and quality log.
COMPOSITION_SAMPLE = 2000
#: Salt of the logger's sample keys (:func:`sample_keys`): the logs never draw from the run's
#: generator, so what is logged cannot change what is trained.
LOG_STREAM = 0x106
#: The clusters' quality figures (``StoredGroundTruth.cluster_record``'s ``quality``) as columns.
QUALITY_COLUMNS = {"tv_isolation": C.TV_ISOLATION, "room_purity": C.ROOM_PURITY, "tv_clusters": C.TV_CLUSTERS}


def splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's output function on uint64 ``x`` (n,), elementwise (arithmetic modulo 2**64): a
    bijection that scatters consecutive integers over [0, 2**64)."""
    z = np.atleast_1d(np.asarray(x, np.uint64)) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def sample_keys(seed: int, state_ids: np.ndarray) -> np.ndarray:
    """(n,) uint64 key of each stored state, from the run's seed and the state's identity (n,) alone."""
    salt = splitmix64(np.uint64(seed % 2**64) ^ splitmix64(LOG_STREAM))  # (1,)
    return splitmix64(np.asarray(state_ids, np.uint64) ^ salt)


def composition_sample(buffer, seed: int, size: int = COMPOSITION_SAMPLE) -> np.ndarray:
    """Flat indices (at most ``size``,) sorted: the stored goal candidates of the ``size`` smallest
    keys (every candidate while there are no more).

    Keys are i.i.d. in the states, so each epoch's sample is a uniform ``size``-subset of the
    candidates, as a fresh draw would be; and a state keeps its key while it is stored, so the
    sample changes only where the ring replaced states (about ``size`` x 510 / 100,000 = 10 of
    2,000 an epoch at `horizon-3d`'s design, against ~400 not yet rendered in a fresh draw): few
    states need rendering. A resumed run draws the same sample (no state but the buffer's).
    """
    cand = np.flatnonzero(buffer.goal_candidates[: buffer.n_states])  # (Nc,)
    if len(cand) <= size:
        return cand
    S = buffer.T + 1
    ids = buffer.episode_ids()[cand // S] * S + cand % S  # (Nc,) identity across the ring's overwrites
    pick = np.argpartition(sample_keys(seed, ids), size - 1)[:size]
    return np.sort(cand[pick])


class EpochRecorder:
    """Turns an epoch's result into its log: the metrics row, the clusters line, the TensorBoard frames.

    It reads the run's sampler, buffer and ground truth through ``parts`` (their one owner);
    ``goal_names``: the category and label names of goals when a probe, not the stored ground
    truth, gives them (``(categories, label_names)``); ``tensorboard``: keep the evaluation's first
    frames for it.
    """

    def __init__(
        self,
        seed: int,
        parts: RunParts,
        states_per_episode: int,
        test_sets: list[str],
        evaluates: bool,
        goal_names: tuple[tuple[str, ...], tuple[str, ...]] | None = None,
        tensorboard: bool = False,
    ):
        self.seed, self.parts = seed, parts
        self.states_per_episode, self.test_sets, self.evaluates = states_per_episode, test_sets, evaluates
        if goal_names is None and parts.truth is not None:
            goal_names = (parts.truth.categories, parts.truth.label_names)
        self.goal_names, self.tensorboard = goal_names, tensorboard

    def cluster_truth(self, report: EpochReport) -> dict[str, float]:
        """Ground truth of the sampler's clusters on the :func:`composition_sample` of the stored goal
        candidates: added to the report's record; returns the quality columns."""
        if self.parts.truth is None or report.record is None:
            return {}
        sample = composition_sample(self.parts.buffer, self.seed)
        labelled = self.parts.sampler.cluster_labels(sample)
        if labelled is None:
            return {}
        clusters, K = labelled
        gt = self.parts.truth.cluster_record(sample, clusters, K)
        candidates = np.flatnonzero(self.parts.buffer.goal_candidates[: self.parts.buffer.n_states])  # (Nc,)
        rooms = self.parts.truth.rooms_now(candidates)  # (Nc,) None: rooms cost a render, the sample's only
        if rooms is not None:
            every, _ = self.parts.sampler.cluster_labels(candidates)
            counts = composition(every, rooms, K, len(self.parts.truth.room_names))  # (K, R)
            gt["room_counts"] = counts.astype(np.int64).tolist()
        if isinstance(report.record, ClusterRecord):  # GRIMGEP's record, extended by type
            report.record = report.record.with_ground_truth(list(self.parts.truth.categories), gt)
        else:  # a dict of a sampler's own
            report.record.update(gt)
        quality = gt.get("quality", {})
        return {c.name(): quality.get(k, float("nan")) for k, c in QUALITY_COLUMNS.items()}

    def record(self, r: EpochResult) -> EpochLog:
        """The epoch's log: the ground truth of its clusters first (timed as ``time_log``), then its row."""
        t0 = time.perf_counter()
        quality = self.cluster_truth(r.report)
        times = dataclasses.replace(r.times, log=time.perf_counter() - t0)
        tests = {name: float(t.success.mean()) for name, t in r.tests.items()}  # test set -> mean score
        row = self.row(r, quality, times, tests)
        frames, videos = {}, {}
        if self.tensorboard:
            frames = {name: (t.goal_images[:EVAL_FRAMES], t.final_images[:EVAL_FRAMES]) for name, t in r.tests.items()}
            videos = {  # --tb-videos: the kept episodes, side by side, one video per test set
                name: ev.grid_frames([ev.video_frames(c) for c in ev.test_clips(t)])
                for name, t in r.tests.items()
                if t.episodes is not None
            }
        record = r.report.record
        if isinstance(record, ClusterRecord) and record.categories is None:  # no ground truth: none named
            record = dataclasses.replace(record, categories=[])
        return EpochLog(row, record, r.collected.goal_images, frames, times, tests, videos)

    def row(
        self, r: EpochResult, quality: dict[str, float], times: PhaseTimes, test: dict[str, float]
    ) -> dict[str, float]:
        """The epoch's ``metrics.csv`` row, column by column (:mod:`grimgep.training.columns`;
        ``wall_time`` is the logger's); ``test``: each evaluated test set's mean score. A sampler's
        metric named as a loop column is refused."""
        row: dict[str, float] = {C.EPOCH.name(): r.epoch, C.ENV_STEPS.name(): r.env_steps}
        if self.evaluates:
            for k, name in enumerate(self.test_sets):
                v = test.get(name, float("nan"))
                if k == 0:
                    row[C.TEST_SUCCESS.name()] = v
                row[C.TEST.name(set=name)] = v
        row.update(self.goal_columns(r))
        row.update({C.VAE.name(stat=k): v for k, v in r.vae_stats.items()})
        for attr, column in C.SAC_COLUMNS.items():
            row[column.name()] = getattr(r.sac_stats, attr) if r.sac_stats else float("nan")
        C.check_sampler_metrics(r.report.metrics, type(self.parts.sampler).__name__)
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
                out[C.GOAL_FRAC.name(category=c)] = float(np.mean(got.goal_categories == i))  # exclusive: one per goal
            for i, c in enumerate(label_names):
                out[C.GOAL_SHARE.name(label=c)] = float(np.mean(got.goal_labels[:, i]))  # every label the goal shows
        if got.goal_rooms is not None:
            for i, room in enumerate(self.parts.truth.room_names):
                out[C.GOAL_ROOM.name(room=room)] = float(np.mean(got.goal_rooms == i))  # where the goal's agent stands
        if self.parts.truth is not None:  # where the agent went: stored states and episodes outside the start room
            out.update(self.parts.truth.where_stored(self.states_per_episode, got.flat_idx))
            if got.goal_rooms is not None:  # and whether an episode left it, by where its goal lies
                out.update(self.parts.truth.left_by_goal(self.states_per_episode, got.flat_idx, got.goal_rooms))
        return out


__all__ = ["COMPOSITION_SAMPLE", "LOG_STREAM", "EpochRecorder", "composition_sample", "sample_keys", "splitmix64"]
