"""Floors of the Explore3D test set: the pure math on hand-built matrices, the stored record, and
(integration, MiniWorld in subprocesses: one env per process) a recomputation on a coarse grid."""

import json
import math
import pathlib
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from grimgep.envs import explore3d_floors as fl
from grimgep.envs.explore3d_goals import TEST_POSES

ROOT = pathlib.Path(__file__).resolve().parents[1]
COARSE = ["--spacing", "1.2", "--headings", "4"]  # a sub-grid of the default one: 0.6 + 1.2 k, 4 of the 16 headings


def naive_f1(g: frozenset, f: frozenset) -> float:
    if not g and not f:
        return 1.0
    tp = len(g & f)
    return 0.0 if tp == 0 else 2 * (tp / len(f)) * (tp / len(g)) / (tp / len(f) + tp / len(g))


# -- (b) the pure math ---------------------------------------------------------------------------------------

F1 = np.array(
    [
        [1.0, 0.5, 0.0, 0.2],
        [0.0, 0.4, 1.0, 0.0],
        [0.5, 0.0, 0.6, 0.1],
    ]
)  # 3 goals x 4 poses
POSE_ROOMS = ["tv_room", "tv_room", "gallery", "office"]
GOAL_ROOMS = ["tv_room", "gallery", "gallery"]
START_F1 = np.array([0.5, 0.0, 0.25])


def test_floors_of_a_hand_built_matrix():
    m = fl.floors_of_matrix(F1, POSE_ROOMS, GOAL_ROOMS, START_F1)
    # pose means: 0.5, 0.3, 1.6 / 3, 0.1 -> pose 2; per room: the max of each row over the room's columns
    assert m.best_pose == 2
    want = {
        "start": 0.75 / 3,
        "best_single_pose": 1.6 / 3,
        "best_in_tv_room": (1.0 + 0.4 + 0.5) / 3,
        "best_in_gallery": 1.6 / 3,
        "best_in_office": 0.3 / 3,
    }
    assert list(m.floors) == list(fl.FLOOR_NAMES)
    assert m.floors == pytest.approx(want)
    by = {
        "start": {"tv_room": 0.5, "gallery": 0.125},
        "best_single_pose": {"tv_room": 0.0, "gallery": 0.8},
        "best_in_tv_room": {"tv_room": 1.0, "gallery": 0.45},
        "best_in_gallery": {"tv_room": 0.0, "gallery": 0.8},
        "best_in_office": {"tv_room": 0.2, "gallery": 0.05},
    }
    assert set(m.by_goal_room) == set(by)
    for k, v in by.items():
        assert m.by_goal_room[k] == pytest.approx(v), k  # no office goal: no office entry
    np.testing.assert_array_equal(m.per_goal["best_in_tv_room"], [1.0, 0.4, 0.5])
    np.testing.assert_array_equal(m.per_goal["best_single_pose"], F1[:, 2])


def test_a_doorway_pose_counts_for_the_best_single_pose_only():
    f1 = np.array([[0.2, 0.9, 0.1, 0.3], [0.2, 0.9, 0.1, 0.3]])
    m = fl.floors_of_matrix(f1, ["tv_room", "doorway", "gallery", "office"], ["tv_room"] * 2, np.zeros(2))
    assert m.best_pose == 1 and m.floors["best_single_pose"] == pytest.approx(0.9)
    assert m.floors["best_in_tv_room"] == pytest.approx(0.2) and m.floors["best_in_office"] == pytest.approx(0.3)


def test_first_of_equal_poses_is_the_best():
    f1 = np.array([[0.0, 0.5, 0.5, 0.5]])
    assert fl.floors_of_matrix(f1, POSE_ROOMS, ["office"], np.zeros(1)).best_pose == 1


@pytest.mark.parametrize(
    "args, match",
    [
        ((F1, POSE_ROOMS[:3], GOAL_ROOMS, START_F1), "pose_rooms"),
        ((F1, POSE_ROOMS, GOAL_ROOMS[:2], START_F1), "pose_rooms"),
        ((F1, POSE_ROOMS, GOAL_ROOMS, START_F1[:2]), "pose_rooms"),
        ((F1[:, :0], [], GOAL_ROOMS, START_F1), "non-empty"),
        ((F1, ["tv_room", "tv_room", "gallery", "gallery"], GOAL_ROOMS, START_F1), "office"),
    ],
)
def test_floors_of_matrix_rejects_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        fl.floors_of_matrix(*args)


