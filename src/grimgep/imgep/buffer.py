"""Replay storage of encountered states, organised by episode, with HER relabelling.

Every episode has at most ``T`` transitions and ``T + 1`` observations; an episode that ended
early (its env terminated or truncated it) has ``length < T`` transitions, and its slot is padded
past its end with its last observation. Episodes fill a ring of ``max_episodes = capacity // (T + 1)``
slots; a stored *state* has the flat index ``i = e * (T + 1) + t`` (episode slot ``e``, step ``t``).
Example with ``T = 50``: state 103 is slot 2, step 1 (``103 = 2 * 51 + 1``). Because whole episodes
are replaced, the stored states are always the flat indices ``0 .. n_states - 1``; padding states
(``t > length``) are neither goals nor transitions (:attr:`EpisodeBuffer.valid`).

The buffer holds what the algorithm sees, pixels and what is computed from them: no ground truth.

Images are ``uint8`` (memory close to the raw bytes); the reward VAE's latent means of every
state and of every episode's rollout goal are cached and refreshed after each VAE training.
Rewards are not stored: they are recomputed from latents at sampling time (Tianshou's
``compute_reward_fn`` idea), ``r = -||z(s_{t+1}) - z(g)||``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from grimgep.imgep.config import HERConfig


@dataclasses.dataclass
class HERBatch:
    obs: np.ndarray  # (B, 2L): [z(s_t), z(g)]
    actions: np.ndarray  # (B, A)
    rewards: np.ndarray  # (B,)
    next_obs: np.ndarray  # (B, 2L): [z(s_{t+1}), z(g)]
    dones: np.ndarray | None  # (B,) float32 1.0: the transition ends its episode in a terminal state;
    # None: no stored episode terminated (the sum is then never needed)
    kind: np.ndarray  # (B,) int8: 0 rollout goal, 1 buffer goal, 2 future goal
    episode: np.ndarray  # (B,) slot e of the transition
    step: np.ndarray  # (B,) step t of the transition
    goal_flat: np.ndarray  # (B,) flat index of the goal state, -1 for rollout goals


def latent_reward(z_next: np.ndarray, z_goal: np.ndarray) -> np.ndarray:
    """Reward ``-||z_next - z_goal||_2`` over the last axis."""
    return -np.linalg.norm(z_next - z_goal, axis=-1)


class EpisodeBuffer:
    def __init__(
        self,
        capacity: int,
        episode_length: int,
        image_shape: tuple[int, int, int],
        action_dim: int,
        latent_dim: int,
    ):
        if capacity < episode_length + 1:
            raise ValueError(f"buffer capacity {capacity} holds no episode of {episode_length + 1} states; raise it")
        self.T = episode_length
        self.max_episodes = capacity // (episode_length + 1)
        self.capacity = self.max_episodes * (episode_length + 1)
        E, S = self.max_episodes, episode_length + 1
        self.obs = np.zeros((E, S, *image_shape), np.uint8)
        self.actions = np.zeros((E, episode_length, action_dim), np.float32)
        self.goal_images = np.zeros((E, *image_shape), np.uint8)
        self.latents = np.zeros((E, S, latent_dim), np.float32)
        self.goal_latents = np.zeros((E, latent_dim), np.float32)
        self.lengths = np.full(E, episode_length, np.int64)  # (E,) transitions of each episode
        self.terminated = np.zeros(E, bool)  # (E,) the episode ended in a terminal state
        step = np.arange(self.capacity) % S  # (capacity,) t of each flat index
        # live masks, updated as episodes are written (samplers hold them through their GoalSpace)
        self.valid = np.ones(self.capacity, bool)  # (capacity,) t <= length: a state of its episode
        self.goal_candidates = step != 0  # (capacity,) 1 <= t <= length: may be a goal
        self.n_episodes = 0  # filled slots
        self.ptr = 0  # next slot to write
        self.episodes_added = 0

    @property
    def n_states(self) -> int:
        return self.n_episodes * (self.T + 1)

    def episode_ids(self) -> np.ndarray:
        """(n_episodes,) int64: which episode ever stored (0, 1, ...) each slot holds now. A state's
        identity across the ring's overwrites is ``episode_ids()[e] * (T + 1) + t``."""
        slots = np.arange(self.n_episodes)
        M, A = self.max_episodes, self.episodes_added
        return slots + M * ((A - 1 - slots) // M)  # the latest g < A with g % M == slot

    # goal_candidates (capacity,) bool: which flat states may be goals (and reward-VAE training
    # data). As in rlkit's online VAE replay buffer, goals and VAE batches are drawn from next
    # observations only, so step 0 of every episode (the reset frame, identical in every episode)
    # is excluded, and so is the padding past an early end: ``1 <= i % (T + 1) <= length``.
    # Example with ``T = 50``: states 0, 51, 102 are reset frames; an episode of length 20 in
    # slot 1 makes states 72 .. 101 padding (``51 + 21 = 72``).

    # flat views over the valid states -------------------------------------------------------
    def flat_obs(self) -> np.ndarray:
        """(n_states, H, W, 3) view."""
        return self.obs[: self.n_episodes].reshape(-1, *self.obs.shape[2:])

    def flat_latents(self) -> np.ndarray:
        return self.latents[: self.n_episodes].reshape(-1, self.latents.shape[-1])

    def add_episodes(
        self,
        obs: np.ndarray,  # (n, T+1, H, W, 3) uint8
        actions: np.ndarray,  # (n, T, A)
        goal_images: np.ndarray,  # (n, H, W, 3)
        latents: np.ndarray,  # (n, T+1, L)
        goal_latents: np.ndarray,  # (n, L)
        lengths: np.ndarray | None = None,  # (n,) transitions of each episode, 1..T (None: all T)
        terminated: np.ndarray | None = None,  # (n,) bool: ended in a terminal state (None: none did)
    ) -> np.ndarray:
        """Store n episodes (padded to T past an early end); returns the flat indices (n * (T+1),)
        they now occupy."""
        n, T = len(obs), self.T
        if obs.shape[1] != T + 1 or actions.shape[1] != T:
            raise ValueError(f"episodes must have {T + 1} observations and {T} actions (padded past an early end)")
        lengths = np.full(n, T, np.int64) if lengths is None else np.asarray(lengths, np.int64)
        if lengths.shape != (n,) or np.any(lengths < 1) or np.any(lengths > T):
            raise ValueError(f"lengths must be (n,) = ({n},) transitions in [1, {T}], got {lengths}")
        slots = (self.ptr + np.arange(n)) % self.max_episodes
        self.obs[slots] = obs
        self.actions[slots] = actions
        self.goal_images[slots] = goal_images
        self.latents[slots] = latents
        self.goal_latents[slots] = goal_latents
        self.lengths[slots] = lengths
        self.terminated[slots] = False if terminated is None else np.asarray(terminated, bool)
        flat = self._mark(slots)  # (n, T+1)
        self.ptr = int((self.ptr + n) % self.max_episodes)
        self.n_episodes = min(self.n_episodes + n, self.max_episodes)
        self.episodes_added += n
        return flat.reshape(-1)

    def _mark(self, slots: np.ndarray) -> np.ndarray:
        """Set :attr:`valid` and :attr:`goal_candidates` of the episodes in ``slots`` (k,) from their
        lengths; returns their flat indices (k, T+1)."""
        step = np.arange(self.T + 1)[None, :]  # (1, T+1)
        flat = slots[:, None] * (self.T + 1) + step  # (k, T+1)
        length = self.lengths[slots][:, None]  # (k, 1)
        self.valid[flat] = step <= length
        self.goal_candidates[flat] = (step >= 1) & (step <= length)
        return flat

    def refresh_latents(self, encode: Callable[[np.ndarray], np.ndarray]) -> None:
        """Recompute cached latents of every stored state and rollout goal with ``encode``."""
        E = self.n_episodes
        if E == 0:
            return
        self.latents[:E] = encode(self.flat_obs()).reshape(E, self.T + 1, -1)
        self.goal_latents[:E] = encode(self.goal_images[:E])

    def sample_her(
        self,
        batch_size: int,
        rng: np.random.Generator,
        her: HERConfig,
        sample_goal_states: Callable[[int, np.random.Generator], np.ndarray],
    ) -> HERBatch:
        """A SAC batch of uniformly drawn transitions with relabelled goals.

        ``sample_goal_states(n, rng)`` returns n flat state indices from the goal-sampling
        distribution (the underlying sampler's, or GRIMGEP's) for the ``buffer`` share.
        """
        if self.n_episodes == 0:
            raise RuntimeError("the buffer is empty: collect episodes before sampling")
        T = self.T
        lengths = self.lengths[: self.n_episodes]
        full = bool(np.all(lengths == T))  # every episode ran T steps: scalar bounds (the draws of fixed-length envs)
        e = rng.integers(self.n_episodes, size=batch_size)
        t = rng.integers(T, size=batch_size) if full else rng.integers(lengths[e])  # t < length
        u = rng.random(batch_size)
        kind = np.where(u < her.rollout, 0, np.where(u < her.rollout + her.buffer, 1, 2)).astype(np.int8)
        z_goal = self.goal_latents[e].copy()  # (B, L); rollout goals by default
        goal_flat = np.full(batch_size, -1, np.int64)
        buf = np.flatnonzero(kind == 1)
        if len(buf):
            g = sample_goal_states(len(buf), rng)
            goal_flat[buf] = g
            z_goal[buf] = self.flat_latents()[g]
        fut = np.flatnonzero(kind == 2)
        if len(fut):
            # future achieved state of the same episode: step t' uniform in [t + 1, length], never past its end
            tf = rng.integers(t[fut] + 1, T + 1) if full else rng.integers(t[fut] + 1, lengths[e[fut]] + 1)
            goal_flat[fut] = e[fut] * (T + 1) + tf
            z_goal[fut] = self.latents[e[fut], tf]
        z = self.latents[e, t]
        z_next = self.latents[e, t + 1]
        ends = self.terminated[: self.n_episodes]
        dones = ((t == lengths[e] - 1) & ends[e]).astype(np.float32) if ends.any() else None
        return HERBatch(
            obs=np.concatenate([z, z_goal], 1),
            actions=self.actions[e, t],
            rewards=latent_reward(z_next, z_goal).astype(np.float32),
            next_obs=np.concatenate([z_next, z_goal], 1),
            dones=dones,
            kind=kind,
            episode=e,
            step=t,
            goal_flat=goal_flat,
        )

    # checkpoints ------------------------------------------------------------------------------
    ARRAYS = ("obs", "actions", "goal_images", "latents", "goal_latents", "lengths", "terminated")
    #: Arrays a checkpoint of an older version may lack, and what they were then (every episode ran T steps).
    OPTIONAL = ("lengths", "terminated")

    def state_dict(self) -> dict:
        E = self.n_episodes
        d = {k: getattr(self, k)[:E] for k in self.ARRAYS}
        d.update(n_episodes=E, ptr=self.ptr, episodes_added=self.episodes_added)
        return d

    def load_state_dict(self, d: dict) -> None:
        E = int(d["n_episodes"])
        for k in self.ARRAYS:
            if k in d or k not in self.OPTIONAL:
                getattr(self, k)[:E] = d[k]
        self._mark(np.arange(E))
        self.n_episodes, self.ptr, self.episodes_added = E, int(d["ptr"]), int(d["episodes_added"])
