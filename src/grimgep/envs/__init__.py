"""Environments of grimgep, registered with Gymnasium under the ``grimgep/`` namespace."""

from __future__ import annotations

import gymnasium as gym

#: Registered ids -> (entry point, kwargs). ``-v1`` are the paper's readings (the defaults of
#: the env classes); ``-v0`` keep the first release's rules, for old runs:
#: PlaygroundRGB-v0 turns the TV on only by closing over it and counts an active TV as a TV goal
#: even when hidden; Explore3D-v0 toggles the TV only within 3 m and 40 degrees of it and
#: needs 4 pixels for an object to be visible.
REGISTRY: dict[str, tuple[str, dict]] = {
    "grimgep/PlaygroundRGB-v1": ("grimgep.envs.playground:PlaygroundRGBEnv", {}),
    "grimgep/Explore3D-v1": ("grimgep.envs.explore3d:Explore3DEnv", {}),
    "grimgep/PlaygroundRGB-v0": ("grimgep.envs.playground:PlaygroundRGBEnv",
                                 {"tv_trigger": "over", "tv_on_needs_visible": False}),
    "grimgep/Explore3D-v0": ("grimgep.envs.explore3d:Explore3DEnv", {"tv_toggle": "reach", "min_pixels": 4}),
}
ENV_IDS: tuple[str, ...] = tuple(REGISTRY)
#: The current version of each env, used by every preset.
PLAYGROUND_ID = "grimgep/PlaygroundRGB-v1"
EXPLORE3D_ID = "grimgep/Explore3D-v1"


def register_envs() -> None:
    """Register every grimgep env (idempotent). Explore3D's module (MiniWorld, OpenGL) loads lazily."""
    for env_id, (entry_point, kwargs) in REGISTRY.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=50, kwargs=kwargs)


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