def test_f1_matrix_equals_a_naive_loop():
    rng = np.random.default_rng(0)
    names = ["clock", "couch", "box", "bench", "duckie", "tv"]
    sets = [frozenset(n for n in names if rng.random() < 0.35) for _ in range(70)]
    goals, poses = sets[:20], sets[20:]
    assert frozenset() in goals + poses  # the empty case is covered
    got = fl.f1_matrix(goals, poses)
    assert got.shape == (20, 50)
    np.testing.assert_allclose(got, [[naive_f1(g, p) for p in poses] for g in goals], rtol=1e-12, atol=0)
    assert fl.f1_matrix([frozenset()], [frozenset(), frozenset({"box"})]).tolist() == [[1.0, 0.0]]


def test_pose_grid():
    g = fl.PoseGrid()
    assert (g.spacing, g.margin, g.headings) == (0.4, 0.6, 16)
    xs = g.axis(0, 12)
    assert len(xs) == 28 and xs[0] == 0.6 and xs[-1] == 11.4 and 4.2 in xs
    np.testing.assert_allclose(np.diff(xs), 0.4)
    assert fl.PoseGrid(spacing=1.2).axis(0, 12).tolist() == [0.6, 1.8, 3.0, 4.2, 5.4, 6.6, 7.8, 9.0, 10.2, 11.4]
    np.testing.assert_allclose(fl.PoseGrid(headings=4).directions(), [0, math.pi / 2, math.pi, 3 * math.pi / 2])
    # every test goal is a pose of the default grid (so each goal's own room scores it 1)
    d = g.directions()
    for x, z, h in TEST_POSES:
        assert x in xs and z in xs and np.min(np.abs(d - h)) < 1e-4, (x, z, h)
    assert "0.4 m" in g.describe() and "16 headings" in g.describe()


