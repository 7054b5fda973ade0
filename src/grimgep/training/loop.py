"""The IMGEP training loop (the paper's Algorithm 2): one flat loop wiring the modules.

warm-up random rollouts -> per epoch: sample goals, roll out the goal-conditioned policy in a
vector of envs (one policy forward per step for all of them), store, train the reward VAE,
refresh cached latents and sampler priorities, train SAC with HER, evaluate, log, checkpoint.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import grimgep  # noqa: F401  (registers the envs)
from grimgep.envs import GroundTruthEnv, make_vector_env
from grimgep.grim.config import ClusterSampling
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.buffer import EpisodeBuffer
from grimgep.imgep.sac import SAC, SACBatch
from grimgep.imgep.samplers import EpochOutcome, EpochReport, GoalSampler, GoalSpace, RefreshContext, make_sampler
from grimgep.imgep.vae import VAETrainer, to_float
from grimgep.perf import resolve_precision, torch_dtype
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.ground_truth import StoredGroundTruth
from grimgep.training.probe import GroundTruthProbe

#: Stored states whose ground truth feeds the per-cluster composition and quality log.
COMPOSITION_SAMPLE = 2000


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for but CUDA is not available; use --device cpu or auto")
    return dev


def make_envs(cfg: config_mod.TrainConfig, n: int) -> gym.vector.VectorEnv:
    return make_vector_env(cfg.env_id, n, height=cfg.image_size, width=cfg.image_size)


def check_runnable(cfg: config_mod.TrainConfig) -> None:
    """Everything a run needs that can be checked before anything is written or started: the
    config's values, the env id and its episode length, the test sets, the buffer against one
    epoch's episodes, the device, and a backbone file. Raises ``ValueError`` saying what to change."""
    from grimgep.envs import env_class

    cfg.validate()
    cls = env_class(cfg.env_id)
    T = gym.spec(cfg.env_id).max_episode_steps
    if T is None:
        raise ValueError(f"{cfg.env_id} has no max_episode_steps; IMGEP episodes need a fixed length")
    names = tuple(cls.test_set_names)  # GroundTruthEnv: every grimgep env names its test sets
    bad = [t for t in cfg.test_sets if t not in names]
    if bad:
        raise ValueError(
            f"unknown test set{'s' * (len(bad) > 1)} {', '.join(map(repr, bad))} of {cfg.env_id}; "
            f"choose from {', '.join(map(repr, names))} (--test-sets)"
        )
    episodes = cfg.buffer_capacity // (T + 1)
    if episodes < cfg.goals_per_epoch:
        raise ValueError(
            f"buffer_capacity {cfg.buffer_capacity} holds {episodes} episodes of {T + 1} states, fewer "
            f"than one epoch's {cfg.goals_per_epoch}; raise --buffer-capacity to at least "
            f"{cfg.goals_per_epoch * (T + 1)}"
        )
    device = pick_device(cfg.device)
    clustering = cfg.grim.clustering
    if config_mod.SamplerName.parse(cfg.sampler.name).grim and clustering.embedder == "pretrained":
        from grimgep.grim.clustering import check_backbone

        check_backbone(
            clustering.backbone, device, clustering.backbone_runtime, clustering.backbone_input or cfg.image_size
        )


#: Options a resumed run may be given with other values than it was started with: how long it
#: runs, where and on how many threads (no effect on what an epoch computes on one device).
RESUMABLE = ("epochs", "device", "torch_threads")


def resume_config(
    stored: config_mod.TrainConfig, given: config_mod.TrainConfig, run_dir: pathlib.Path
) -> tuple[config_mod.TrainConfig, dict]:
    """The config a resumed run goes on with: ``stored``, with the :data:`RESUMABLE` options of
    ``given`` applied. Returns it and the applied changes ``{field: (old, new)}``; any other
    difference is refused with a ``ValueError`` listing every one of them."""
    diff = config_mod.differences(stored, given)
    refused = {k: v for k, v in diff.items() if k not in RESUMABLE}
    if refused:
        lines = "; ".join(f"{k}: run has {a!r}, given {b!r}" for k, (a, b) in refused.items())
        raise ValueError(
            f"{run_dir} was started with other options than given: {lines}. A resumed run keeps its "
            f"config (only {', '.join('--' + k.replace('_', '-') for k in RESUMABLE)} may change): "
            "drop those options, or start a new run with another --run-dir"
        )
    applied = {k: v for k, v in diff.items() if k in RESUMABLE}
    return dataclasses.replace(stored, **{k: b for k, (_, b) in applied.items()}), applied


