"""Environments of grimgep, registered with Gymnasium under the ``grimgep/`` namespace."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS: tuple[str, ...] = ("grimgep/PlaygroundRGB-v0", "grimgep/Explore3D-v0")


def register_envs() -> None:
    """Register every grimgep env (idempotent). Explore3D's module (MiniWorld, OpenGL) loads lazily."""
    if "grimgep/PlaygroundRGB-v0" not in gym.registry:
        gym.register(
            id="grimgep/PlaygroundRGB-v0",
            entry_point="grimgep.envs.playground:PlaygroundRGBEnv",
            max_episode_steps=50,
        )
    if "grimgep/Explore3D-v0" not in gym.registry:
        gym.register(
            id="grimgep/Explore3D-v0",
            entry_point="grimgep.envs.explore3d:Explore3DEnv",
            max_episode_steps=50,
        )


def one_per_process(env_id: str) -> bool:
    """Envs that must live alone in their process (MiniWorld's shared display list)."""
    return "Explore3D" in env_id


def _make(env_id: str, kwargs: dict):
    import grimgep  # noqa: F401  (registers the envs in a spawned process)

    return gym.make(env_id, **kwargs)


def make_vector_env(env_id: str, n: int, **kwargs) -> gym.vector.VectorEnv:
    """n envs stepped together: in this process, or one ``spawn`` subprocess each for MiniWorld envs."""
    import functools

    fns = [functools.partial(_make, env_id, kwargs) for _ in range(n)]
    if one_per_process(env_id):
        return gym.vector.AsyncVectorEnv(fns, context="spawn", shared_memory=False)
    return gym.vector.SyncVectorEnv(fns)
