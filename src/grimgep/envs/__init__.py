"""Environments of grimgep, registered with Gymnasium under the ``grimgep/`` namespace."""

import gymnasium as gym

ENV_IDS: tuple[str, ...] = ("grimgep/PlaygroundRGB-v0",)


def register_envs() -> None:
    """Register every grimgep env (idempotent)."""
    if "grimgep/PlaygroundRGB-v0" not in gym.registry:
        gym.register(
            id="grimgep/PlaygroundRGB-v0",
            entry_point="grimgep.envs.playground:PlaygroundRGBEnv",
            max_episode_steps=50,
        )
