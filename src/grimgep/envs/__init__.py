"""Environments of grimgep, registered with Gymnasium under the ``grimgep/`` namespace."""

from __future__ import annotations

import warnings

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
    """Register every grimgep env (idempotent). Explore3D's module (MiniWorld, OpenGL) loads lazily.

    Gymnasium calls an env "out of date" when a higher version is registered; PlaygroundRGB-v2 is
    not v1's successor (v1 is the paper's reading, v2 a variant for ``perf-2d``), so that warning is
    silenced for grimgep's PlaygroundRGB ids."""
    warnings.filterwarnings("ignore", message=r".*environment grimgep/PlaygroundRGB-v[01] is out of date")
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


def one_per_process(env) -> bool:
    """Envs that need a process each (MiniWorld's shared display list): a registered id whose class
    says ``metadata["one_per_process"]``, or a built env of that kind or of the ``miniworld`` package."""
    if isinstance(env, str):
        return bool(env_class(env).metadata.get("one_per_process", False))
    inner = env.unwrapped
    return bool(inner.metadata.get("one_per_process", False)) or type(inner).__module__.startswith("miniworld")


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


#: Module that sets pyglet headless and imports MiniWorld (its envs register on import).
MINIWORLD_MODULE = "grimgep.envs.explore3d"


def import_modules(modules: tuple[str, ...]) -> None:
    """Import ``modules`` (a run's ``--imports``: they register envs and samplers); ``ValueError`` naming
    one that cannot be imported."""
    import importlib

    for m in modules:
        try:
            importlib.import_module(m)
        except ImportError as e:
            raise ValueError(f"--imports {m}: cannot import it ({e}); install it or fix the module name") from None


def make_by_id(env_id: str, kwargs: dict, imports: tuple[str, ...] = ()) -> gym.Env:
    """``gym.make(env_id, **kwargs)`` after importing what registers it: grimgep's envs, ``imports``,
    and for ``MiniWorld-*`` ids MiniWorld itself, headless (:data:`MINIWORLD_MODULE`)."""
    import grimgep  # noqa: F401  (registers the envs in a spawned process)

    import_modules(imports)
    if env_id.split(":")[-1].startswith("MiniWorld-") and env_id not in gym.registry:
        import_modules((MINIWORLD_MODULE,))
    try:
        if env_id in REGISTRY:  # v1 is the paper's reading, not an outdated v2: no gymnasium "out of date" warning
            import warnings

            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=".*is out of date.*")
                return gym.make(env_id, **kwargs)
        return gym.make(env_id, **kwargs)
    except (gym.error.NameNotFound, gym.error.VersionNotFound, gym.error.NamespaceNotFound) as e:
        raise ValueError(
            f"unknown env id {env_id!r} ({e}). grimgep's ids are {', '.join(ENV_IDS)}; another package's env "
            "needs its module imported first: --imports MODULE, or the id as MODULE:ID (--env-id)"
        ) from None
    except gym.error.Error as e:
        raise ValueError(f"cannot make env {env_id!r}: {type(e).__name__}: {e}") from None


def env_source(env_id: str, image_size: int, max_episode_steps: int = 0, imports: tuple[str, ...] = (), factory=None):
    """The :class:`~grimgep.envs.adapters.EnvSource` of a run: ``factory`` when given (a Python user's
    env), else ``env_id`` (grimgep's ids are built at ``image_size`` directly; others are resized)."""
    import functools

    from grimgep.envs.adapters import EnvSource

    if factory is not None:
        name = getattr(factory, "__qualname__", type(factory).__name__)
        return EnvSource(factory, f"{env_id} (from {name})", image_size, max_episode_steps)
    kwargs = {"height": image_size, "width": image_size} if env_id in REGISTRY else {}
    return EnvSource(
        functools.partial(make_by_id, env_id, kwargs, tuple(imports)), env_id, image_size, max_episode_steps
    )


def _make_in_worker(make, own_process: bool):
    if own_process:
        _exit_with_parent()
    return make()


def make_vector_env(make, n: int, own_process: bool = False) -> gym.vector.VectorEnv:
    """n envs built by ``make()`` stepped together: in this process, or one ``spawn`` subprocess each
    (``own_process``, MiniWorld envs). Autoreset is gymnasium's default (next step): the loop reads
    each env only up to the end of its episode. The subprocesses pass observations through shared
    memory: without it gymnasium 1.4's worker keeps an episode's end pending through ``reset()``,
    so the first ``step()`` after it resets again and drops the action (every episode but a
    process's first lost its first step)."""
    import functools

    fns = [functools.partial(_make_in_worker, make, own_process) for _ in range(n)]
    if own_process:
        return gym.vector.AsyncVectorEnv(fns, context="spawn", shared_memory=True)
    return gym.vector.SyncVectorEnv(fns)
