"""Small pixel envs this project did not write into its registry: what the loop must take as they are."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class DotWorld(gym.Env):
    """A dot on a 30x40 grey canvas, moved by 4 discrete actions; the episode terminates when the
    dot reaches the left strip x < 6 (it starts at x in [6, 20): many episodes end early). No ground
    truth at all."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, height: int = 30, width: int = 40):
        self.h, self.w = height, width
        self.observation_space = gym.spaces.Box(0, 255, (height, width, 3), np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        self.pos = np.zeros(2, np.int64)

    def _obs(self) -> np.ndarray:
        img = np.full((self.h, self.w, 3), 90, np.uint8)
        y, x = self.pos
        img[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3] = (250, 60, 20)
        return img

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.array([self.np_random.integers(0, self.h), self.np_random.integers(6, 20)])
        return self._obs(), {}

    def step(self, action):
        step = np.array([[-3, 0], [3, 0], [0, -3], [0, 3]])[int(action)]
        self.pos = np.clip(self.pos + step, 0, [self.h - 1, self.w - 1])
        terminated = bool(self.pos[1] < 6)
        return self._obs(), 0.0, terminated, False, {}


class VectorObs(gym.Env):
    """An env whose observations are not images (what grimgep must refuse, saying why)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, action):
        return np.zeros(4, np.float32), 0.0, False, False, {}


def dotworld(max_episode_steps: int = 12) -> gym.Env:
    """A factory, as a Python user hands the loop their env."""
    return gym.wrappers.TimeLimit(DotWorld(), max_episode_steps)


class StepCounter(gym.Env):
    """Observes how many steps its episode has taken (an image of that value); truncates after 3."""

    observation_space = gym.spaces.Box(0, 255, (4, 4, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros((4, 4, 3), np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((4, 4, 3), self.t, np.uint8), 0.0, False, self.t >= 3, {}
