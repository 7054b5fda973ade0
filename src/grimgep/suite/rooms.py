"""Where a run's agent went: the rooms of the states in its replay buffer, from its checkpoint
(``grimgep rooms RUN...``).

Metrics logs say where the *goals* lay (``goal_room_*``) and, per epoch, the share of stored
states outside the start room; this reads the whole buffer of each run folder's last checkpoint:
the share of stored states in each room, the share of stored episodes with at least one state
outside the start room (the room of the episodes' first state, where every episode starts), and,
for each room of ``reach``, the share of stored episodes with at least one state there. Rooms come
from the env's ground truth: Explore3D's ``rooms_of_vectors`` (position only, a doorway pose
counts as ``doorway``), PlaygroundRGB's categories' rooms. It needs checkpoints, so it reads sweep
folders (archives keep none).
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from grimgep.training import config as config_mod
from grimgep.training import runs


def _array(x) -> np.ndarray:
    """A checkpoint's array (stored as ``{"__ndarray__": tensor}``) as numpy."""
    if isinstance(x, dict) and "__ndarray__" in x:
        x = x["__ndarray__"]
    return x.numpy() if hasattr(x, "numpy") else np.asarray(x)


def episode_rooms(rooms: np.ndarray, n_episodes: int) -> np.ndarray:
    """(episodes, T+1) rooms of the stored states (n,), laid out episode by episode."""
    per = len(rooms) // max(n_episodes, 1)
    return rooms[: per * n_episodes].reshape(n_episodes, per)


@dataclasses.dataclass(frozen=True)
class BufferRooms:
    """Where one buffer's states lie."""

    states: int
    episodes: int
    start_room: str
    """The commonest room of the episodes' first states."""
    share: dict[str, float]
    """Room -> share of stored states in it."""
    episodes_leaving: float
    """Share of stored episodes with any state outside the start room."""
    reaching: dict[str, float]
    """Room of ``reach`` -> share of stored episodes with any state in it."""


def summary(rooms: np.ndarray, n_episodes: int, names: tuple[str, ...], reach: tuple[str, ...] = ()) -> BufferRooms:
    """The :class:`BufferRooms` of stored states' rooms ``rooms`` (n,) (indices into ``names``),
    laid out as ``n_episodes`` episodes of equal length."""
    unknown = sorted(set(reach) - set(names))
    if unknown:
        raise ValueError(f"no room {', '.join(unknown)} in this env; give --room one of {list(names)}")
    ep = episode_rooms(rooms, n_episodes)
    start = int(np.bincount(ep[:, 0], minlength=len(names)).argmax())
    return BufferRooms(
        states=len(rooms),
        episodes=n_episodes,
        start_room=names[start],
        share={r: float(np.mean(rooms == i)) for i, r in enumerate(names)},
        episodes_leaving=float(np.mean((ep != start).any(1))),
        reaching={r: float(np.mean((ep == names.index(r)).any(1))) for r in reach},
    )


def rooms_of_run(run: pathlib.Path) -> tuple[np.ndarray, int, tuple[str, ...]]:
    """``(rooms (n,), stored episodes, room names)`` of a run folder's last checkpoint."""
    if not (run / runs.CHECKPOINT).exists():
        raise FileNotFoundError(f"{run} has no {runs.CHECKPOINT}; give run folders of a sweep, not of an archive")
    cfg = config_mod.load(run / runs.CONFIG, validate=False)
    ckpt = runs.load_checkpoint(run)
    rooms, names = rooms_of_checkpoint(ckpt, cfg.env_id, f"{run}'s checkpoint")
    return rooms, int(ckpt["buffer"]["n_episodes"]), names


def rooms_of_checkpoint(ckpt: dict, env_id: str, what: str = "the checkpoint") -> tuple[np.ndarray, tuple[str, ...]]:
    """``(rooms (n,), room names)`` of the n stored states of a loaded checkpoint of ``env_id``."""
    import gymnasium as gym

    import grimgep  # noqa: F401  (registers the envs)

    truth = ckpt.get("truth")
    if truth is None:
        raise ValueError(f"{what} holds no ground truth (it was trained with --no-ground-truth)")
    n = int(truth["n_states"])
    env = gym.make(env_id).unwrapped
    try:
        if not hasattr(env, "room_names"):
            raise ValueError(f"{env_id} names no rooms (room_names): nothing to count")
        vectors = _array(truth["vectors"])[:n]
        if hasattr(env, "rooms_of_vectors"):
            rooms = env.rooms_of_vectors(vectors)
        else:
            rooms = env.ground_truth(_array(truth["categories"])[:n], vectors)[2]
        names = tuple(env.room_names)
    finally:
        env.close()
    return np.asarray(rooms, np.int64), names


def checkpointed_runs(paths) -> list[pathlib.Path]:
    """The run folders at or below ``paths`` that hold a checkpoint, in order; ``FileNotFoundError`` when none does."""
    found: list[pathlib.Path] = []
    for p in map(pathlib.Path, paths):
        if not p.exists():
            raise FileNotFoundError(f"{p} does not exist; give run folders or sweep folders")
        found += [p] if (p / runs.CONFIG).exists() else sorted(c.parent for c in p.rglob(runs.CONFIG))
    with_ckpt = [r for r in dict.fromkeys(found) if (r / runs.CHECKPOINT).exists()]
    if not with_ckpt:
        raise FileNotFoundError(
            f"no run folder with a {runs.CHECKPOINT} at or below {', '.join(map(str, paths))}: "
            "give run or sweep folders (archives keep no checkpoint)"
        )
    return with_ckpt


def rooms_table(run_dirs: list[pathlib.Path], reach: tuple[str, ...] = ()) -> str:
    """A Markdown table, a row per run folder (``method/seedK``), of :func:`summary` at its last checkpoint."""
    lines: list[str] = []
    for run in run_dirs:
        rooms, n_ep, names = rooms_of_run(run)
        s = summary(rooms, n_ep, names, reach)
        if not lines:
            lines += [
                "| run | epoch | stored states | episodes | "
                + " | ".join(f"states in {r}" for r in names)
                + "".join(f" | episodes reaching {r}" for r in reach)
                + " | episodes leaving the start room |",
                "|---|---:|---:|---:|" + "---:|" * (len(names) + len(reach) + 1),
            ]
        epoch = runs.read_metrics(run / runs.METRICS)[-1]["epoch"]
        cells = " | ".join([f"{s.share[r]:.4f}" for r in names] + [f"{s.reaching[r]:.3f}" for r in reach])
        lines.append(
            f"| {run.parent.name}/{run.name} | {epoch} | {s.states} | {s.episodes} | {cells} "
            f"| {s.episodes_leaving:.3f} (start: {s.start_room}) |"
        )
    return "\n".join(lines) + "\n"


__all__ = ["BufferRooms", "checkpointed_runs", "episode_rooms", "rooms_of_run", "rooms_table", "summary"]
