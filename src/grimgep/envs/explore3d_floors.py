"""Floors of the Explore3D test set: the F1 a policy scores without using its goal, from the env.

A test episode of ``grimgep/Explore3D-v1`` scores the F1 of the objects visible in its final
state against those visible in its goal (:meth:`Explore3DEnv.evaluate`). These floors say what
that F1 is worth, computed from visibility alone (no training):

- ``start``: every episode ends at the reset pose (a policy that does nothing);
- ``best_single_pose``: max over candidate poses P of the mean over goals of F1(goal, P), the
  best a goal-ignoring policy does (it always ends at one well-chosen pose);
- ``best_in_<room>``: the mean over goals of the max over poses P in the room of F1(goal, P),
  the most a policy that never leaves that room scores (``best_in_tv_room``: never leaving the
  start room; it can look through the doorways).

Each floor also comes by goal room (the mean over the goals lying in each room).

Candidate poses (:class:`PoseGrid`): positions on a square lattice at ``margin`` from the world's
outer walls with ``spacing`` between points (0.6 m and 0.4 m by default: the 7x7 per-room grid the
test goals were chosen on, refined to 13x13), plus the points of the lattice's rows and columns
on the doorway lines (``x = 6`` and ``z = 6``), kept when the agent can stand there and walk
there: inside a room, clear of MiniWorld's collision (``env.intersect(agent, pos, agent.radius)``:
the walls, with their doorway gaps, and the objects' bounding circles; the agent's radius is
0.4 m) and joined to the start position by straight collision-free steps between neighbouring
points; ``headings`` directions ``2 pi k / headings`` each (16 by default, every test goal's
heading among them), the TV off (the test goals never show it). A pose's room is
``env.room_of`` of its position, ``doorway`` on a doorway line. The floors are maxima over the
grid: lower bounds of the maxima over all poses.

The work is split in two: :func:`visibility` renders each pose once through the env's own
visibility code (``Explore3DEnv.visibility_of_states``); :func:`f1_matrix` and
:func:`floors_of_matrix` are pure numpy on the goal-by-pose F1 matrix. The floors of the default
grid are stored in the package (``explore3d_floors.json``, :func:`load_floors`);
``python -m grimgep.envs.explore3d_floors`` recomputes them.

This module imports MiniWorld only inside the functions that take an env.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

#: ``explore3d.ROOMS`` (that module starts MiniWorld on import; a test checks the two agree).
ROOMS: tuple[str, ...] = ("tv_room", "gallery", "office")
DOORWAY = "doorway"
START_ROOM = "tv_room"
#: The floors, in the order a table prints them.
FLOOR_NAMES: tuple[str, ...] = ("start", "best_single_pose") + tuple(f"best_in_{r}" for r in ROOMS)
FLOORS_JSON = Path(__file__).with_name("explore3d_floors.json")
ENV_ID = "grimgep/Explore3D-v1"
TEST_SET = "objects"
SCHEMA = 1


@dataclasses.dataclass(frozen=True)
class PoseGrid:
    """The candidate poses: a lattice of positions ``margin + k * spacing`` (metres) from the
    world's outer walls, and ``headings`` directions ``2 pi k / headings``."""

    spacing: float = 0.4
    margin: float = 0.6
    headings: int = 16

    def __post_init__(self):
        if not (isinstance(self.spacing, (int, float)) and math.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError(f"spacing must be a positive number of metres, got {self.spacing!r}")
        if not (isinstance(self.margin, (int, float)) and math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a number of metres >= 0, got {self.margin!r}")
        if isinstance(self.headings, bool) or not isinstance(self.headings, int) or self.headings < 1:
            raise ValueError(f"headings must be an int >= 1, got {self.headings!r}")

    def axis(self, lo: float, hi: float) -> np.ndarray:
        """Lattice coordinates in ``[lo + margin, hi - margin]``, rounded to the micrometre (so
        that 0.6 + 9 x 0.4 is 4.2, as the goals write it)."""
        n = math.floor((hi - lo - 2 * self.margin) / self.spacing + 1e-9) + 1
        return np.round(lo + self.margin + self.spacing * np.arange(max(n, 0)), 6)

    def directions(self) -> np.ndarray:
        """(headings,) radians in ``[0, 2 pi)``."""
        return 2 * np.pi * np.arange(self.headings) / self.headings

    def describe(self) -> str:
        return (
            f"positions every {self.spacing:g} m at {self.margin:g} m from the outer walls and on the doorway "
            f"lines, where the agent (radius 0.4 m) stands clear of MiniWorld's collision and can walk from "
            f"the start; {self.headings} headings; the TV off"
        )


# -- (b) pure numpy: F1 matrix and floors ---------------------------------------------------------------


def indicators(sets: Sequence[frozenset[str]], names: Sequence[str]) -> np.ndarray:
    """(len(sets), len(names)) bool: object j visible in set i."""
    index = {n: j for j, n in enumerate(names)}
    out = np.zeros((len(sets), len(names)), bool)
    for i, s in enumerate(sets):
        out[i, [index[n] for n in s]] = True
    return out


def f1_matrix(goal_vis: Sequence[frozenset[str]], pose_vis: Sequence[frozenset[str]]) -> np.ndarray:
    """(n_goals, n_poses) float64: F1 of each pose's visible objects against each goal's, the
    formula of ``explore3d.f1_batch`` (2 tp / (|goal| + |pose|), 1 when both are empty)."""
    names = sorted(set().union(*goal_vis, *pose_vis))
    G = indicators(goal_vis, names).astype(np.int64)  # (n_goals, n_obj)
    P = indicators(pose_vis, names).astype(np.int64)  # (n_poses, n_obj)
    tp = G @ P.T  # (n_goals, n_poses)
    denom = G.sum(1)[:, None] + P.sum(1)[None, :]
    return np.where(denom == 0, 1.0, 2 * tp / np.maximum(denom, 1))


class MatrixFloors(NamedTuple):
    """What :func:`floors_of_matrix` returns."""

    floors: dict[str, float]  #: floor -> mean over the goals
    by_goal_room: dict[str, dict[str, float]]  #: floor -> goal room -> mean over that room's goals
    per_goal: dict[str, np.ndarray]  #: floor -> (n_goals,) F1
    best_pose: int  #: column of the best single pose (the first of equals)


def floors_of_matrix(
    f1: np.ndarray,
    pose_rooms: Sequence[str],
    goal_rooms: Sequence[str],
    start_f1: np.ndarray,
    rooms: Sequence[str] = ROOMS,
) -> MatrixFloors:
    """The floors of a goal-by-pose F1 matrix ``f1`` (n_goals, n_poses), the room of each pose
    (n_poses,) and of each goal (n_goals,), and the F1 of each goal at the start pose (n_goals,).
    A pose in none of ``rooms`` (a doorway) counts for ``best_single_pose`` only."""
    f1 = np.asarray(f1, np.float64)
    start_f1 = np.asarray(start_f1, np.float64)
    pose_rooms, goal_rooms = np.asarray(pose_rooms, object), np.asarray(goal_rooms, object)
    if f1.ndim != 2 or f1.shape[0] == 0 or f1.shape[1] == 0:
        raise ValueError(f"f1 must be a non-empty (n_goals, n_poses) matrix, got shape {f1.shape}")
    n_goals, n_poses = f1.shape
    if pose_rooms.shape != (n_poses,) or goal_rooms.shape != (n_goals,) or start_f1.shape != (n_goals,):
        raise ValueError(
            f"f1 is {f1.shape}: pose_rooms must be ({n_poses},), goal_rooms and start_f1 ({n_goals},); got "
            f"{pose_rooms.shape}, {goal_rooms.shape}, {start_f1.shape}"
        )
    best = int(np.argmax(f1.mean(axis=0)))
    per_goal = {"start": start_f1.copy(), "best_single_pose": f1[:, best].copy()}
    for r in rooms:
        cols = pose_rooms == r
        if not cols.any():
            raise ValueError(f"no candidate pose in room {r!r}: use a finer grid")
        per_goal[f"best_in_{r}"] = f1[:, cols].max(axis=1)
    floors = {k: float(np.mean(v)) for k, v in per_goal.items()}
    by_goal_room = {
        k: {r: float(np.mean(v[goal_rooms == r])) for r in rooms if (goal_rooms == r).any()}
        for k, v in per_goal.items()
    }
    return MatrixFloors(floors, by_goal_room, per_goal, best)


# -- the record ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TestFloors:
    """The floors of an Explore3D test set on a grid of candidate poses (JSON: :meth:`to_dict`,
    :meth:`from_dict`). Poses are ``(x, z, dir)`` (metres, radians)."""

    __test__ = False  # not a pytest test class

    env_id: str
    test_set: str
    obs_shape: tuple[int, int]  #: (height, width) of the rendered views
    min_pixels: int  #: pixels an object needs to count as visible
    grid: PoseGrid
    grid_description: str
    n_positions: int
    n_poses: int
    positions_by_room: dict[str, int]  #: kept positions per room (``doorway`` included)
    dropped_positions: dict[str, int]  #: lattice points dropped: ``outside``, ``collision``, ``unreachable``
    goal_rooms: tuple[str, ...]
    start_pose: tuple[float, float, float]
    best_single_pose: tuple[float, float, float]
    best_single_pose_room: str
    best_single_pose_visible: tuple[str, ...]
    floors: dict[str, float]  #: floor (:data:`FLOOR_NAMES`) -> mean F1 over the goals
    by_goal_room: dict[str, dict[str, float]]  #: floor -> goal room -> mean F1 over its goals
    per_goal: dict[str, tuple[float, ...]]  #: floor -> F1 of each goal
    schema: int = SCHEMA

    @property
    def in_start_room_share(self) -> float:
        """The ``in_goal_room`` measure of a policy that never leaves the start room (the env's first
        room, where every episode starts, as the logs' ``stored_outside_start`` counts it): the share
        of the goals that lie there."""
        from grimgep.envs.explore3d import ROOMS

        return float(np.mean([r == ROOMS[0] for r in self.goal_rooms]))

    def floor(self, name: str, goal_room: str | None = None) -> float:
        """A floor's mean F1, over every goal or over the goals of ``goal_room``."""
        if name not in self.floors:
            raise KeyError(f"unknown floor {name!r}; have {list(self.floors)}")
        return self.floors[name] if goal_room is None else self.by_goal_room[name][goal_room]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["obs_shape"], d["goal_rooms"] = list(self.obs_shape), list(self.goal_rooms)
        d["start_pose"], d["best_single_pose"] = list(self.start_pose), list(self.best_single_pose)
        d["best_single_pose_visible"] = list(self.best_single_pose_visible)
        d["per_goal"] = {k: list(v) for k, v in self.per_goal.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TestFloors:
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(d, dict) or set(d) != names:
            got = sorted(d) if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"not a TestFloors record: want keys {sorted(names)}, got {got}")
        if d["schema"] != SCHEMA:
            raise ValueError(f"TestFloors schema {d['schema']!r}, this version reads {SCHEMA}")
        return cls(
            env_id=str(d["env_id"]),
            test_set=str(d["test_set"]),
            obs_shape=tuple(int(v) for v in d["obs_shape"]),
            min_pixels=int(d["min_pixels"]),
            grid=PoseGrid(**d["grid"]),
            grid_description=str(d["grid_description"]),
            n_positions=int(d["n_positions"]),
            n_poses=int(d["n_poses"]),
            positions_by_room={str(k): int(v) for k, v in d["positions_by_room"].items()},
            dropped_positions={str(k): int(v) for k, v in d["dropped_positions"].items()},
            goal_rooms=tuple(str(r) for r in d["goal_rooms"]),
            start_pose=tuple(float(v) for v in d["start_pose"]),
            best_single_pose=tuple(float(v) for v in d["best_single_pose"]),
            best_single_pose_room=str(d["best_single_pose_room"]),
            best_single_pose_visible=tuple(str(v) for v in d["best_single_pose_visible"]),
            floors={str(k): float(v) for k, v in d["floors"].items()},
            by_goal_room={str(k): {str(r): float(x) for r, x in v.items()} for k, v in d["by_goal_room"].items()},
            per_goal={str(k): tuple(float(x) for x in v) for k, v in d["per_goal"].items()},
            schema=int(d["schema"]),
        )


def save_floors(floors: TestFloors, path: str | Path = FLOORS_JSON) -> Path:
    path = Path(path)
    path.write_text(json.dumps(floors.to_dict(), indent=1) + "\n")
    return path


def load_floors(path: str | Path | None = None) -> TestFloors:
    """The floors stored in the package (``explore3d_floors.json``: the default :class:`PoseGrid`
    on ``grimgep/Explore3D-v1``'s test set ``objects``), or those of a JSON file written by
    :func:`save_floors` / ``python -m grimgep.envs.explore3d_floors --out``."""
    return TestFloors.from_dict(json.loads(Path(FLOORS_JSON if path is None else path).read_text()))


# -- (a) the env: candidate positions and visibility --------------------------------------------------------


def _state(x: float, z: float, d: float) -> dict:
    return {"pos": np.array([x, 0.0, z]), "dir": float(d), "tv_on": False, "tv_image": None}


def _shared_lines(bounds: Sequence[tuple[float, float, float, float]]) -> list[tuple[str, float, float, float]]:
    """Walls two rooms share: ``(axis, value, lo, hi)``: ``("x", 6, 0, 6)`` is x = 6 for z in [0, 6]."""
    out = []
    for i, a in enumerate(bounds):
        for b in bounds[i + 1 :]:
            for p, q in ((a, b), (b, a)):
                if p[1] == q[0] and min(p[3], q[3]) > max(p[2], q[2]):  # p.max_x == q.min_x, z ranges overlap
                    out.append(("x", p[1], max(p[2], q[2]), min(p[3], q[3])))
                if p[3] == q[2] and min(p[1], q[1]) > max(p[0], q[0]):  # p.max_z == q.min_z
                    out.append(("z", p[3], max(p[0], q[0]), min(p[1], q[1])))
    return out


def grid_positions(env, grid: PoseGrid) -> tuple[np.ndarray, list[str], dict[str, int]]:
    """Candidate positions of ``grid`` in ``env`` (an ``Explore3DEnv`` after ``reset``): (n, 2) x, z,
    their rooms, and the counts of lattice points dropped (outside every room, in collision,
    not reachable from the start)."""
    bounds = [(r.min_x, r.max_x, r.min_z, r.max_z) for r in env.room_objs]
    xs = grid.axis(min(b[0] for b in bounds), max(b[1] for b in bounds))
    zs = grid.axis(min(b[2] for b in bounds), max(b[3] for b in bounds))
    lines = _shared_lines(bounds)
    points = {(float(x), float(z)) for x in xs for z in zs}
    for axis, v, lo, hi in lines:  # the doorway lines, at the lattice's other coordinate
        other = zs if axis == "x" else xs
        points |= {(v, float(c)) if axis == "x" else (float(c), v) for c in other if lo <= c <= hi}
    dropped = {"outside": 0, "collision": 0, "unreachable": 0}

    def on_line(x, z):
        return any(
            abs((x if a == "x" else z) - v) < 1e-9 and lo <= (z if a == "x" else x) <= hi for a, v, lo, hi in lines
        )

    def clear(x, z):
        return not env.intersect(env.agent, np.array([x, 0.0, z]), env.agent.radius)

    kept, rooms = [], []
    for x, z in sorted(points):
        room = DOORWAY if on_line(x, z) else env.room_of((x, 0.0, z))
        if room not in (*ROOMS, DOORWAY) or room == DOORWAY and not on_line(x, z):  # room_of: "doorway" = outside
            dropped["outside"] += 1
        elif not clear(x, z):
            dropped["collision"] += 1
        else:
            kept.append((x, z))
            rooms.append(room)
    pos = np.array(kept, np.float64).reshape(-1, 2)
    # reachable: joined to the start by straight steps of at most `spacing`, clear every 5 cm
    start = np.array([env.agent.pos[0], env.agent.pos[2]])
    if len(pos) == 0:
        raise ValueError(f"no candidate position on {grid}")
    first = int(np.argmin(np.linalg.norm(pos - start, axis=1)))
    if np.linalg.norm(pos[first] - start) > grid.spacing + 1e-9 or not _segment_clear(clear, start, pos[first]):
        raise ValueError(f"no candidate position of {grid} is one step from the start {start.tolist()}")
    seen, todo = {first}, [first]
    while todo:
        i = todo.pop()
        for j in np.flatnonzero(np.linalg.norm(pos - pos[i], axis=1) <= grid.spacing + 1e-9):
            if j not in seen and _segment_clear(clear, pos[i], pos[j]):
                seen.add(int(j))
                todo.append(int(j))
    keep = sorted(seen)
    dropped["unreachable"] = len(pos) - len(keep)
    return pos[keep], [rooms[i] for i in keep], dropped


def _segment_clear(clear: Callable[[float, float], bool], a: np.ndarray, b: np.ndarray) -> bool:
    n = max(int(math.ceil(np.linalg.norm(b - a) / 0.05)), 1)
    return all(clear(*(a + (b - a) * t)) for t in np.linspace(0, 1, n + 1)[1:-1])


def visibility(
    env, states: Sequence[dict], chunk: int = 1000, progress: Callable[[int, int], None] | None = None
) -> list[frozenset[str]]:
    """Visible objects of each state, through ``env.visibility_of_states`` in chunks of ``chunk``
    (``progress(done, total)`` after each)."""
    out: list[frozenset[str]] = []
    for i in range(0, len(states), chunk):
        out += env.visibility_of_states(states[i : i + chunk])
        if progress is not None:
            progress(len(out), len(states))
    return out


def compute_floors(
    env,
    grid: PoseGrid = PoseGrid(),
    progress: Callable[[str], None] | None = None,
    test_set: str = TEST_SET,
    env_id: str = ENV_ID,
) -> TestFloors:
    """The floors of ``env``'s test set on ``grid`` (``env``: an ``Explore3DEnv``, reset here with
    seed 0: the start pose, the TV off; ``env_id`` names it in the record)."""
    say = progress or (lambda msg: None)
    env.reset(seed=0)
    start = env.get_state()
    start_pose = (float(start["pos"][0]), float(start["pos"][2]), float(start["dir"]))
    goals = env.test_states(test_set)
    goal_rooms = tuple(env.room_of(g["pos"]) for g in goals)
    pos, pos_rooms, dropped = grid_positions(env, grid)
    dirs = grid.directions()
    states = [_state(x, z, d) for x, z in pos for d in dirs]
    pose_rooms = [r for r in pos_rooms for _ in dirs]
    counts = {r: pos_rooms.count(r) for r in (*ROOMS, DOORWAY)}
    say(f"{len(pos)} positions {counts}, dropped {dropped}; {len(dirs)} headings: {len(states)} poses")
    t0 = time.perf_counter()

    def tick(done, total):
        say(f"visibility {done}/{total} poses ({time.perf_counter() - t0:.1f} s)")

    goal_vis = env.visibility_of_states(goals)
    (start_vis,) = env.visibility_of_states([start])
    pose_vis = visibility(env, states, progress=tick)
    f1 = f1_matrix(goal_vis, pose_vis)  # (n_goals, n_poses)
    start_f1 = f1_matrix(goal_vis, [start_vis])[:, 0]
    m = floors_of_matrix(f1, pose_rooms, goal_rooms, start_f1)
    b = states[m.best_pose]
    return TestFloors(
        env_id=env_id,
        test_set=test_set,
        obs_shape=tuple(int(v) for v in env.observation_space.shape[:2]),
        min_pixels=int(env.min_pixels),
        grid=grid,
        grid_description=grid.describe(),
        n_positions=len(pos),
        n_poses=len(states),
        positions_by_room=counts,
        dropped_positions=dropped,
        goal_rooms=goal_rooms,
        start_pose=start_pose,
        best_single_pose=(float(b["pos"][0]), float(b["pos"][2]), float(b["dir"])),
        best_single_pose_room=pose_rooms[m.best_pose],
        best_single_pose_visible=tuple(sorted(pose_vis[m.best_pose])),
        floors=m.floors,
        by_goal_room=m.by_goal_room,
        per_goal={k: tuple(float(x) for x in v) for k, v in m.per_goal.items()},
    )


def pose_f1(env, pose: tuple[float, float, float], test_set: str = TEST_SET) -> np.ndarray:
    """(n_goals,) F1 of each test goal against one pose ``(x, z, dir)``, the TV off."""
    goal_vis = env.visibility_of_states(env.test_states(test_set))
    return f1_matrix(goal_vis, env.visibility_of_states([_state(*pose)]))[:, 0]


def format_table(floors: TestFloors) -> str:
    """A Markdown table: each floor's mean F1, over every goal and by goal room."""
    rooms = [r for r in ROOMS if r in floors.by_goal_room["start"]]
    n = {r: floors.goal_rooms.count(r) for r in rooms}
    head = "| floor | mean F1 | " + " | ".join(f"goals in {r} ({n[r]})" for r in rooms) + " |"
    rows = [head, "|" + "---|" * (2 + len(rooms))]
    for k in floors.floors:
        cells = " | ".join(f"{floors.by_goal_room[k][r]:.3f}" for r in rooms)
        rows.append(f"| {k} | {floors.floors[k]:.3f} | {cells} |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m grimgep.envs.explore3d_floors",
        description="Compute the floors of the Explore3D test set (visibility only) and write them as JSON.",
    )
    d = PoseGrid()
    p.add_argument("--spacing", type=float, default=d.spacing, help=f"metres between positions ({d.spacing})")
    p.add_argument("--margin", type=float, default=d.margin, help=f"metres from the outer walls ({d.margin})")
    p.add_argument("--headings", type=int, default=d.headings, help=f"directions per position ({d.headings})")
    p.add_argument("--out", type=Path, default=FLOORS_JSON, help="the JSON to write (the package's by default)")
    args = p.parse_args(argv)
    grid = PoseGrid(spacing=args.spacing, margin=args.margin, headings=args.headings)
    from grimgep.envs.explore3d import Explore3DEnv  # starts MiniWorld (headless)

    t0 = time.perf_counter()
    env = Explore3DEnv()
    try:
        floors = compute_floors(env, grid, progress=lambda msg: print(msg, flush=True))
    finally:
        env.close()
    wall = time.perf_counter() - t0
    save_floors(floors, args.out)
    x, z, h = floors.best_single_pose
    print(format_table(floors))
    print(
        f"best single pose: x={x:g} z={z:g} dir={math.degrees(h):g} deg ({floors.best_single_pose_room}), "
        f"sees {', '.join(floors.best_single_pose_visible) or 'nothing'}"
    )
    print(f"wrote {args.out} in {wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
