"""The IMGEP training loop (the paper's Algorithm 2): one flat loop wiring the modules.

warm-up random rollouts -> per epoch: sample goals, roll out the goal-conditioned policy in a
vector of envs (one policy forward per step for all of them), store, train the reward VAE,
refresh cached latents and sampler priorities, train SAC with HER, the sampler's own update
(GRIMGEP: clustering, ALP, bandit), evaluate, log, checkpoint.

Epochs are numbered 1 .. ``epochs``; :attr:`Trainer.epoch` counts the epochs completed, so
epoch ``k`` runs while ``Trainer.epoch == k - 1``, is told to the sampler as ``k``, and writes
the ``metrics.csv`` row and ``clusters.jsonl`` line with ``epoch`` = k. The warm-up is the start
of epoch 1. Run folders (new, resume, overwrite, lock) are :mod:`grimgep.training.lifecycle`'s;
the run's decisions :mod:`grimgep.training.resolve`'s, its parts :mod:`grimgep.training.parts`'s,
its log files :mod:`grimgep.training.logger`'s.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

import grimgep  # noqa: F401  (registers the envs)
from grimgep.envs.adapters import EnvFactory
from grimgep.imgep.buffer import HERBatch
from grimgep.imgep.sac import SACBatch
from grimgep.imgep.samplers import (
    EpochOutcome,
    EpochReport,
    GoalSampler,
    RefreshContext,
)
from grimgep.perf import torch_dtype
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.collect import Episodes, TestSetResult, outcome_columns
from grimgep.training.eta import EpochEta, clock
from grimgep.training.logger import EpochLog, RunLogger
from grimgep.training.parts import RunParts, SamplerContext, SamplerFactory, build_parts, build_sampler
from grimgep.training.resolve import ResolvedRun, pick_device, resolve
from grimgep.training.snapshot import Snapshot
from grimgep.training.tensorboard import EVAL_FRAMES

#: Stored states whose ground truth feeds the per-cluster composition and quality log.
COMPOSITION_SAMPLE = 2000
#: Third word of the logger's own generator seed ``[seed, epoch, LOG_STREAM]``: the logs never draw
#: from the run's generator, so what is logged cannot change what is trained.
LOG_STREAM = 0x106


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
class RunResult:
    run_dir: pathlib.Path
    epochs_done: int
    last_test: dict[str, float]
    wall_time: float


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


class Trainer:
    """Runs one run's epochs, phase by phase, over its parts; :meth:`run` is the loop, :meth:`run_epoch` one epoch.

    ``env``: a factory of the user's env (default: ``cfg.env_id``); ``sampler``: a factory of the
    user's goal sampler (default: the one ``cfg.sampler.name`` names). Use it as a context
    manager, or call :meth:`close`, to close its envs when not calling :meth:`run`.
    """

    def __init__(
        self,
        cfg: config_mod.TrainConfig | ResolvedRun,
        run_dir: pathlib.Path,
        progress: bool = False,
        *,
        env: EnvFactory | None = None,
        sampler: SamplerFactory | None = None,
    ):
        if isinstance(cfg, ResolvedRun) and (env is not None or sampler is not None):
            raise ValueError("a ResolvedRun holds its env and sampler factories: give them to resolve(), not Trainer")
        #: the run with nothing left to decide (:func:`grimgep.training.resolve.resolve`); the parts read it
        self.resolved = cfg if isinstance(cfg, ResolvedRun) else resolve(cfg, env, sampler)
        self.cfg, self.run_dir, self.progress = self.resolved.cfg, pathlib.Path(run_dir), progress
        self.parts: RunParts | None = None
        if self.cfg.torch_threads:
            torch.set_num_threads(self.cfg.torch_threads)
        self.parts = build_parts(self.resolved, self.say)  # closes what it started when a part fails
        self._name_parts(self.parts)
        self.rng = np.random.default_rng(self.cfg.seed)
        self.epoch = 0  # epochs completed
        self.begun = 0  # the last epoch told to the sampler by begin_epoch (once per epoch)
        self.wall_offset = 0.0  # wall time of earlier sessions of this run

    def _name_parts(self, p: RunParts) -> None:
        """The parts under the names the phases use (``self.vae``, ``self.buffer``...)."""
        run = self.resolved
        self.device, self.precision = run.device, self.cfg.precision
        self.source, self.T, self.test_sets = run.source, run.facts.episode_steps, self.cfg.test_sets
        self.tool_env, self.evaluator = p.tool_env, p.evaluator
        self.vae, self.sac, self.policy, self.buffer, self.truth = p.vae, p.sac, p.policy, p.buffer, p.truth
        self.sampler: GoalSampler = p.sampler
        self.sampler_gen, self.probe = p.sampler_gen, p.probe
        self.envs, self.collector, self.evaluation = p.envs, p.collector, p.evaluation
        self.eval_envs = None if p.evaluation is None else p.evaluation.rollouts.envs

    @property
    def env_steps(self) -> int:
        """Training env steps (evaluation has its own count)."""
        return self.collector.env_steps

    @property
    def test_goals(self) -> dict[str, list]:
        return {} if self.evaluation is None else self.evaluation.test_goals

    def say(self, text: str) -> None:
        """A line for the user watching (``progress``), printed at once."""
        if self.progress:
            tqdm.write(text)

    def close(self) -> None:
        """Close every env (idempotent)."""
        (self.resolved if self.parts is None else self.parts).close()
        self.envs = self.eval_envs = None

    def __enter__(self) -> Trainer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- acting --------------------------------------------------------------------------------
    def encode(self, images: np.ndarray) -> np.ndarray:
        return self.policy.encode(images)

    def goal_policy(self, goal_images: np.ndarray, deterministic: bool):
        return self.policy.towards(goal_images, deterministic)

    def seeds(self, n: int) -> np.ndarray:
        return self.rng.integers(2**31 - 1, size=n)

    def store(self, ep: Episodes, goal_images: np.ndarray) -> tuple[np.ndarray, float]:
        """Write the episodes into the buffer (their ground truth beside it) and tell the sampler;
        returns their flat state indices (n * (T+1),) and the seconds the sampler's ``add_states`` took."""
        lat = ep.latents
        if lat is None:
            lat = self.encode(ep.obs.reshape(-1, *ep.obs.shape[2:])).reshape(*ep.obs.shape[:2], -1)
        flat = self.buffer.add_episodes(
            ep.obs, ep.actions, goal_images, lat, self.encode(goal_images), ep.lengths, ep.terminated
        )
        if self.truth is not None:
            self.truth.store(flat, ep.truth)
        t0 = time.perf_counter()
        self.sampler.add_states(flat, ep.obs.reshape(-1, *ep.obs.shape[2:]))
        return flat, time.perf_counter() - t0

    # -- learning ------------------------------------------------------------------------------
    def train_vae(self, n_batches: int, bar: str | None = None) -> dict[str, float]:
        """``n_batches`` Adam steps of the reward VAE on goal-distribution batches (``bar``: a
        visible progress bar of that name)."""
        bs = self.cfg.vae.batch_size
        flat_obs = self.buffer.flat_obs()
        batches = (flat_obs[np.sort(self.sampler.sample(bs, self.rng))] for _ in range(n_batches))
        if bar is not None:
            batches = tqdm(batches, total=n_batches, desc=bar, unit="batch", disable=not self.progress)
        return self.vae.train_batches(batches)

    def refresh(self, epoch: int) -> None:
        """After the reward VAE changed: the buffer's cached latents, then the sampler's priorities."""
        self.buffer.refresh_latents(self.encode)
        self.refresh_sampler(epoch)

    def refresh_sampler(self, epoch: int) -> None:
        self.sampler.refresh(
            RefreshContext(
                epoch,
                self.buffer.flat_obs(),
                self.vae.model,
                self.device,
                self.sampler_gen,
                torch_dtype(self.precision),
            )
        )

    def train_sac(self, n_updates: int):
        def batches():
            for _ in range(n_updates):
                b = self.buffer.sample_her(self.cfg.sac.batch_size, self.rng, self.cfg.her, self.sampler.sample)
                yield sac_batch(b)

        return self.sac.update_many(batches()) if n_updates else None

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self) -> dict[str, TestSetResult]:
        """The deterministic policy on each test set (fixed env seeds); {} without an evaluator."""
        return {name: self.evaluate_set(name, goals) for name, goals in self.test_goals.items()}

    def evaluate_set(self, name: str, goals: list) -> TestSetResult:
        """One test set: per-goal scores, goal images and final frames, and where the episodes ended."""
        if self.evaluation is None:
            raise ValueError(
                f"{self.source.name} offers no test goals (grimgep.envs.protocol.Evaluator): nothing to evaluate"
            )
        return self.evaluation.evaluate_set(name, goals, lambda images: self.goal_policy(images, deterministic=True))

    # -- checkpoints ---------------------------------------------------------------------------
    def snapshot(self, wall: float) -> Snapshot:
        return Snapshot(
            epoch=self.epoch,
            env_steps=self.env_steps,
            wall_time=wall,
            rng=self.rng.bit_generator.state,
            vae=self.vae.state_dict(),
            sac=self.sac.state_dict(),
            buffer=self.buffer.state_dict(),
            sampler=self.sampler.state_dict(),
            sampler_gen=self.sampler_gen.get_state(),
            truth=None if self.truth is None else self.truth.state_dict(),
            eval_steps=0 if self.evaluation is None else self.evaluation.eval_steps,
        )

    def state_dict(self, wall: float) -> dict:
        return self.snapshot(wall).to_dict()

    def load_state_dict(self, d: dict | Snapshot) -> None:
        try:
            self._load(d if isinstance(d, Snapshot) else Snapshot.from_dict(d))
        except (KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:  # shapes or keys of another config
            raise runs.RunFileError(
                self.run_dir / runs.CHECKPOINT,
                f"does not match the run's {runs.CONFIG} ({type(e).__name__}: {str(e)[:300]})",
                "restore the config.json the run was started with, or pass --overwrite to start again",
            ) from None

    def _load(self, s: Snapshot) -> None:
        self.epoch, self.wall_offset = int(s.epoch), float(s.wall_time)
        self.collector.env_steps = int(s.env_steps)
        if self.evaluation is not None:
            self.evaluation.rollouts.env_steps = int(s.eval_steps)
        self.rng.bit_generator.state = s.rng
        self.vae.load_state_dict(s.vae)
        self.sac.load_state_dict(s.sac)
        self.buffer.load_state_dict(s.buffer)
        self.sampler.load_state_dict(s.sampler)
        self.sampler_gen.set_state(s.sampler_gen)
        if self.truth is not None and s.truth is not None:
            self.truth.load_state_dict(s.truth)

    # -- the loop, phase by phase --------------------------------------------------------------
    def warmup(self) -> None:
        """The start of epoch 1: random episodes (each aiming at its own last state), then the reward
        VAE's pre-training."""
        n = self.collector.n
        episodes = -(-self.cfg.warmup_steps // self.T)
        batches = range(0, episodes, n)
        self.say(f"warm-up: {len(batches) * n} random episodes ({len(batches)} x {n} envs)")
        self.begin_epoch(1)  # the warm-up's states are epoch 1's first
        for _ in tqdm(batches, desc="warm-up", unit="batch", disable=not self.progress):
            ep = self.collector.run(None, self.seeds(n), self.rng)
            self.store(ep, goal_images=ep.last_obs)
        self.say(f"reward VAE pre-training: {self.cfg.vae_schedule.warmup} batches")
        self.train_vae(self.cfg.vae_schedule.warmup, bar="VAE pre-training")
        if self.cfg.vae_schedule.warmup:
            self.buffer.refresh_latents(self.encode)
        self.refresh_sampler(1)

    def begin_epoch(self, epoch: int) -> None:
        """Tell the sampler that epoch ``epoch`` starts, once: the warm-up already began epoch 1."""
        if epoch != self.begun:
            self.sampler.begin_epoch(epoch)
            self.begun = epoch

    def collect(self) -> Collected:
        """Phase 1-2: the epoch's exploration goals from the sampler, one episode each, stored."""
        n = self.collector.n
        cats = labels = rooms = None
        if self.probe is not None:  # the learnability probe: ground-truth goals, rendered (not buffer states)
            goal_idx = np.full(n, -1, np.int64)
            goal_images, cats, labels = self.probe.goals(n, self.rng)
        else:
            goal_idx = self.sampler.sample_goals(n, self.rng)
            goal_images = self.buffer.flat_obs()[goal_idx].copy()  # before the buffer may overwrite them
            if self.truth is not None:
                cats, labels = self.truth.categories_of(goal_idx), self.truth.labels_of(goal_idx)
                rooms = self.truth.rooms_of(goal_idx) if self.truth.room_names else None
        ep = self.collector.run(self.goal_policy(goal_images, deterministic=False), self.seeds(n))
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
        outcome = EpochOutcome(
            epoch, got.goal_idx, got.goal_images, got.episodes.last_obs, self.buffer.flat_obs(), self.encode, self.rng
        )
        return self.sampler.end_epoch(outcome)

    def log_clusters(self, report: EpochReport, epoch: int) -> dict[str, float]:
        """Phase 7: ground truth of the sampler's clusters (logging only: the algorithm never sees
        it), on at most ``COMPOSITION_SAMPLE`` goal candidates drawn by the logger's own generator.
        Adds it to the report's record and returns the quality columns."""
        if self.truth is None:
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

    def log_rng(self, epoch: int) -> np.random.Generator:
        """The logger's generator for epoch ``epoch``: its own stream, never the run's (resumable
        without state: it depends on the seed and the epoch alone)."""
        return np.random.default_rng([self.cfg.seed, epoch, LOG_STREAM])

    def epoch_row(
        self, got: Collected, vae_stats: dict, sac_stats, report: EpochReport, quality: dict, test: dict[str, float]
    ) -> dict:
        """Phase 9: the epoch's ``metrics.csv`` row (times added by :meth:`run_epoch`)."""
        row: dict[str, Any] = {"epoch": self.epoch, "env_steps": self.env_steps}
        if self.evaluation is not None:
            for k, name in enumerate(self.test_sets):
                v = test.get(name, float("nan"))
                if k == 0:
                    row["test_success"] = v
                row[f"test_{name}"] = v
        if got.goal_categories is not None:
            for i, c in enumerate(self.truth.categories if self.truth else self.probe.env.categories):
                row[f"goal_frac_{c}"] = float(np.mean(got.goal_categories == i))  # exclusive: one per goal
            for i, c in enumerate(self.truth.label_names if self.truth else self.probe.env.label_names):
                row[f"goal_share_{c}"] = float(np.mean(got.goal_labels[:, i]))  # every label the goal shows
        if got.goal_rooms is not None:
            for i, r in enumerate(self.truth.room_names):
                row[f"goal_room_{r}"] = float(np.mean(got.goal_rooms == i))  # where the goal's agent stands
        if self.truth is not None:  # where the agent went: stored states and episodes outside the start room
            row.update(self.truth.where_stored(self.T + 1, got.flat_idx))
        row.update({f"vae_{k}": v for k, v in vae_stats.items()})
        for k in ("q_loss", "policy_loss", "alpha", "entropy", "q_mean"):
            row[k if k != "alpha" else "entropy_coef"] = getattr(sac_stats, k) if sac_stats else float("nan")
        row.update(report.metrics)
        row.update(quality)
        return row

    def run_epoch(self) -> EpochLog:
        """Epoch ``self.epoch + 1``, phase by phase; returns its ``metrics.csv`` row and ``clusters.jsonl`` line."""
        epoch = self.epoch + 1
        clock = [time.perf_counter()]

        def lap() -> float:
            clock.append(time.perf_counter())
            return clock[-1] - clock[-2]

        self.begin_epoch(epoch)
        got = self.collect()  # sample goals, roll out, store
        t_roll = lap()
        vae_stats, t_refresh = self.train_reward_vae(epoch)  # train the reward VAE, refresh the sampler
        t_vae = lap() - t_refresh
        sac_stats = self.train_sac(self.cfg.sac_updates_per_epoch)  # SAC with HER
        t_sac = lap()
        report = self.end_sampler_epoch(got, epoch)  # the sampler's own learning (GRIMGEP's update)
        lap()
        quality = self.log_clusters(report, epoch) if report.record is not None else {}  # ground truth, logs only
        t_log = lap()
        self.epoch = epoch
        due = epoch % self.cfg.eval_every == 0 or epoch == self.cfg.epochs
        frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        results = self.evaluate() if due else {}  # fixed test goals
        test = {name: float(r.success.mean()) for name, r in results.items()}
        if self.cfg.tensorboard:
            frames = {name: (r.goal_images[:EVAL_FRAMES], r.final_images[:EVAL_FRAMES]) for name, r in results.items()}
        t_eval = lap()
        row = self.epoch_row(got, vae_stats, sac_stats, report, quality, test)
        for r in results.values():
            row.update(outcome_columns(r))
        # time_sampler: the goal sampler's own work (add_states during the rollout, end_epoch);
        # time_log: ground truth for the logs (cluster composition and quality)
        row.update(
            time_rollout=t_roll - got.sampler_seconds,
            time_vae=t_vae,
            time_refresh=t_refresh,
            time_sac=t_sac,
            time_sampler=report.seconds + got.sampler_seconds,
            time_log=t_log,
            time_eval=t_eval,
        )
        return EpochLog(row, report.record, got.goal_images, frames)

    def run(self, checkpoint: dict | Snapshot | None = None) -> RunResult:
        """Train to ``cfg.epochs``, from ``checkpoint`` (a loaded ``checkpoint.pt``) or from the
        start; the envs are closed however it ends."""
        try:
            return self._run(checkpoint)
        finally:
            self.close()

    def _run(self, checkpoint) -> RunResult:
        start = time.perf_counter()
        if checkpoint is not None:
            self.load_state_dict(checkpoint)
        else:
            self.warmup()
        categories = list(self.truth.categories) if self.truth is not None else []
        with RunLogger(self.run_dir, self.epoch, categories, self.cfg.tensorboard) as logger:
            return self._epochs(logger, start)

    def _epochs(self, logger: RunLogger, start: float) -> RunResult:
        last_test: dict[str, float] = {}
        # the ETA is priced phase by phase (grimgep.training.eta), not tqdm's mean seconds per epoch
        bar = tqdm(
            total=self.cfg.epochs,
            initial=self.epoch,
            desc="epochs",
            unit="ep",
            disable=not self.progress,
            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
        )
        eta = EpochEta(self.cfg)
        while self.epoch < self.cfg.epochs:
            log = self.run_epoch()
            eta.observe(self.epoch, log.row)
            wall = self.wall_offset + time.perf_counter() - start
            row = logger.write(self.epoch, log, wall)
            if not np.isnan(row.get("test_success", np.nan)):
                last_test = {k[5:]: row[k] for k in row if k.startswith("test_") and k != "test_success"}
            left = eta.seconds_left(self.epoch)
            bar.set_postfix_str(
                ", ".join(
                    [
                        f"{clock(left)} left" if left is not None else "",
                        *(f"{k}={v:.2f}" for k, v in last_test.items()),
                    ]
                ),
                refresh=False,
            )
            if self.epoch % self.cfg.checkpoint_every == 0 or self.epoch == self.cfg.epochs:
                runs.save_checkpoint(self.run_dir, self.state_dict(wall))
            bar.update(1)
        bar.close()
        (self.run_dir / runs.DONE).write_text(f"{self.epoch}\n")
        return RunResult(self.run_dir, self.epoch, last_test, self.wall_offset + time.perf_counter() - start)


__all__ = ["Trainer", "SamplerContext", "SamplerFactory", "build_sampler", "pick_device"]