@dataclasses.dataclass
class RunResult:
    run_dir: pathlib.Path
    epochs_done: int
    last_test: dict[str, float]
    wall_time: float


@dataclasses.dataclass
class Collected:
    """One epoch's exploration: goals, their ground truth, and the episodes."""

    goal_idx: np.ndarray  # (n,) flat state indices of the goals
    goal_images: np.ndarray  # (n, H, W, 3) uint8
    goal_categories: np.ndarray  # (n,) category index of each goal (ground truth, for logs)
    goal_labels: np.ndarray  # (n, labels) bool (ground truth, for logs)
    episodes: dict[str, np.ndarray]  # Trainer.rollout's output
    sampler_seconds: float  # seconds in the goal sampler's add_states


@dataclasses.dataclass
class EpochLog:
    """What one epoch writes: its ``metrics.csv`` row and, for samplers with clusters, its
    ``clusters.jsonl`` line (without the epoch and category names :meth:`Trainer.run` adds)."""

    row: dict
    clusters: dict | None


class Trainer:
    """Holds the modules of one run; :meth:`run` is the loop, :meth:`run_epoch` one epoch."""

    def __init__(self, cfg: config_mod.TrainConfig, run_dir: pathlib.Path, progress: bool = False):
        cfg.validate()
        self.cfg, self.run_dir, self.progress = cfg, run_dir, progress
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.device = pick_device(cfg.device)
        self.precision, why = resolve_precision(cfg.precision, str(self.device))
        self.rng = np.random.default_rng(cfg.seed)
        self.tool_env: GroundTruthEnv = gym.make(cfg.env_id, height=cfg.image_size, width=cfg.image_size).unwrapped
        spec = gym.spec(cfg.env_id)
        if spec.max_episode_steps is None:
            raise ValueError(f"{cfg.env_id} has no max_episode_steps; IMGEP episodes need a fixed length")
        self.T = spec.max_episode_steps
        self.categories: tuple[str, ...] = tuple(self.tool_env.categories)
        self.test_goals = {name: self.tool_env.test_states(name) for name in cfg.test_sets}
        self._goal_images: dict[tuple[str, int], np.ndarray] = {}  # test goal images, by (set, chunk start)
        image_shape = (cfg.image_size, cfg.image_size, 3)
        act_dim = self.tool_env.action_space.shape[0]
        L = cfg.vae.latent_dim
        self.vae = VAETrainer(cfg.vae, image_shape, self.device, seed=cfg.seed)
        self.sac = SAC(2 * L, act_dim, cfg.sac, self.device, seed=cfg.seed, compute_dtype=torch_dtype(self.precision))
        what = "SAC's hidden layers in bfloat16" if self.precision == "bf16" else "float32 throughout"
        self.say(f"precision: {self.precision} ({what}{'; ' + why if why != 'as asked' else ''})")
        self.buffer = EpisodeBuffer(cfg.buffer_capacity, self.T, image_shape, act_dim, L, gt_dim=self.tool_env.gt_dim)
        self.truth = StoredGroundTruth(self.tool_env, self.buffer)
        self.label_names, self.room_names = self.truth.label_names, self.truth.room_names
        self.sampler = build_sampler(
            cfg,
            GoalSpace(self.buffer.capacity, self.buffer.goal_candidates, cfg.start_exploration),
            image_shape,
            self.device,
        )
        self.sampler_gen = torch.Generator(device=self.device).manual_seed(cfg.seed + 1)
        self.probe = GroundTruthProbe(self.tool_env) if cfg.probe else None
        if self.probe is not None:
            self.say("probe: exploration goals from the ground truth over the test sets' regions (a diagnostic)")
        self.say(f"starting {cfg.goals_per_epoch} + {cfg.eval_parallel} {cfg.env_id} envs (training, evaluation)")
        self.envs = make_envs(cfg, cfg.goals_per_epoch)
        self.eval_envs = make_envs(cfg, cfg.eval_parallel)
        self.epoch = 0  # epochs completed
        self.env_steps = 0
        self.wall_offset = 0.0  # wall time of earlier sessions of this run

    def say(self, text: str) -> None:
        """A line for the user watching (``progress``), printed at once."""
        if self.progress:
            tqdm.write(text)

    # -- rollouts ----------------------------------------------------------------------------
    def encode(self, images: np.ndarray) -> np.ndarray:
        return self.vae.model.latent_means(images, self.device)

    def rollout(self, policy: Callable | None, seeds: np.ndarray, envs=None) -> dict[str, np.ndarray]:
        """One batch of episodes, one per env. ``policy=None``: uniformly random actions.

        Returns obs (n, T+1, H, W, 3), actions (n, T, A), latents (n, T+1, L) (with a policy),
        categories (n, T+1) (-1: computed later), gt (n, T+1, gt_dim) ground-truth vectors,
        final_states (list of n env states).
        """
        envs = self.envs if envs is None else envs
        n = envs.num_envs
        obs, info = envs.reset(seed=[int(s) for s in seeds])
        obs_seq = np.empty((n, self.T + 1, *obs.shape[1:]), np.uint8)
        act_seq = np.empty((n, self.T, envs.single_action_space.shape[0]), np.float32)
        cats = np.empty((n, self.T + 1), np.int8)
        lat = np.empty((n, self.T + 1, self.cfg.vae.latent_dim), np.float32) if policy else None
        index = {c: i for i, c in enumerate(self.categories)}
        lazy = self.tool_env.gt_dim > 0  # categories computed later, only for the states that need one
        gt = np.zeros((n, self.T + 1, self.tool_env.gt_dim), np.float32) if lazy else None

        def record(t, obs, info):
            obs_seq[:, t] = obs
            if lazy:
                cats[:, t] = -1
                gt[:, t] = self.tool_env.state_vectors(info)
            else:
                cats[:, t] = [index[c] for c in info["category"]]

        record(0, obs, info)
        for t in range(self.T):
            if policy is None:
                a = self.rng.uniform(-1, 1, act_seq.shape[::2]).astype(np.float32)
            else:
                lat[:, t], a = policy(obs)
            obs, _, _, _, info = envs.step(a)
            act_seq[:, t] = a
            record(t + 1, obs, info)
        if policy is not None:
            lat[:, self.T] = self.encode(obs)
        self.env_steps += n * self.T
        return {
            "obs": obs_seq,
            "actions": act_seq,
            "latents": lat,
            "categories": cats,
            "gt": gt,
            "final_states": list(envs.call("get_state")),
        }

    def goal_policy(self, goal_images: np.ndarray, deterministic: bool):
        z_goal = torch.as_tensor(self.encode(goal_images), device=self.device)

        @torch.no_grad()
        def policy(obs: np.ndarray):
            mu, _ = self.vae.model.encode(to_float(obs, self.device))
            a = self.sac.act(torch.cat([mu, z_goal], 1), deterministic=deterministic)
            return mu.cpu().numpy(), a.cpu().numpy()

        return policy

    def store(self, ep: dict[str, np.ndarray], goal_images: np.ndarray) -> float:
        """Write the episodes into the buffer and tell the sampler; returns the seconds the
        sampler's ``add_states`` took."""
        lat = ep["latents"]
        if lat is None:
            lat = self.encode(ep["obs"].reshape(-1, *ep["obs"].shape[2:])).reshape(*ep["obs"].shape[:2], -1)
        flat = self.buffer.add_episodes(
            ep["obs"], ep["actions"], goal_images, lat, self.encode(goal_images), ep["categories"], ep["gt"]
        )
        self.truth.forget(flat)
        t0 = time.perf_counter()
        self.sampler.add_states(flat, ep["obs"].reshape(-1, *ep["obs"].shape[2:]))
        return time.perf_counter() - t0

    def seeds(self, n: int) -> np.ndarray:
        return self.rng.integers(2**31 - 1, size=n)

    # -- training ----------------------------------------------------------------------------
    def train_vae(self, n_batches: int, bar: str | None = None) -> dict[str, float]:
        """``n_batches`` Adam steps of the reward VAE on goal-distribution batches (``bar``: a
        visible progress bar of that name)."""
        bs = self.cfg.vae.batch_size
        flat_obs = self.buffer.flat_obs()
        batches = (flat_obs[np.sort(self.sampler.sample(bs, self.rng))] for _ in range(n_batches))
        if bar is not None:
            batches = tqdm(batches, total=n_batches, desc=bar, unit="batch", disable=not self.progress)
        stats = self.vae.train_batches(batches)
        if n_batches:
            self.buffer.refresh_latents(self.encode)
        return stats

    def refresh_sampler(self) -> None:
        self.sampler.refresh(
            RefreshContext(
                self.epoch,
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
                yield SACBatch(
                    obs=torch.from_numpy(b.obs),
                    actions=torch.from_numpy(b.actions),
                    rewards=torch.from_numpy(b.rewards),
                    next_obs=torch.from_numpy(b.next_obs),
                )

        return self.sac.update_many(batches()) if n_updates else None

    def evaluate(self) -> dict[str, float]:
        """Mean success of the deterministic policy on each test set (fixed env seeds)."""
        return {name: float(self.evaluate_set(name, goals)[0].mean()) for name, goals in self.test_goals.items()}

    def evaluate_set(self, name: str, goals: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The deterministic policy on one test set, ``len(eval_envs)`` goals at a time.

        Returns per-goal scores (G,), goal images (G, H, W, 3) and final frames (G, H, W, 3).
        Evaluation steps are not training experience: ``env_steps`` is left unchanged.
        """
        n = self.eval_envs.num_envs
        steps = self.env_steps
        scores, goal_imgs, finals = [], [], []
        for i in range(0, len(goals), n):
            chunk = goals[i : i + n]
            images = self.test_goal_images(name, i, chunk + [chunk[-1]] * (n - len(chunk)))  # padded to n
            ep = self.rollout(
                self.goal_policy(images, deterministic=True), seeds=np.arange(n) + 10_000, envs=self.eval_envs
            )
            scores.append(self.tool_env.evaluate(chunk, ep["final_states"][: len(chunk)]))
            goal_imgs.append(images[: len(chunk)])
            finals.append(ep["obs"][: len(chunk), -1])
        self.env_steps = steps
        return np.concatenate(scores).astype(float), np.concatenate(goal_imgs), np.concatenate(finals)

    def test_goal_images(self, name: str, start: int, goals: list) -> np.ndarray:
        """Images of a chunk of a test set's goals, rendered once per run."""
        key = (name, start)
        if key not in self._goal_images:
            self._goal_images[key] = np.stack([self.tool_env.render_state(g) for g in goals])
        return self._goal_images[key]

    # -- checkpoints -------------------------------------------------------------------------
    def state_dict(self, wall: float) -> dict:
        return {
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "wall_time": wall,
            "rng": self.rng.bit_generator.state,
            "vae": self.vae.state_dict(),
            "sac": self.sac.state_dict(),
            "buffer": self.buffer.state_dict(),
            "sampler": self.sampler.state_dict(),
            "sampler_gen": self.sampler_gen.get_state(),
        }

    def load_state_dict(self, d: dict) -> None:
        try:
            self._load_state_dict(d)
        except (KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:  # shapes or keys of another config
            raise runs.RunFileError(
                self.run_dir / runs.CHECKPOINT,
                f"does not match the run's {runs.CONFIG} ({type(e).__name__}: {str(e)[:300]})",
                "restore the config.json the run was started with, or pass --overwrite to start again",
            ) from None

    def _load_state_dict(self, d: dict) -> None:
        self.epoch, self.env_steps, self.wall_offset = int(d["epoch"]), int(d["env_steps"]), float(d["wall_time"])
        self.rng.bit_generator.state = d["rng"]
        self.vae.load_state_dict(d["vae"])
        self.sac.load_state_dict(d["sac"])
        self.buffer.load_state_dict(d["buffer"])
        self.sampler.load_state_dict(d["sampler"])
        self.sampler_gen.set_state(d["sampler_gen"])

    # -- the loop ----------------------------------------------------------------------------
    def warmup(self) -> None:
        """Random episodes (each aiming at its own last state), then the reward VAE's pre-training."""
        n = self.envs.num_envs
        episodes = -(-self.cfg.warmup_steps // self.T)
        batches = range(0, episodes, n)
        self.say(f"warm-up: {len(batches) * n} random episodes ({len(batches)} x {n} envs)")
        self.sampler.begin_epoch(self.epoch)
        for _ in tqdm(batches, desc="warm-up", unit="batch", disable=not self.progress):
            ep = self.rollout(None, self.seeds(n))
            self.store(ep, goal_images=ep["obs"][:, -1])
        self.say(f"reward VAE pre-training: {self.cfg.vae_schedule.warmup} batches")
        self.train_vae(self.cfg.vae_schedule.warmup, bar="VAE pre-training")
        self.refresh_sampler()

    def collect(self) -> Collected:
        """Phase 1-2: the epoch's exploration goals from the sampler, one episode each, stored."""
        n = self.envs.num_envs
        if self.probe is not None:  # the learnability probe: ground-truth goals, rendered (not buffer states)
            goal_idx = np.full(n, -1, np.int64)
            goal_images, goal_cats, goal_labels = self.probe.goals(n, self.rng)
        else:
            goal_idx = self.sampler.sample_goals(n, self.rng)
            goal_images = self.buffer.flat_obs()[goal_idx].copy()  # before the buffer may overwrite them
            goal_cats, goal_labels = self.truth.categories_of(goal_idx), self.truth.labels_of(goal_idx)
        ep = self.rollout(self.goal_policy(goal_images, deterministic=False), self.seeds(n))
        seconds = self.store(ep, goal_images)
        return Collected(goal_idx, goal_images, goal_cats, goal_labels, ep, seconds)

    def train_reward_vae(self) -> dict[str, float]:
        """Phase 3-4: the reward VAE's batches of this epoch; then, as rlkit, the cached latents
        and the sampler's priorities are refreshed when the VAE has changed."""
        n_vae = self.cfg.vae_schedule.batches(self.epoch)
        stats = self.train_vae(n_vae)
        if n_vae:
            self.refresh_sampler()
        return stats

    def end_sampler_epoch(self, got: Collected) -> EpochReport:
        """Phase 6: the sampler learns from the epoch's (goal, last state) pairs (GRIMGEP: refit
        the clustering, recompute ALPs and the bandit for the next epoch)."""
        outcome = EpochOutcome(
            self.epoch,
            got.goal_idx,
            got.goal_images,
            got.episodes["obs"][:, -1],
            self.buffer.flat_obs(),
            self.encode,
            self.rng,
        )
        return self.sampler.end_epoch(outcome)

    def log_clusters(self, report: EpochReport) -> dict[str, float]:
        """Phase 7: ground truth of the sampler's clusters (logging only: the algorithm never sees
        it), on at most ``COMPOSITION_SAMPLE`` random goal candidates. Adds it to the report's
        record and returns the quality columns."""
        n = self.buffer.n_states
        cand = np.flatnonzero(self.buffer.goal_candidates[:n])
        sample = cand[np.sort(self.rng.choice(len(cand), min(len(cand), COMPOSITION_SAMPLE), replace=False))]
        clusters, K = self.sampler.cluster_labels(sample)
        gt = self.truth.cluster_record(sample, clusters, K)
        report.record.update(gt)
        return {
            f"grim_{k}": gt["quality"][k] if "quality" in gt else float("nan")
            for k in ("tv_isolation", "room_purity", "tv_clusters")
        }

    def epoch_row(
        self, got: Collected, vae_stats: dict, sac_stats, report: EpochReport, quality: dict, test: dict[str, float]
    ) -> dict:
        """Phase 9: the epoch's ``metrics.csv`` row (times added by :meth:`run_epoch`)."""
        row = {"epoch": self.epoch, "env_steps": self.env_steps}
        for k, name in enumerate(self.cfg.test_sets):
            v = test.get(name, float("nan"))
            if k == 0:
                row["test_success"] = v
            row[f"test_{name}"] = v
        for i, c in enumerate(self.categories):  # exclusive: one category per goal
            row[f"goal_frac_{c}"] = float(np.mean(got.goal_categories == i))
        for i, c in enumerate(self.label_names):  # every label visible in the goal
            row[f"goal_share_{c}"] = float(np.mean(got.goal_labels[:, i]))
        row.update({f"vae_{k}": v for k, v in vae_stats.items()})
        for k in ("q_loss", "policy_loss", "alpha", "entropy", "q_mean"):
            row[k if k != "alpha" else "entropy_coef"] = getattr(sac_stats, k) if sac_stats else float("nan")
        row.update(report.metrics)
        row.update(quality)
        return row

    def run_epoch(self) -> EpochLog:
        """One epoch, phase by phase; returns its ``metrics.csv`` row and ``clusters.jsonl`` line."""
        clock = [time.perf_counter()]

        def lap() -> float:
            clock.append(time.perf_counter())
            return clock[-1] - clock[-2]

        self.sampler.begin_epoch(self.epoch)
        got = self.collect()  # sample goals, roll out, store
        t_roll = lap()
        vae_stats = self.train_reward_vae()  # train the reward VAE, refresh the sampler
        t_vae = lap()
        sac_stats = self.train_sac(self.cfg.sac_updates_per_epoch)  # SAC with HER
        t_sac = lap()
        report = self.end_sampler_epoch(got)  # the sampler's own learning (GRIMGEP's update)
        lap()
        quality = self.log_clusters(report) if report.record is not None else {}  # ground truth, logs only
        t_log = lap()
        self.epoch += 1
        evaluate = self.epoch % self.cfg.eval_every == 0 or self.epoch == self.cfg.epochs
        test = self.evaluate() if evaluate else {}  # fixed test goals
        t_eval = lap()
        row = self.epoch_row(got, vae_stats, sac_stats, report, quality, test)
        # time_sampler: the goal sampler's own work (add_states during the rollout, end_epoch);
        # time_log: ground truth for the logs (cluster composition and quality)
        row.update(
            time_rollout=t_roll - got.sampler_seconds,
            time_vae=t_vae,
            time_sac=t_sac,
            time_sampler=report.seconds + got.sampler_seconds,
            time_log=t_log,
            time_eval=t_eval,
        )
        return EpochLog(row, report.record)

    def run(self, checkpoint: dict | None = None) -> RunResult:
        """Train to ``cfg.epochs``, from ``checkpoint`` (a loaded ``checkpoint.pt``) or from the start."""
        metrics = runs.MetricsWriter(self.run_dir / runs.METRICS)
        start = time.perf_counter()
        clusters_log = runs.JsonLog(self.run_dir / runs.CLUSTERS)
        if checkpoint is not None:
            self.load_state_dict(checkpoint)
            metrics.truncate_after(self.epoch)
            clusters_log.truncate_after(self.epoch)
        else:
            metrics.truncate_after(0)  # a run restarted before its first checkpoint starts clean
            clusters_log.truncate_after(0)
            self.warmup()
        last_test: dict[str, float] = {}
        bar = tqdm(total=self.cfg.epochs, initial=self.epoch, desc="epochs", unit="ep", disable=not self.progress)
        while self.epoch < self.cfg.epochs:
            log = self.run_epoch()
            row = log.row
            wall = self.wall_offset + time.perf_counter() - start
            row = {"epoch": row.pop("epoch"), "env_steps": row.pop("env_steps"), "wall_time": wall, **row}
            metrics.write(row)
            if log.clusters is not None:
                clusters_log.write({"epoch": row["epoch"], "categories": list(self.categories), **log.clusters})
            if not np.isnan(row["test_success"]):
                last_test = {k[5:]: row[k] for k in row if k.startswith("test_") and k != "test_success"}
                bar.set_postfix({k: f"{v:.2f}" for k, v in last_test.items()})
            if self.epoch % self.cfg.checkpoint_every == 0 or self.epoch == self.cfg.epochs:
                runs.save_checkpoint(self.run_dir, self.state_dict(wall))
            bar.update(1)
        bar.close()
        (self.run_dir / runs.DONE).write_text(f"{self.epoch}\n")
        self.envs.close()
        self.eval_envs.close()
        return RunResult(self.run_dir, self.epoch, last_test, self.wall_offset + time.perf_counter() - start)


def build_sampler(
    cfg: config_mod.TrainConfig, space: GoalSpace, image_shape: tuple[int, int, int], device: torch.device
) -> GoalSampler:
    """The run's goal sampler: ``--sampler.name``'s underlying sampler, wrapped in GRIMGEP for
    ``grim-*`` names (the one place the name is parsed)."""
    name = config_mod.SamplerName.parse(cfg.sampler.name)
    inner = make_sampler(name.underlying, cfg.sampler, space)
    if not name.grim:
        return inner
    return Grimgep(inner, cfg.grim, space, image_shape, ClusterSampling(cfg.cluster_sampling), device, cfg.seed)


def train(
    cfg: config_mod.TrainConfig,
    run_dir: pathlib.Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    lock_wait: float = 0.0,
) -> RunResult:
    """Train one run into ``run_dir``.

    A new run needs a missing or empty folder (or ``overwrite``); everything it needs is
    checked (:func:`check_runnable`) before the folder is created, so a refused start leaves
    the file system as it was. ``resume`` continues a run folder from its checkpoint with its
    stored config; ``cfg`` must agree with it but for :data:`RESUMABLE` options, which are
    applied (``epochs`` extends or finishes a run). The process holds the folder's lock while
    it trains (:class:`grimgep.training.runs.RunLock`; ``lock_wait``: seconds to wait for it).
    """
    run_dir = pathlib.Path(run_dir)
    say = tqdm.write if progress else (lambda _: None)
    if resume and overwrite:
        raise ValueError("choose either --resume or --overwrite, not both")
    if run_dir.exists() and not run_dir.is_dir():
        raise runs.RunExistsError(f"--run-dir {run_dir} is a file, not a folder; choose another --run-dir")
    if resume:
        if runs.is_empty_run_dir(run_dir):
            raise runs.RunNotFoundError(
                f"--resume: {run_dir} {'is empty' if run_dir.exists() else 'does not exist'}; "
                "start the run without --resume, or give the --run-dir of an existing run"
            )
        if not (run_dir / runs.CONFIG).exists():
            raise runs.RunExistsError(
                f"{run_dir} exists but holds no {runs.CONFIG}: it is not a grimgep run; pick another --run-dir"
            )
        cfg, applied = resume_config(config_mod.load(run_dir / runs.CONFIG), cfg, run_dir)
        check_runnable(cfg)
        with runs.RunLock(run_dir, wait=lock_wait):
            checkpoint = runs.load_checkpoint(run_dir) if (run_dir / runs.CHECKPOINT).exists() else None
            epoch = 0 if checkpoint is None else int(checkpoint["epoch"])
            runs.check_metrics(run_dir, epoch)
            if checkpoint is None:
                # a row past the first checkpoint's epoch is written only after that checkpoint
                logged = runs.logged_epochs(run_dir)
                if (run_dir / runs.PREV_CHECKPOINT).exists() or logged > cfg.checkpoint_every:
                    raise runs.RunFileError(
                        run_dir / runs.CHECKPOINT,
                        f"is missing, but the run has logged {logged} epochs",
                        runs.damaged_checkpoint_remedy(run_dir),
                    )
            if cfg.epochs < epoch:
                raise ValueError(f"{run_dir} has already trained {epoch} epochs; --epochs must be >= {epoch}")
            if applied:
                config_mod.save(cfg, run_dir / runs.CONFIG)
                say(
                    "resuming with "
                    + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in applied.items())
                    + f" (saved in {run_dir / runs.CONFIG})"
                )
            if cfg.epochs > epoch:
                (run_dir / runs.DONE).unlink(missing_ok=True)
            say(
                f"run folder {run_dir}: resuming from epoch {epoch} of {cfg.epochs}"
                if checkpoint
                else f"run folder {run_dir}: no checkpoint yet, starting from the beginning"
            )
            return Trainer(cfg, run_dir, progress).run(checkpoint)
    check_runnable(cfg)
    # `auto` is decided here, once: the run's config.json stores the precision it trains with
    precision, why = resolve_precision(cfg.precision, str(pick_device(cfg.device)))
    if precision != cfg.precision:
        say(f"precision {cfg.precision} -> {precision} ({why}; stored in the run's {runs.CONFIG})")
        cfg = dataclasses.replace(cfg, precision=precision)
    if not runs.is_empty_run_dir(run_dir):
        if not overwrite:
            raise runs.RunExistsError(
                f"run folder {run_dir} already exists; pass --resume to continue it, --overwrite "
                "to replace it, or choose another --run-dir"
            )
        with runs.RunLock(run_dir):  # never delete a folder another process writes to
            shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with runs.RunLock(run_dir, wait=lock_wait):
        config_mod.save(cfg, run_dir / runs.CONFIG)
        say(f"run folder {run_dir}: new run of {cfg.epochs} epochs, {cfg.sampler.name} on {cfg.env_id}")
        try:
            return Trainer(cfg, run_dir, progress).run()
        except BaseException:
            if not (run_dir / runs.CHECKPOINT).exists():  # nothing to resume: leave no folder that blocks a retry
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
