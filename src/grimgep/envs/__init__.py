"""Environments of grimgep, registered with Gymnasium under the ``grimgep/`` namespace."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from grimgep.envs.protocol import GroundTruthEnv  # noqa: F401  (what the loop and analysis ask of an env)

#: Registered ids -> (entry point, kwargs). ``-v1`` are the paper's readings (the defaults of
#: the env classes); PlaygroundRGB-v2 is v1 with a cyan Object-room floor, so that the room an
#: image shows weighs more in image distance than where its objects lie (``docs/probe``);
#: ``-v0`` keep the first release's rules, for old runs:
#: PlaygroundRGB-v0 turns the TV on only by closing over it and counts an active TV as a TV goal
#: even when hidden; Explore3D-v0 toggles the TV only within 3 m and 40 degrees of it and
#: needs 4 pixels for an object to be visible.
REGISTRY: dict[str, tuple[str, dict]] = {
    "grimgep/PlaygroundRGB-v1": ("grimgep.envs.playground:PlaygroundRGBEnv", {}),
    "grimgep/Explore3D-v1": ("grimgep.envs.explore3d:Explore3DEnv", {}),
    "grimgep/PlaygroundRGB-v2": (
        "grimgep.envs.playground:PlaygroundRGBEnv",
        {"object_floor": (0, 250, 250)},  # playground.OBJECT_FLOOR_V2 (that module loads lazily)
    ),
    "grimgep/PlaygroundRGB-v0": (
        "grimgep.envs.playground:PlaygroundRGBEnv",
        {"tv_trigger": "over", "tv_on_needs_visible": False},
    ),
    "grimgep/Explore3D-v0": ("grimgep.envs.explore3d:Explore3DEnv", {"tv_toggle": "reach", "min_pixels": 4}),
}
ENV_IDS: tuple[str, ...] = tuple(REGISTRY)
#: The paper-reading version of each env, used by every preset but `perf-2d` (PlaygroundRGB-v2).
PLAYGROUND_ID = "grimgep/PlaygroundRGB-v1"
EXPLORE3D_ID = "grimgep/Explore3D-v1"


def register_envs() -> None:
    """Register every grimgep env (idempotent). Explore3D's module (MiniWorld, OpenGL) loads lazily."""
    for env_id, (entry_point, kwargs) in REGISTRY.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=50, kwargs=kwargs)


def env_class(env_id: str) -> type:
    """The env class behind a registered id (imported, not built); ``ValueError`` naming the ids."""
    register_envs()
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        raise ValueError(f"unknown env id {env_id!r}; grimgep's are {', '.join(ENV_IDS)} (--env-id)") from None
    creator = (
        gym.envs.registration.load_env_creator(spec.entry_point)
        if isinstance(spec.entry_point, str)
        else spec.entry_point
    )
    return creator


def check_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a finite float64 array of ``shape``; ``ValueError`` saying what was expected.

    Called before an env changes any state, so a refused action leaves the env as it was.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be {shape[0]} numbers, got {action!r}") from None
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}; the env was left unchanged")
    return a


def one_per_process(env_id: str) -> bool:
    """Envs whose class says ``metadata["one_per_process"]`` (MiniWorld's shared display list)."""
    return bool(env_class(env_id).metadata.get("one_per_process", False))


def _exit_with_parent(period: float = 1.0) -> None:
    """End this env worker process within a second of its parent's death, even while it is still
    building its env (gymnasium's worker notices a dead parent only at its next command)."""
    import os
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(0)

    threading.Thread(target=watch, name="grimgep-parent-watch", daemon=True).start()


def _make(env_id: str, kwargs: dict, own_process: bool = False):
    import grimgep  # noqa: F401  (registers the envs in a spawned process)

    if own_process:
        _exit_with_parent()
    return gym.make(env_id, **kwargs)


def make_vector_env(env_id: str, n: int, **kwargs) -> gym.vector.VectorEnv:
    """n envs stepped together: in this process, or one ``spawn`` subprocess each for MiniWorld envs."""
    import functools

    if one_per_process(env_id):
        fns = [functools.partial(_make, env_id, kwargs, True) for _ in range(n)]
        return gym.vector.AsyncVectorEnv(fns, context="spawn", shared_memory=False)
    return gym.vector.SyncVectorEnv([functools.partial(_make, env_id, kwargs) for _ in range(n)])
