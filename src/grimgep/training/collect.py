"""Collection and evaluation: running a policy in a vector of envs, each with its own step counter.

:class:`Rollouts` runs one batch of episodes (one per env, one policy forward per step for all of
them) and keeps ``env_steps``, the experience collected. An episode that ends before ``T`` steps
(its env terminated or truncated it) is kept as it is: its length and whether it terminated are
recorded, and the steps after its end (gymnasium's autoreset has already begun a new episode
there) are padding, a copy of its last observation, that nothing learns from.

:class:`Evaluation` runs the deterministic policy on the env's fixed test goals (an env offering
:class:`~grimgep.envs.protocol.Evaluator`) in its own envs, and keeps its own ``eval_steps``:
evaluation never counts as training experience.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from grimgep.envs.adapters import resize_image
from grimgep.envs.protocol import Evaluator, GoalOutcomes, OutcomeDescriber, score_name_of
from grimgep.training import columns as C
from grimgep.training.ground_truth import StepRecord, StoredGroundTruth

#: ``policy(obs (n, H, W, 3) uint8) -> (latents (n, L), actions (n, A))``; None: uniform random actions.
Policy = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass
class Episodes:
    """One batch of n episodes of at most T steps, padded to T past an early end."""

    obs: np.ndarray  # (n, T+1, H, W, 3) uint8; past an episode's end its last observation, repeated
    actions: np.ndarray  # (n, T, A) float32; zeros past the end
    latents: np.ndarray | None  # (n, T+1, L) the policy's latents of obs (None: random actions)
    lengths: np.ndarray  # (n,) int64 transitions of each episode (T unless it ended early)
    terminated: np.ndarray  # (n,) bool: the episode ended in a terminal state
    truth: StepRecord | None  # the env's annotation of every step (Annotator envs with ground truth on)
    final_states: list | None  # each episode's last env state (Evaluator envs), else None

    @property
    def last_obs(self) -> np.ndarray:
        """(n, H, W, 3): the observation each episode ended in."""
        return self.obs[np.arange(len(self.obs)), self.lengths]


class Rollouts:
    """Batches of episodes in one vector env, and the count of env steps they took."""

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        T: int,
        latent_dim: int,
        encode: Callable[[np.ndarray], np.ndarray],
        truth: StoredGroundTruth | None = None,
        evaluator: Evaluator | None = None,
    ):
        """``encode``: images (n, H, W, 3) -> latents (n, L) of the current reward VAE (the last
        step's latents); ``truth``: record each step's annotation; ``evaluator``: keep each
        episode's final env state."""
        self.envs, self.T, self.latent_dim, self.encode = envs, T, latent_dim, encode
        self.truth, self.evaluator = truth, evaluator
        self.env_steps = 0  # steps of every episode this collector ran (padding not counted)

    @property
    def n(self) -> int:
        return self.envs.num_envs

    def run(self, policy: Policy | None, seeds: np.ndarray, rng: np.random.Generator | None = None) -> Episodes:
        """One episode per env from ``envs.reset(seed=seeds)``. ``policy=None``: uniform actions in
        ``[-1, 1]`` drawn from ``rng``; else the policy's (``rng`` unused)."""
        envs, T, n = self.envs, self.T, self.n
        obs, info = envs.reset(seed=[int(s) for s in seeds])
        obs_seq = np.empty((n, T + 1, *obs.shape[1:]), np.uint8)
        act_seq = np.zeros((n, T, envs.single_action_space.shape[0]), np.float32)
        lat = np.empty((n, T + 1, self.latent_dim), np.float32) if policy else None
        rec = self.truth.step_record(n, T) if self.truth is not None else None
        lengths = np.full(n, T, np.int64)
        terminated = np.zeros(n, bool)
        running = np.ones(n, bool)  # (n,) the env's episode has not ended yet
        finals: list | None = None
        obs_seq[:, 0] = obs
        if rec is not None:
            self.truth.record_step(rec, 0, info)
        for t in range(T):
            if policy is None:
                a = rng.uniform(-1, 1, act_seq.shape[::2]).astype(np.float32)
            else:
                lat[:, t], a = policy(obs)  # past an end: the padding, like the stored states
            obs, _, term, trunc, info = envs.step(a)
            ended = ~running  # already ended: this step is autoreset's, not the episode's
            if ended.any():
                obs = obs.copy()
                obs[ended] = obs_seq[ended, t]
            obs_seq[:, t + 1] = obs
            act_seq[running, t] = a[running]
            if rec is not None:
                self.truth.record_step(rec, t + 1, info, keep=ended)
            now = running & (np.asarray(term) | np.asarray(trunc))  # episodes ending at this step
            if now.any() and t + 1 < T:
                lengths[now] = t + 1
                if self.evaluator is not None:  # the state before autoreset replaces it at the next step
                    states = list(envs.call("get_state"))
                    finals = finals or [None] * n
                    for i in np.flatnonzero(now):
                        finals[i] = states[i]
            terminated |= now & np.asarray(term)
            running &= ~now
        if policy is not None:
            lat[:, T] = self.encode(obs)
        if self.evaluator is not None:
            states = list(envs.call("get_state"))
            finals = [states[i] if finals is None or finals[i] is None else finals[i] for i in range(n)]
        self.env_steps += int(lengths.sum())
        return Episodes(obs_seq, act_seq, lat, lengths, terminated, rec, finals)


@dataclasses.dataclass
class EpisodeFrames:
    """What the agent saw in k evaluation episodes, step by step (for videos)."""

    obs: np.ndarray  # (k, T+1, H, W, 3) uint8; past an episode's end its last observation
    lengths: np.ndarray  # (k,) int64 transitions of each episode
    distances: np.ndarray  # (k, T+1) float32: latent distance of each observation to the episode's goal

    def __len__(self) -> int:
        return len(self.obs)


@dataclasses.dataclass
class TestSetResult:
    """One test set's evaluation: per-goal scores, the goal images and final frames, and, where the
    env describes them (:class:`~grimgep.envs.protocol.OutcomeDescriber`), where each episode ended."""

    __test__ = False  # not a pytest class

    name: str
    success: np.ndarray  # (G,) per-goal score (0/1 in 2D, F1 in 3D)
    goal_images: np.ndarray  # (G, H, W, 3) uint8
    final_images: np.ndarray  # (G, H, W, 3) uint8, the last observation of each episode
    outcomes: GoalOutcomes | None = None  # rooms, distances, heading errors of the G episodes
    episodes: EpisodeFrames | None = None  # the first goals' episodes, step by step (``keep`` of evaluate_set)
    score_name: str = "score"  # what ``success`` holds (``success``, ``F1``: the env's ``score_name``)


class Evaluation:
    """The deterministic policy on the env's fixed test goals, ``eval_parallel`` goals at a time."""

    def __init__(self, rollouts: Rollouts, evaluator: Evaluator, test_sets: tuple[str, ...]):
        self.rollouts, self.evaluator = rollouts, evaluator
        self.test_goals = {name: evaluator.test_states(name) for name in test_sets}
        self._goal_images: dict[tuple[str, int], np.ndarray] = {}  # test goal images, by (set, chunk start)

    @property
    def eval_steps(self) -> int:
        return self.rollouts.env_steps

    def goal_images(self, name: str, start: int, goals: list) -> np.ndarray:
        """Images of a chunk of a test set's goals, rendered once per run."""
        key = (name, start)
        if key not in self._goal_images:
            h, w = self.rollouts.envs.single_observation_space.shape[:2]  # what the policy sees (resized)
            images = [resize_image(self.evaluator.render_state(g), h, w) for g in goals]
            self._goal_images[key] = np.stack(images)
        return self._goal_images[key]

    def evaluate_set(
        self, name: str, goals: list, goal_policy: Callable[[np.ndarray], Policy], keep: int = 0
    ) -> TestSetResult:
        """One test set: ``goal_policy(goal_images)`` gives the deterministic policy towards those goals;
        ``keep``: also keep the first ``keep`` goals' episodes step by step (``episodes``), for videos.
        Keeping them changes nothing else."""
        n = self.rollouts.n
        scores, goal_imgs, finals, final_states = [], [], [], []
        kept: list[EpisodeFrames] = []
        for i in range(0, len(goals), n):
            chunk = goals[i : i + n]
            images = self.goal_images(name, i, chunk + [chunk[-1]] * (n - len(chunk)))  # padded to n
            ep = self.rollouts.run(goal_policy(images), np.arange(n) + 10_000)
            k = min(len(chunk), keep - i)
            if k > 0:
                kept.append(episode_frames(ep, self.rollouts.encode(images), k))
            final_states += ep.final_states[: len(chunk)]
            scores.append(self.evaluator.evaluate(chunk, ep.final_states[: len(chunk)]))
            goal_imgs.append(images[: len(chunk)])
            finals.append(ep.last_obs[: len(chunk)])
        outcomes = None
        if isinstance(self.evaluator, OutcomeDescriber):
            outcomes = self.evaluator.goal_outcomes(goals, final_states)
        scores_g = np.concatenate(scores).astype(float)
        frames = None
        if kept:
            frames = EpisodeFrames(
                *(np.concatenate([getattr(e, f) for e in kept]) for f in ("obs", "lengths", "distances"))
            )
        images, last = np.concatenate(goal_imgs), np.concatenate(finals)
        return TestSetResult(name, scores_g, images, last, outcomes, frames, score_name_of(self.evaluator))


def episode_frames(ep: Episodes, z_goal: np.ndarray, k: int) -> EpisodeFrames:
    """The first ``k`` of a batch's episodes, step by step, with each observation's latent distance
    to its goal (``z_goal`` (n, L): the goals' latents, by the encoder that gave ``ep.latents``)."""
    if ep.latents is None:
        raise ValueError("random-action episodes have no latents: nothing to measure distances with")
    dist = np.linalg.norm(ep.latents[:k] - z_goal[:k, None, :], axis=-1).astype(np.float32)  # (k, T+1)
    return EpisodeFrames(ep.obs[:k].copy(), ep.lengths[:k].copy(), dist)


def outcome_columns(res: TestSetResult) -> dict[str, float]:
    """The finer ``metrics.csv`` columns of one test set's evaluation (``eval_<set>_*``): the mean
    score by the goal's room (rooms holding goals only), the share of episodes ending in the goal's
    room, the mean final distance and heading error (degrees). ``{}`` without outcomes."""
    o = res.outcomes
    if o is None:
        return {}
    out = {}
    for i, room in enumerate(o.room_names):
        in_room = o.goal_room == i
        if in_room.any():
            out[C.EVAL_ROOM.name(set=res.name, room=room)] = float(res.success[in_room].mean())
    out[C.EVAL_IN_GOAL_ROOM.name(set=res.name)] = float(np.mean(o.final_room == o.goal_room))
    out[C.EVAL_DISTANCE.name(set=res.name)] = float(o.distance.mean())
    out[C.EVAL_HEADING.name(set=res.name)] = float(o.heading_error.mean())
    return out
