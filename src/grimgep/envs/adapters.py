"""Any Gymnasium pixel env, seen as the loop needs it: square ``uint8`` images and ``Box`` actions.

The loop's contract is pixels (:mod:`grimgep.envs.protocol`): observations ``uint8`` (H, W, 3),
actions a ``Box`` in ``[-1, 1]^A``, and a fixed episode budget of ``T`` steps. :func:`adapt`
puts two documented wrappers in front of an env that differs:

* :class:`ResizeImage`: images of another size are resized to ``image_size x image_size``
  (PIL's bilinear filter with antialiasing; aspect ratio not kept);
* :class:`DiscreteActions`: a ``Discrete(n)`` env takes ``n`` numbers in ``[-1, 1]`` and does
  the action of the largest (the first on ties): SAC's Gaussian policy picks by argmax.

An env that cannot work (vector observations, no image, a ``Box`` action space that is not
bounded) is refused by :func:`check_pixel_env` with the reason and what to do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import gymnasium as gym
import numpy as np

#: A function that builds one env (a fresh one each call): how Python users hand the loop their env.
EnvFactory = Callable[[], gym.Env]


class ResizeImage(gym.ObservationWrapper):
    """Resize ``uint8`` (H, W, 3) observations to (``height``, ``width``, 3) with PIL's bilinear filter."""

    def __init__(self, env: gym.Env, height: int, width: int):
        super().__init__(env)
        self.height, self.width = int(height), int(width)
        self.observation_space = gym.spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return resize_image(observation, self.height, self.width)


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """One ``uint8`` image (H, W, 3) -> (height, width, 3) (PIL bilinear, antialiased)."""
    from PIL import Image

    if image.shape[:2] == (height, width):
        return image
    return np.asarray(Image.fromarray(np.ascontiguousarray(image)).resize((width, height), Image.BILINEAR))


class DiscreteActions(gym.ActionWrapper):
    """A ``Discrete(n)`` env as ``Box(-1, 1, (n,))``: the env does action ``argmax(a)`` (first on ties)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Discrete):
            raise TypeError(f"DiscreteActions adapts a Discrete action space, got {space}")
        self.n, self.start = int(space.n), int(space.start)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.n,), np.float32)

    def action(self, action) -> int:
        a = np.asarray(action, np.float64).reshape(-1)
        if a.shape != (self.n,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.n} finite numbers (one per discrete action), got {action!r}")
        return self.start + int(np.argmax(a))


def check_pixel_env(env: gym.Env, what: str) -> None:
    """Raise ``ValueError`` saying why ``env`` (named ``what``) cannot be trained on as it is and after
    :func:`adapt`; return when its observations are ``uint8`` images and its actions a bounded
    ``Box`` or ``Discrete``."""
    obs, act = env.observation_space, env.action_space
    if isinstance(obs, gym.spaces.Dict):
        raise ValueError(
            f"{what} has Dict observations ({', '.join(obs.spaces)}); grimgep learns from one image: wrap the env "
            "so that it returns its image alone (a gymnasium.ObservationWrapper)"
        )
    if not isinstance(obs, gym.spaces.Box) or obs.dtype != np.uint8 or len(obs.shape) != 3 or obs.shape[2] != 3:
        shape = getattr(obs, "shape", None)
        dtype = getattr(obs, "dtype", None)
        raise ValueError(
            f"{what} observes {shape} {dtype} ({type(obs).__name__}), not uint8 images (H, W, 3): grimgep learns "
            "from pixels. For an env that renders, wrap it with "
            "gymnasium.wrappers.AddRenderObservation(gym.make(ID, render_mode='rgb_array'), render_only=True) "
            "and pass it from Python (grimgep.train(..., env=factory))"
        )
    if isinstance(act, gym.spaces.Box):
        if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))) or len(act.shape) != 1:
            raise ValueError(
                f"{what} has the action space {act}: grimgep's SAC needs a bounded Box of shape (A,) "
                "(it acts in [-1, 1] and rescales) or a Discrete space"
            )
    elif not isinstance(act, gym.spaces.Discrete):
        raise ValueError(f"{what} has the action space {act}: grimgep adapts only Box (bounded) and Discrete ones")


class RescaleBox(gym.ActionWrapper):
    """A bounded ``Box`` env whose bounds are not ``[-1, 1]``, seen as ``Box(-1, 1)`` (linear rescale)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)

    def action(self, action) -> np.ndarray:
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        return (self.low + (a + 1.0) * 0.5 * (self.high - self.low)).astype(self.env.action_space.dtype)


def adapt(env: gym.Env, image_size: int, what: str = "the env") -> tuple[gym.Env, list[str]]:
    """``env`` as the loop needs it (:func:`check_pixel_env` first), and a line for each wrapper put on it."""
    check_pixel_env(env, what)
    notes = []
    h, w, _ = env.observation_space.shape
    if (h, w) != (image_size, image_size):
        env = ResizeImage(env, image_size, image_size)
        notes.append(f"ResizeImage: {h}x{w} images resized to {image_size}x{image_size}")
    act = env.action_space
    if isinstance(act, gym.spaces.Discrete):
        env = DiscreteActions(env)
        notes.append(f"DiscreteActions: Discrete({act.n}) actions taken as argmax of {act.n} numbers in [-1, 1]")
    elif np.any(act.low != -1.0) or np.any(act.high != 1.0):
        env = RescaleBox(env)
        notes.append(f"RescaleBox: actions in [-1, 1] rescaled to [{act.low.tolist()}, {act.high.tolist()}]")
    return env, notes


def episode_limit(env: gym.Env) -> int | None:
    """The env's own episode limit: its spec's ``max_episode_steps``, else the smallest of the
    ``TimeLimit`` wrappers around it; None when it has none."""
    if env.spec is not None and env.spec.max_episode_steps:
        return int(env.spec.max_episode_steps)
    limits = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            limits.append(int(env._max_episode_steps))
        env = env.env
    return min(limits) if limits else None


@dataclasses.dataclass(frozen=True)
class EnvSource:
    """How the loop builds its envs: a registered id or a user's factory, adapted and time-limited.

    The episode budget ``T`` is ``max_episode_steps`` when > 0, else the env's registered limit.
    """

    make_raw: EnvFactory
    """Builds one env as its author made it (picklable with cloudpickle: spawned env processes call it)."""
    name: str
    """The env id, or the factory's name (messages and logs)."""
    image_size: int
    max_episode_steps: int = 0

    def make(self) -> gym.Env:
        """One env, adapted (:func:`adapt`) and cut at ``T`` steps."""
        return self.build()[0]

    def build(self) -> tuple[gym.Env, int, list[str]]:
        """One env as :meth:`make` gives it, its episode budget ``T`` and a line per adapter put on it."""
        env = self.make_raw()
        limit = self.max_episode_steps or episode_limit(env)
        if not limit:
            env.close()
            raise ValueError(
                f"{self.name} has no episode limit (its spec has no max_episode_steps); IMGEP episodes need a fixed "
                "budget: give --max-episode-steps (e.g. 50)"
            )
        try:
            env, notes = adapt(env, self.image_size, self.name)
        except ValueError:
            env.close()
            raise
        if self.max_episode_steps:
            env = gym.wrappers.TimeLimit(env, self.max_episode_steps)
        return env, int(limit), notes
