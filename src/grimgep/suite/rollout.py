"""Random-policy rollouts: a PNG strip of observations and goal-category counts."""

from __future__ import annotations

import collections
import dataclasses
import pathlib
import time

import gymnasium as gym
import numpy as np
from PIL import Image
from tqdm import tqdm


@dataclasses.dataclass
class RolloutConfig:
    """Roll out a uniformly random policy and summarise what it saw."""

    env_id: str = "grimgep/PlaygroundRGB-v1"
    """Gymnasium id of the environment."""
    episodes: int = 20
    """Number of episodes to run."""
    seed: int = 0
    """Seed of the env and of the random actions."""
    frames: int = 16
    """Number of observations, evenly spaced over the whole rollout, in the PNG strip."""
    out_dir: pathlib.Path = pathlib.Path("runs")
    """Folder for the PNG strip; the file gets a fresh name, nothing is overwritten."""


def unique_path(folder: pathlib.Path, stem: str, suffix: str) -> pathlib.Path:
    """``folder/stem-<time>[-k]suffix`` that does not exist yet."""
    folder.mkdir(parents=True, exist_ok=True)
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = folder / f"{base}{suffix}", 1
    while path.exists():
        path, k = folder / f"{base}-{k}{suffix}", k + 1
    return path


def random_rollout(cfg: RolloutConfig) -> tuple[pathlib.Path, collections.Counter]:
    if cfg.episodes <= 0 or cfg.frames <= 0:
        raise ValueError(f"--episodes and --frames must be > 0, got {cfg.episodes} and {cfg.frames}")
    from grimgep.envs import env_class

    env_class(cfg.env_id)  # an unknown id is named before anything starts

    env = gym.make(cfg.env_id)
    env.action_space.seed(cfg.seed)
    counts: collections.Counter = collections.Counter()
    total = cfg.episodes * env.spec.max_episode_steps
    keep = set(np.linspace(0, total - 1, cfg.frames).astype(int).tolist())
    strip, t = [], 0
    for ep in tqdm(range(cfg.episodes), desc="episodes", unit="ep"):
        obs, info = env.reset(seed=cfg.seed + ep)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(env.action_space.sample())
            counts[info["category"]] += 1
            if t in keep:
                strip.append(obs)
            t += 1
            done = term or trunc
    env.close()
    path = unique_path(cfg.out_dir, "rollout", ".png")
    Image.fromarray(np.concatenate(strip, axis=1)).save(path)
    return path, counts


def main(cfg: RolloutConfig) -> None:
    path, counts = random_rollout(cfg)
    n = sum(counts.values())
    print(f"{n} steps; goal categories: " + ", ".join(f"{k}={v} ({v / n:.1%})" for k, v in sorted(counts.items())))
    print(f"observation strip: {path}")