@pytest.mark.parametrize("kw", [{"spacing": 0}, {"spacing": float("nan")}, {"margin": -0.1}, {"headings": 0}])
def test_pose_grid_rejects_bad_values(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        fl.PoseGrid(**kw)


def test_shared_lines():
    bounds = [(0, 6, 0, 6), (6, 12, 0, 6), (0, 6, 6, 12)]  # TV room, Gallery, Office
    assert sorted(fl._shared_lines(bounds)) == [("x", 6, 0, 6), ("z", 6, 0, 6)]  # gallery-office: a corner only


# -- the stored record ---------------------------------------------------------------------------------------


def test_stored_floors_load_round_trip_and_add_up():
    f = fl.load_floors()
    assert f == fl.TestFloors.from_dict(json.loads(json.dumps(f.to_dict())))
    assert f.to_dict() == json.loads(fl.FLOORS_JSON.read_text())
    assert f.grid == fl.PoseGrid() and f.env_id == "grimgep/Explore3D-v1" and f.test_set == "objects"
    assert f.obs_shape == (48, 48) and f.min_pixels == 1 and len(f.goal_rooms) == len(TEST_POSES) == 20
    assert list(f.floors) == list(fl.FLOOR_NAMES) and f.grid_description == f.grid.describe()
    assert f.n_poses == f.n_positions * f.grid.headings == f.n_positions * 16
    assert sum(f.positions_by_room.values()) == f.n_positions
    rooms = np.array(f.goal_rooms)
    for k in fl.FLOOR_NAMES:
        v = np.array(f.per_goal[k])
        assert f.floors[k] == float(np.mean(v)) == f.floor(k)
        for r in fl.ROOMS:
            assert f.by_goal_room[k][r] == float(np.mean(v[rooms == r])) == f.floor(k, r)
    # the start pose and every goal pose are in the grid: the maxima bound them
    assert f.start_pose == (3.0, 4.2, math.pi / 2)
    assert f.floors["start"] <= f.floors["best_single_pose"] <= max(f.floors[f"best_in_{r}"] for r in fl.ROOMS)
    assert all(a <= b for a, b in zip(f.per_goal["start"], f.per_goal["best_in_tv_room"]))
    for r in fl.ROOMS:
        assert f.by_goal_room[f"best_in_{r}"][r] == 1.0  # a goal's own pose is a pose of its room
    assert f.best_single_pose_room in fl.ROOMS + (fl.DOORWAY,) and "tv" not in f.best_single_pose_visible
    assert "| best_in_office |" in fl.format_table(f)


def test_from_dict_rejects_other_records():
    d = fl.load_floors().to_dict()
    with pytest.raises(ValueError, match="not a TestFloors record"):
        fl.TestFloors.from_dict({k: v for k, v in d.items() if k != "floors"})
    with pytest.raises(ValueError, match="schema"):
        fl.TestFloors.from_dict({**d, "schema": 99})
    with pytest.raises(KeyError, match="unknown floor"):
        fl.load_floors().floor("best")


def test_the_json_is_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert fl.FLOORS_JSON.name in cfg["tool"]["setuptools"]["package-data"]["grimgep.envs"]
    assert fl.FLOORS_JSON.parent == ROOT / "src" / "grimgep" / "envs"


# -- (a) recomputed with MiniWorld ---------------------------------------------------------------------------


@pytest.mark.integration
def test_command_on_a_coarse_grid_is_consistent_with_the_stored_floors(tmp_path):
    out = tmp_path / "coarse.json"
    cmd = [sys.executable, "-m", "grimgep.envs.explore3d_floors", *COARSE, "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "visibility " in res.stdout and "| best_single_pose |" in res.stdout and "wrote" in res.stdout
    coarse, stored = fl.load_floors(out), fl.load_floors()
    assert coarse.grid == fl.PoseGrid(spacing=1.2, headings=4) and coarse.n_poses == 4 * coarse.n_positions
    assert coarse.floors["start"] == stored.floors["start"]  # the start pose does not depend on the grid
    assert coarse.per_goal["start"] == stored.per_goal["start"]
    assert coarse.goal_rooms == stored.goal_rooms and coarse.start_pose == stored.start_pose
    for k in fl.FLOOR_NAMES[1:]:  # a sub-grid: its maxima are at most the default grid's
        assert coarse.floors[k] <= stored.floors[k], k
    for r in fl.ROOMS:
        assert all(a <= b for a, b in zip(coarse.per_goal[f"best_in_{r}"], stored.per_goal[f"best_in_{r}"])), r
    assert all(n > 0 for r, n in coarse.positions_by_room.items() if r in fl.ROOMS)


RECOMPUTE = """
import json, math
import numpy as np
from grimgep.envs import explore3d, explore3d_floors as fl

env = explore3d.Explore3DEnv()
try:
    stored = fl.load_floors()
    env.reset(seed=0)
    goals = env.test_states()
    start = env.get_state()
    out = {"rooms": list(explore3d.ROOMS), "start_pose": [start["pos"][0], start["pos"][2], start["dir"]]}
    best = fl.pose_f1(env, stored.best_single_pose)
    out["best"] = [float(np.mean(best)), best.tolist()]
    start_f1 = fl.pose_f1(env, stored.start_pose)
    out["start"] = [float(np.mean(start_f1)), start_f1.tolist()]
    out["evaluate_start"] = env.evaluate(goals, [start] * len(goals)).tolist()
    grid = fl.PoseGrid(spacing=1.2, headings=4)
    pos, rooms, dropped = fl.grid_positions(env, grid)
    out["clear"] = all(not env.intersect(env.agent, np.array([x, 0.0, z]), env.agent.radius) for x, z in pos)
    want = ["doorway" if 6.0 in (x, z) else env.room_of((x, 0.0, z)) for x, z in pos]
    out["rooms_ok"] = rooms == want and "doorway" in rooms and set(rooms) <= set(explore3d.ROOMS) | {"doorway"}
    states = [fl._state(x, z, d) for x, z in pos[::3] for d in grid.directions()]
    gv, pv = env.visibility_of_states(goals), fl.visibility(env, states, chunk=50)
    f1 = fl.f1_matrix(gv, pv)
    out["vs_loop"] = float(np.max(np.abs(f1 - [[explore3d.f1_score(g, p) for p in pv] for g in gv])))
    i, j = np.meshgrid(range(len(gv)), range(len(pv)), indexing="ij")
    batch = explore3d.f1_batch([gv[a] for a in i.ravel()], [pv[b] for b in j.ravel()]).reshape(f1.shape)
    out["vs_batch_equal"] = bool(np.array_equal(f1, batch))
    out["n_poses"], out["n_seen"] = len(pv), len(set(pv))
finally:
    env.close()
print(json.dumps(out))
"""


@pytest.mark.integration
def test_recomputed_start_and_best_pose_equal_the_stored_floors():
    res = subprocess.run([sys.executable, "-c", RECOMPUTE], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    stored = fl.load_floors()
    assert tuple(out["rooms"]) == fl.ROOMS
    assert tuple(out["start_pose"]) == stored.start_pose
    assert out["best"] == [stored.floors["best_single_pose"], list(stored.per_goal["best_single_pose"])]
    assert out["start"] == [stored.floors["start"], list(stored.per_goal["start"])]
    assert out["evaluate_start"] == list(stored.per_goal["start"])  # the env's own scoring of a do-nothing policy
    assert out["clear"] and out["rooms_ok"]
    assert out["vs_loop"] < 1e-12 and out["vs_batch_equal"]
    assert out["n_seen"] > 10  # the poses show varied sets: the comparison is not vacuous
