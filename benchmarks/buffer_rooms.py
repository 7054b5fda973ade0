"""Where a run's agent went: the rooms of the states in its replay buffer, from its checkpoint.

    python benchmarks/buffer_rooms.py RUN [RUN ...] [--room ROOM ...] [--out FILE.md]

Metrics logs say where the *goals* lay (``goal_room_*``); this says where the *agent* went: for
each run folder's last checkpoint, the share of stored states in each room and the share of
stored episodes with at least one state outside the start room (the room of the episodes' first
state, where every episode starts), and, for each ``--room``, the share of stored episodes with
at least one state in that room. Rooms come from the env's ground truth: Explore3D's
``rooms_of_vectors`` (position only, a doorway pose counts as ``doorway``), PlaygroundRGB's
categories' rooms. Reads checkpoints, so run it on the sweep folder (archives keep no
checkpoint); the text is printed and, with ``--out``, written (never over an existing file).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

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


def summary(rooms: np.ndarray, n_episodes: int, names: tuple[str, ...], reach: tuple[str, ...] = ()) -> dict:
    """Share of states per room, the start room (the commonest first state), the share of
    episodes with any state outside it, and of episodes with any state in each room of ``reach``."""
    ep = episode_rooms(rooms, n_episodes)
    start = int(np.bincount(ep[:, 0], minlength=len(names)).argmax())
    unknown = sorted(set(reach) - set(names))
    if unknown:
        raise SystemExit(f"buffer_rooms: no room {', '.join(unknown)} in this env; give --room one of {list(names)}")
    return {
        "reaching": {r: float(np.mean((ep == names.index(r)).any(1))) for r in reach},
        "states": len(rooms),
        "episodes": n_episodes,
        "start_room": names[start],
        "share": {r: float(np.mean(rooms == i)) for i, r in enumerate(names)},
        "episodes_leaving": float(np.mean((ep != start).any(1))),
    }


def rooms_of_run(run: pathlib.Path) -> tuple[np.ndarray, int, tuple[str, ...]]:
    import gymnasium as gym

    import grimgep  # noqa: F401  (registers the envs)

    cfg = config_mod.load(run / runs.CONFIG)
    ckpt = runs.load_checkpoint(run)
    truth = ckpt.get("truth")
    if truth is None:
        raise SystemExit(f"buffer_rooms: {run}'s checkpoint holds no ground truth (trained with --no-ground-truth)")
    n = int(truth["n_states"])
    env = gym.make(cfg.env_id).unwrapped
    try:
        vectors = _array(truth["vectors"])[:n]
        if hasattr(env, "rooms_of_vectors"):
            rooms = env.rooms_of_vectors(vectors)
        else:
            rooms = env.ground_truth(_array(truth["categories"])[:n], vectors)[2]
        names = tuple(env.room_names)
    finally:
        env.close()
    return np.asarray(rooms, np.int64), int(ckpt["buffer"]["n_episodes"]), names


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders with a checkpoint")
    ap.add_argument("--room", action="append", default=[], help="also the episodes reaching this room (repeatable)")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the table into this file")
    a = ap.parse_args(argv)
    lines = []
    for run in a.runs:
        if not (run / runs.CHECKPOINT).exists():
            raise SystemExit(
                f"buffer_rooms: {run} has no {runs.CHECKPOINT}; give run folders of a sweep, not an archive"
            )
        rooms, n_ep, names = rooms_of_run(run)
        s = summary(rooms, n_ep, names, tuple(a.room))
        if not lines:
            lines += [
                "| run | epoch | stored states | episodes | "
                + " | ".join(f"states in {r}" for r in names)
                + "".join(f" | episodes reaching {r}" for r in a.room)
                + " | episodes leaving the start room |",
                "|---|---:|---:|---:|" + "---:|" * (len(names) + len(a.room) + 1),
            ]
        epoch = runs.read_metrics(run / runs.METRICS)[-1]["epoch"]
        cells = " | ".join([f"{s['share'][r]:.4f}" for r in names] + [f"{s['reaching'][r]:.3f}" for r in a.room])
        lines.append(
            f"| {run.parent.name}/{run.name} | {epoch} | {s['states']} | {s['episodes']} | {cells} "
            f"| {s['episodes_leaving']:.3f} (start: {s['start_room']}) |"
        )
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if a.out is not None:
        runs.refuse_existing([a.out], False)
        a.out.write_text(text)


if __name__ == "__main__":
    main()
