"""One epoch of the IMGEP loop (the paper's Algorithm 2), phase by phase, over a run's parts.

warm-up random rollouts (the start of epoch 1) -> per epoch: sample goals, roll out the
goal-conditioned policy in a vector of envs (one policy forward per step for all of them), store,
train the reward VAE, refresh cached latents and sampler priorities, train SAC with HER, the
sampler's own update (GRIMGEP: clustering, ALP, bandit), evaluate. :meth:`EpochPhases.run_phases`
runs them in that order and returns the epoch's :class:`EpochResult`; what is logged of it is
:mod:`grimgep.training.record`'s, the loop around it :class:`grimgep.training.loop.Trainer`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch
from tqdm import tqdm

from grimgep.grim.records import ClusterRecord
from grimgep.imgep.buffer import HERBatch
from grimgep.imgep.sac import SACBatch, SACStats
from grimgep.imgep.samplers import EpochOutcome, EpochReport, RefreshContext
from grimgep.perf import Laps, torch_dtype
from grimgep.training import columns as C
from grimgep.training.collect import Episodes, TestSetResult
from grimgep.training.parts import RunParts
from grimgep.training.resolve import ResolvedRun


def sac_batch(b: HERBatch) -> SACBatch:
    """A buffer's HER batch as SAC's tensors (sharing the arrays' memory)."""
    return SACBatch(
        obs=torch.from_numpy(b.obs),
        actions=torch.from_numpy(b.actions),
        rewards=torch.from_numpy(b.rewards),
        next_obs=torch.from_numpy(b.next_obs),
        dones=None if b.dones is None else torch.from_numpy(b.dones),
    )


@dataclasses.dataclass
class Collected:
    """One epoch's exploration: goals, their ground truth (if logged), and the episodes."""

    goal_idx: np.ndarray  # (n,) flat state indices of the goals (-1: probe goals, not stored states)
    goal_images: np.ndarray  # (n, H, W, 3) uint8
    goal_categories: np.ndarray | None  # (n,) category index of each goal (ground truth, for logs)
    goal_labels: np.ndarray | None  # (n, labels) bool (ground truth, for logs)
    episodes: Episodes
    sampler_seconds: float  # seconds in the goal sampler's add_states
    goal_rooms: np.ndarray | None = None  # (n,) room index of each goal's state (ground truth, for logs)
    flat_idx: np.ndarray | None = None  # (n * (T+1),) where the episodes' states were stored


@dataclasses.dataclass(frozen=True)
class PhaseTimes:
    """Seconds of each phase of one epoch (``metrics.csv``'s ``time_*`` columns)."""

    rollout: float  # the episodes and their storing, the sampler's add_states excluded
    vae: float  # the reward VAE's batches
    refresh: float  # cached latents and the sampler's priorities, after the VAE changed
    sac: float  # SAC's updates with HER
    sampler: float  # the goal sampler's own work: add_states during the rollout, end_epoch
    log: float = 0.0  # ground truth for the logs (cluster composition and quality)
    eval: float = 0.0  # the test sets

    def columns(self) -> dict[str, float]:
        return {C.TIME.name(phase=f.name): getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclasses.dataclass
class EpochResult:
    """What one epoch's phases produced, for the logs (:class:`grimgep.training.record.EpochRecorder`)."""

    epoch: int  # 1-based
    env_steps: int  # training env steps after the epoch
    collected: Collected
    vae_stats: dict[str, float]  # the reward VAE's statistics ({}: no batch this epoch)
    sac_stats: SACStats | None  # None: no update this epoch
    report: EpochReport  # the sampler's
    tests: dict[str, TestSetResult]  # test set -> its evaluation ({}: not an evaluation epoch)
    times: PhaseTimes


class EpochPhases:
    """Runs the phases of an epoch over a run's parts, and holds the state they advance (the run's
    generator, the epochs done). It builds nothing and owns no part: the parts are ``parts``'
    (:func:`grimgep.training.parts.build_parts`), read through it.

    Epochs are numbered 1 .. ``epochs``; :attr:`epoch` counts the epochs completed, so epoch ``k``
    runs while ``epoch == k - 1`` and is told to the sampler as ``k``. The warm-up is the start of
    epoch 1.
    """

    def __init__(self, resolved: ResolvedRun, parts: RunParts, progress: bool = False):
        self.resolved, self.parts, self.progress = resolved, parts, progress
        self.cfg = resolved.cfg
        self.T = resolved.facts.episode_steps  # steps per episode
        self.rng = np.random.default_rng(self.cfg.seed)
        self.epoch = 0  # epochs completed
        self.begun = 0  # the last epoch told to the sampler by begin_epoch (once per epoch)

    def say(self, text: str) -> None:
        """A line for the user watching (``progress``), printed at once."""
        if self.progress:
            tqdm.write(text)

    @property
    def env_steps(self) -> int:
        """Training env steps (evaluation has its own count)."""
        return self.parts.collector.env_steps

    @property
    def test_goals(self) -> dict[str, list]:
        return {} if self.parts.evaluation is None else self.parts.evaluation.test_goals

    # -- acting --------------------------------------------------------------------------------
    def encode(self, images: np.ndarray) -> np.ndarray:
        return self.parts.policy.encode(images)

    def goal_policy(self, goal_images: np.ndarray, deterministic: bool):
        return self.parts.policy.towards(goal_images, deterministic)

    def seeds(self, n: int) -> np.ndarray:
        return self.rng.integers(2**31 - 1, size=n)

    def store(self, ep: Episodes, goal_images: np.ndarray) -> tuple[np.ndarray, float]:
        """Write the episodes into the buffer (their ground truth beside it) and tell the sampler;
        returns their flat state indices (n * (T+1),) and the seconds the sampler's ``add_states`` took."""
        lat = ep.latents
        if lat is None:
            lat = self.encode(ep.obs.reshape(-1, *ep.obs.shape[2:])).reshape(*ep.obs.shape[:2], -1)
        flat = self.parts.buffer.add_episodes(
            ep.obs, ep.actions, goal_images, lat, self.encode(goal_images), ep.lengths, ep.terminated
        )
        if self.parts.truth is not None:
            self.parts.truth.store(flat, ep.truth)
        t0 = time.perf_counter()
        self.parts.sampler.add_states(flat, ep.obs.reshape(-1, *ep.obs.shape[2:]))
        return flat, time.perf_counter() - t0

    # -- learning ------------------------------------------------------------------------------
    def train_vae(self, n_batches: int, bar: str | None = None) -> dict[str, float]:
        """``n_batches`` Adam steps of the reward VAE on goal-distribution batches (``bar``: a
        visible progress bar of that name)."""
        bs = self.cfg.vae.batch_size
        flat_obs = self.parts.buffer.flat_obs()
        batches = (flat_obs[np.sort(self.parts.sampler.sample(bs, self.rng))] for _ in range(n_batches))
        if bar is not None:
            batches = tqdm(batches, total=n_batches, desc=bar, unit="batch", disable=not self.progress)
        return self.parts.vae.train_batches(batches)

    def refresh(self, epoch: int) -> None:
        """After the reward VAE changed: the buffer's cached latents, then the sampler's priorities."""
        self.parts.buffer.refresh_latents(self.encode)
        self.refresh_sampler(epoch)

    def refresh_sampler(self, epoch: int) -> None:
        self.parts.sampler.refresh(
            RefreshContext(
                epoch,
                self.parts.buffer.flat_obs(),
                self.parts.vae.model,
                self.resolved.device,
                self.parts.sampler_gen,
                torch_dtype(self.cfg.precision),
            )
        )

    def train_sac(self, n_updates: int) -> SACStats | None:
        def batches():
            for _ in range(n_updates):
                b = self.parts.buffer.sample_her(
                    self.cfg.sac.batch_size, self.rng, self.cfg.her, self.parts.sampler.sample
                )
                yield sac_batch(b)

        return self.parts.sac.update_many(batches()) if n_updates else None

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self) -> dict[str, TestSetResult]:
        """The deterministic policy on each test set (fixed env seeds); {} without an evaluator."""
        return {name: self.evaluate_set(name, goals) for name, goals in self.test_goals.items()}

    def evaluate_set(self, name: str, goals: list) -> TestSetResult:
        """One test set: per-goal scores, goal images and final frames, and where the episodes ended."""
        evaluation = self.parts.evaluation
        if evaluation is None:
            raise ValueError(
                f"{self.resolved.source.name} offers no test goals (grimgep.envs.protocol.Evaluator): "
                "nothing to evaluate"
            )
        keep = self.cfg.tb_videos  # the first episodes kept for TensorBoard's videos (0: none)
        return evaluation.evaluate_set(name, goals, lambda images: self.goal_policy(images, deterministic=True), keep)

    # -- the phases ----------------------------------------------------------------------------
    def warmup(self) -> None:
        """The start of epoch 1: random episodes (each aiming at its own last state), then the reward
        VAE's pre-training."""
        n = self.parts.collector.n
        episodes = -(-self.cfg.warmup_steps // self.T)
        batches = range(0, episodes, n)
        self.say(f"warm-up: {len(batches) * n} random episodes ({len(batches)} x {n} envs)")
        self.begin_epoch(1)  # the warm-up's states are epoch 1's first
        for _ in tqdm(batches, desc="warm-up", unit="batch", disable=not self.progress):
            ep = self.parts.collector.run(None, self.seeds(n), self.rng)
            self.store(ep, goal_images=ep.last_obs)
        self.say(f"reward VAE pre-training: {self.cfg.vae_schedule.warmup} batches")
        self.train_vae(self.cfg.vae_schedule.warmup, bar="VAE pre-training")
        if self.cfg.vae_schedule.warmup:
            self.parts.buffer.refresh_latents(self.encode)
        self.refresh_sampler(1)

    def begin_epoch(self, epoch: int) -> None:
        """Tell the sampler that epoch ``epoch`` starts, once: the warm-up already began epoch 1."""
        if epoch != self.begun:
            self.parts.sampler.begin_epoch(epoch)
            self.begun = epoch

    def collect(self) -> Collected:
        """Phase 1-2: the epoch's exploration goals from the sampler, one episode each, stored."""
        n = self.parts.collector.n
        cats = labels = rooms = None
        if self.parts.probe is not None:  # the learnability probe: ground-truth goals, rendered (not buffer states)
            goal_idx = np.full(n, -1, np.int64)
            probed = self.parts.probe.goals(n, self.rng)
            goal_images, cats, labels = probed.images, probed.categories, probed.labels
            rooms = probed.rooms if self.parts.truth is not None and self.parts.truth.room_names else None
        else:
            goal_idx = self.parts.sampler.sample_goals(n, self.rng)
            goal_images = self.parts.buffer.flat_obs()[goal_idx].copy()  # before the buffer may overwrite them
            if self.parts.truth is not None:
                cats, labels = self.parts.truth.categories_of(goal_idx), self.parts.truth.labels_of(goal_idx)
                rooms = self.parts.truth.rooms_of(goal_idx) if self.parts.truth.room_names else None
        ep = self.parts.collector.run(self.goal_policy(goal_images, deterministic=False), self.seeds(n))
        flat, seconds = self.store(ep, goal_images)
        return Collected(goal_idx, goal_images, cats, labels, ep, seconds, rooms, flat)

    def train_reward_vae(self, epoch: int) -> tuple[dict[str, float], float]:
        """Phase 3-4: the reward VAE's batches of this epoch; then, as rlkit, the cached latents
        and the sampler's priorities are refreshed when the VAE has changed. Returns the VAE's
        statistics and the seconds of the refresh."""
        n_vae = self.cfg.vae_schedule.batches(epoch)
        stats = self.train_vae(n_vae)
        t0 = time.perf_counter()
        if n_vae:
            self.refresh(epoch)
        return stats, time.perf_counter() - t0

    def end_sampler_epoch(self, got: Collected, epoch: int) -> EpochReport:
        """Phase 6: the sampler learns from the epoch's (goal, last state) pairs (GRIMGEP: refit
        the clustering, recompute ALPs and the bandit for the next epoch)."""
        flat = self.parts.buffer.flat_obs()
        outcome = EpochOutcome(epoch, got.goal_idx, got.goal_images, got.episodes.last_obs, flat, self.encode, self.rng)
        report = self.parts.sampler.end_epoch(outcome)
        if self.cfg.oracle_lean:
            self.lean_outside(report)
        return report

    def lean_outside(self, report: EpochReport) -> None:
        """``--oracle-lean`` (a diagnostic): after GRIMGEP's refit, the cluster holding the most stored
        goal candidates outside the start room by ground truth gets that share of the next draws. Logged
        as ``grim_lean_cluster`` (-1: none outside yet), ``grim_lean_outside`` (that cluster's share of
        its states outside) and the record's ``lean``."""
        cand = np.flatnonzero(self.parts.buffer.goal_candidates[: self.parts.buffer.n_states])  # (Nc,)
        labels, K = self.parts.sampler.cluster_labels(cand)
        outside = (self.parts.truth.rooms_now(cand) != 0) & (labels >= 0)
        counts = np.bincount(labels[outside], minlength=K)  # (K,) out-of-room candidates per cluster
        k, share_out = -1, float("nan")
        if counts.any():
            k = int(np.argmax(counts))
            share_out = float(counts[k] / max(int(np.sum(labels == k)), 1))
            self.parts.sampler.lean(k, self.cfg.oracle_lean)
            if isinstance(report.record, ClusterRecord):
                report.record = dataclasses.replace(report.record, lean=[k, self.cfg.oracle_lean])
        report.metrics.update({"grim_lean_cluster": k, "grim_lean_outside": share_out})

    def evaluation_due(self, epoch: int) -> bool:
        return epoch % self.cfg.eval_every == 0 or epoch == self.cfg.epochs

    def run_phases(self) -> EpochResult:
        """Epoch ``self.epoch + 1``, phase by phase (timed); the epoch then counts as done."""
        epoch = self.epoch + 1
        laps = Laps()
        self.begin_epoch(epoch)
        got = self.collect()  # sample goals, roll out, store
        t_roll = laps.lap()
        vae_stats, t_refresh = self.train_reward_vae(epoch)  # train the reward VAE, refresh the sampler
        t_vae = laps.lap() - t_refresh
        sac_stats = self.train_sac(self.cfg.sac_updates_per_epoch)  # SAC with HER
        t_sac = laps.lap()
        report = self.end_sampler_epoch(got, epoch)  # the sampler's own learning (GRIMGEP's update)
        laps.lap()
        self.epoch = epoch
        tests = self.evaluate() if self.evaluation_due(epoch) else {}  # fixed test goals
        times = PhaseTimes(
            rollout=t_roll - got.sampler_seconds,
            vae=t_vae,
            refresh=t_refresh,
            sac=t_sac,
            sampler=report.seconds + got.sampler_seconds,
            eval=laps.lap(),
        )
        return EpochResult(epoch, self.env_steps, got, vae_stats, sac_stats, report, tests, times)


__all__ = ["Collected", "EpochPhases", "EpochResult", "PhaseTimes", "sac_batch"]
