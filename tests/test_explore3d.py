"""Explore3D tests. MiniWorld allows one env per process: one module-scoped env here, and the
end-to-end run in a subprocess."""

import json
import math
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import grimgep  # noqa: F401
from grimgep.envs.explore3d import (
    CATEGORIES,
    LABELS,
    Explore3DEnv,
    entity_box,
    f1_batch,
    f1_score,
    labels_of_counts,
    outside_frustum,
)

pytestmark = pytest.mark.integration  # trainings, subprocesses, MiniWorld or sweeps

TV_FRONT = {"pos": np.array([1.8, 0.0, 1.6]), "dir": math.pi, "tv_on": False}  # 1.8 m from the TV, facing it
START = {"pos": np.array([3.0, 0.0, 4.2]), "dir": math.pi / 2, "tv_on": False}  # facing the clock, 4 m from the TV
PRESS = np.zeros(7, np.float32)
PRESS[6] = 1.0


@pytest.fixture(scope="module")
def env():
    e = Explore3DEnv()
    yield e
    e.close()


def test_check_env_and_registration(env):
    check_env(env, skip_render_check=True)
    spec = gym.spec("grimgep/Explore3D-v0")
    assert spec.max_episode_steps == 50
    obs, info = env.reset(seed=0)
    assert obs.shape == (48, 48, 3) and obs.dtype == np.uint8
    assert env.action_space.shape == (7,)
    assert info["room"] == "tv_room" and not info["tv_on"]
    assert env.tv_toggle == "anywhere" and env.min_pixels == 1  # the defaults: the paper's reading
    assert env.label_names == LABELS and len(LABELS) == 15 and "tv" not in LABELS


@pytest.mark.parametrize(
    "kwargs", [{"tv_toggle": "near"}, {"tv_toggle": None}, {"min_pixels": 0}, {"min_pixels": 1.5}, {"min_pixels": True}]
)
def test_bad_options_are_rejected(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):  # raised before any MiniWorld/GL state is made
        Explore3DEnv(**kwargs)


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    frames = [obs]
    for a in actions:
        frames.append(env.step(a)[0])
    return np.stack(frames)


def test_seeded_determinism_with_tv(env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 7)).astype(np.float32)
    actions[:, 4:6] = 0  # no turning (the TV toggles anywhere by default)
    a = rollout(env, 5, actions)
    env.reset(seed=5)
    env.set_state(TV_FRONT)
    first = [env.step(x)[0] for x in actions]
    env.reset(seed=5)
    env.set_state(TV_FRONT)
    second = [env.step(x)[0] for x in actions]
    assert np.array_equal(np.stack(first), np.stack(second))
    assert np.array_equal(a, rollout(env, 5, actions))


def test_tv_black_when_off_and_changing_when_on(env):
    env.reset(seed=1)
    off = env.set_state(TV_FRONT)
    still = np.zeros(7, np.float32)
    for _ in range(3):
        assert np.array_equal(env.step(still)[0], off)  # nothing changes while the TV is off
    assert env._tv_image is None
    press = still.copy()
    press[6] = 1.0
    on_frame, _, _, _, info = env.step(press)
    assert info["tv_on"] and not np.array_equal(on_frame, off)
    frames = [env.step(still)[0] for _ in range(60)]
    changes = sum(not np.array_equal(x, y) for x, y in zip([on_frame] + frames, frames))
    assert 1 <= changes <= 20  # a new image with probability 0.1 per step: about 6 in 60
    env.step(still)  # release
    off_again, _, _, _, info = env.step(press)
    assert not info["tv_on"] and np.array_equal(off_again, off)  # black again


FAR_STATES = (
    START,  # start: facing the clock
    {"pos": np.array([9.0, 0.0, 3.0]), "dir": math.pi, "tv_on": False},  # gallery, 9 m away
    {**TV_FRONT, "dir": 0.0},
)  # next to the TV, back turned


def test_toggle_anywhere_by_default(env):
    env.reset(seed=0)  # the start pose, toggle released
    *_, info = env.step(PRESS)
    assert info["tv_on"] and env._tv_image is not None
    *_, info = env.step(PRESS)  # held: not a new press
    assert info["tv_on"]
    env.step(-PRESS)
    *_, info = env.step(PRESS)
    assert not info["tv_on"] and env._tv_image is None
    for state in FAR_STATES:
        env.reset(seed=0)
        env.set_state(state)
        env.step(-PRESS)
        *_, info = env.step(PRESS)
        assert info["tv_on"], state


def test_toggle_reach_only_near_and_facing_the_tv(env):
    env.tv_toggle = "reach"
    try:
        for state in FAR_STATES:
            env.reset(seed=0)
            env.set_state(state)
            *_, info = env.step(PRESS)
            assert not info["tv_on"], state
        env.reset(seed=0)
        env.set_state(TV_FRONT)
        *_, info = env.step(PRESS)
        assert info["tv_on"]
    finally:
        env.tv_toggle = "anywhere"


def test_movement_is_collision_checked(env):
    env.reset(seed=0)
    env.set_state({"pos": np.array([3.0, 0.0, 1.0]), "dir": math.pi / 2, "tv_on": False})  # facing the north wall
    fwd = np.zeros(7, np.float32)
    fwd[0] = 1.0
    for _ in range(20):
        *_, info = env.step(fwd)
    assert info["pos"][2] > env.agent.radius - 1e-6  # stopped by the wall at z = 0


def test_test_set_f1(env):
    goals = env.test_states()
    assert len(goals) == 20
    vis = env.visibility_of_states(goals)
    assert all("tv" not in v and v for v in vis)
    shown = set().union(*vis)
    assert shown == set(env.objects) - {"tv"}  # every object but the TV
    np.testing.assert_array_equal(env.evaluate(goals, goals), np.ones(20))
    start = {"pos": np.array([3.0, 0.0, 4.2]), "dir": math.pi / 2, "tv_on": False}
    office = [g for g in goals if g["pos"][2] > 6]
    assert env.evaluate(office, [start] * len(office)).mean() < 0.2
    # batched and single versions agree
    finals = goals[1:] + goals[:1]
    np.testing.assert_allclose(env.evaluate(goals, finals), [env.evaluate_pair(g, f) for g, f in zip(goals, finals)])


def test_f1_counts_objects_seen_with_one_to_three_pixels(env):
    env.reset(seed=0)
    # from the start point: turned left by 35 / 32.5 degrees; the bench leaves the view
    goal_a = {"pos": START["pos"], "dir": math.radians(55.0), "tv_on": False}
    final_a = {"pos": START["pos"], "dir": math.radians(57.5), "tv_on": False}
    # in the TV room's south-west: the couch in full / at the view's edge
    goal_b = {"pos": np.array([1.5, 0.0, 4.5]), "dir": -math.pi, "tv_on": False}
    final_b = {"pos": np.array([1.5, 0.0, 4.5]), "dir": math.radians(-150.0), "tv_on": False}
    ca = counts_at(env, final_a["pos"], final_a["dir"])
    cb = counts_at(env, final_b["pos"], final_b["dir"])
    assert 1 <= ca["bench"] <= 3 and 1 <= cb["couch"] <= 3, (ca, cb)
    assert {n for n, c in ca.items() if c >= 4} == {"clock", "barrel", "impression"}
    assert {n for n, c in cb.items() if c} == {"couch"}
    ga, gb = counts_at(env, goal_a["pos"], goal_a["dir"]), counts_at(env, goal_b["pos"], goal_b["dir"])
    assert (
        {n for n, c in ga.items() if c}
        == {n for n, c in ga.items() if c >= 4}
        == {"clock", "barrel", "impression", "bench"}
    )
    assert {n for n, c in gb.items() if c >= 4} == {"couch"} and gb["couch"] > 100
    goals, finals = [goal_a, goal_b], [final_a, final_b]
    np.testing.assert_allclose(env.evaluate(goals, finals), [1.0, 1.0])  # min_pixels=1: bench and couch count
    env.min_pixels = 4
    try:
        # goal a: 4 objects, final a: 3 of them -> 2 * 3 / (4 + 3); final b: nothing visible -> 0
        np.testing.assert_allclose(env.evaluate(goals, finals), [6 / 7, 0.0])
    finally:
        env.min_pixels = 1


def test_f1_hand_computed_and_batched():
    assert f1_score(frozenset({"a", "b"}), frozenset({"a"})) == pytest.approx(2 / 3)
    assert f1_score(frozenset({"a"}), frozenset({"b"})) == 0.0
    assert f1_score(frozenset(), frozenset()) == 1.0
    rng = np.random.default_rng(0)
    names = ["clock", "couch", "box", "bench", "duckie"]
    sets = [frozenset(n for n in names if rng.random() < 0.4) for _ in range(200)]
    goals, finals = sets[:100], sets[100:]
    np.testing.assert_allclose(f1_batch(goals, finals), [f1_score(g, f) for g, f in zip(goals, finals)])


def counts_at(env, pos, d):
    env.agent.pos, env.agent.dir = np.array(pos, float), d
    return env.pixel_counts()


def test_visibility_hand_placed_cases(env):
    env.reset(seed=0)
    centre = counts_at(env, (3.0, 0.0, 4.2), math.pi / 2)
    assert centre["clock"] > 50 and centre["potted_plant"] == 0  # in front / in another room
    # behind a wall: from the TV room, facing the south wall where the plant is on the other side
    behind = counts_at(env, (4.6, 0.0, 4.0), -math.pi / 2)
    assert behind["potted_plant"] == 0
    # very close: 0.6 m from a painting it fills most of the view; 0.8 m from the office chair
    close = counts_at(env, (11.4, 0.0, 3.0), 0.0)
    assert close["starry_night"] > 0.5 * 48 * 48
    chair = counts_at(env, (2.2, 0.0, 8.8), -math.pi / 2)
    assert chair["office_chair"] > 0.03 * 48 * 48
    # below the view: 0.9 m from the 0.6 m tall box, the camera (1.5 m high, 60 degrees) misses it
    low = counts_at(env, (5.0, 0.0, 10.1), -math.pi / 2)
    assert low["box"] == 0
    # at the edge of the view: turned by the half field of view, the clock is partly visible
    half_fov = math.radians(env.agent.cam_fov_y) / 2
    edge = counts_at(env, (3.0, 0.0, 4.2), math.pi / 2 + half_fov)
    assert 0 < edge["clock"] < centre["clock"]
    assert "clock" in frozenset(n for n, c in edge.items() if c >= env.min_pixels)
    gone = counts_at(env, (3.0, 0.0, 4.2), math.pi / 2 + 2.2 * half_fov)
    assert gone["clock"] == 0


def test_culled_counts_equal_the_counts_of_drawing_every_object(env):
    """Objects outside the view frustum are not drawn: on 400 poses over the whole map, TV on and
    off, every count is the one of drawing all 14 objects, and most objects were skipped."""
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    skipped = seen = 0
    for x, z, d, on in zip(
        rng.uniform(0.3, 11.7, 400), rng.uniform(0.3, 11.7, 400), rng.uniform(-4, 4, 400), rng.random(400) < 0.5
    ):
        env.agent.pos, env.agent.dir, env.tv_on = np.array([x, 0.0, z]), d, bool(on)
        culled, drawn = env.pixel_counts(cull=True), env.pixel_counts(cull=False)
        assert culled == drawn, (x, z, d, on)
        skipped += sum(culled[n] == 0 for n in culled)
        seen += sum(c > 0 for c in culled.values())
    assert seen > 200 and skipped > 0.5 * 400 * len(env.objects)


def test_outside_frustum_by_hand():
    clip = np.eye(4)  # the clip volume is the cube [-1, 1]^3 (w = 1)
    box = lambda lo, hi: np.array(
        [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    boxes = np.stack([
        box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)),  # inside
        box((2.0, 0.0, 0.0), (3.0, 0.5, 0.5)),  # beyond x = w
        box((0.5, -0.2, -0.2), (2.0, 0.2, 0.2)),  # across x = w: partly inside
        box((-0.5, -3.0, -0.5), (0.5, -1.5, 0.5)),  # beyond y = -w
        box((1.0, 0.0, 0.0), (2.0, 0.5, 0.5)),  # touching x = w: kept
        box((2.0, 2.0, 0.0), (3.0, -2.0, 0.5)),  # beyond x = w, across y
    ])  # fmt: skip
    np.testing.assert_array_equal(outside_frustum(boxes, clip), [False, True, False, True, False, True])
    behind = np.stack([box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))]) * np.array([1, 1, 1, -1.0])  # w < 0 everywhere
    assert outside_frustum(behind, clip).tolist() == [True]


def test_entity_box_holds_the_drawn_vertices(env):
    env.reset(seed=0)
    frame = env.objects["clock"]  # an ImageFrame on the north wall, facing +z (dir -pi/2)
    corners = entity_box(frame)[:, :3]
    np.testing.assert_allclose(corners.min(0), frame.pos - [frame.width / 2, frame.height / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(corners.max(0), frame.pos + [frame.width / 2, frame.height / 2, frame.depth], atol=1e-12)
    for name, ent in env.objects.items():  # every mesh vertex, as MeshEnt.render places it, lies in its box
        if hasattr(ent, "mesh"):
            c, s = math.cos(ent.dir), math.sin(ent.dir)
            verts = np.concatenate([np.asarray(v.vertices).reshape(-1, 3) for v in ent.mesh.vlists])
            world = ent.scale * verts @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T + ent.pos
            box = entity_box(ent)[:, :3]
            assert (world >= box.min(0) - 1e-6).all() and (world <= box.max(0) + 1e-6).all(), name


def rss_kib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def test_no_memory_growth_over_2000_visibility_calls(env):
    env.reset(seed=0)
    for _ in range(500):
        env.pixel_counts()
    before = rss_kib()
    for _ in range(2_000):
        env.pixel_counts()
    # A new frame buffer per call, never freed, grew the process by 192 MB per 1,000 calls
    # (measured); 8 MiB over 2,000 calls catches any leak of 4 KiB or more per call, while the
    # allocator's own steps stay below it (one CI run measured 2,180 KiB of them over 20,000 calls).
    assert rss_kib() - before < 8192  # KiB


def test_lazy_categories(env):
    env.reset(seed=0)
    v = np.array([[3.0, 4.2, math.pi / 2, 0.0], [1.8, 1.6, math.pi, 0.0], [1.8, 1.6, math.pi, 1.0]], np.float32)
    cats = [CATEGORIES[i] for i in env.categories_of_vectors(v)]
    assert cats == ["clock", "tv_off", "tv_on"]
    labels = env.labels_of_vectors(v)
    assert labels.shape == (3, len(LABELS)) and labels.dtype == bool
    assert [{LABELS[j] for j in np.flatnonzero(row)} for row in labels] == [{"clock", "barrel"}, {"tv_off"}, {"tv_on"}]


def label_set(labels):
    return {LABELS[j] for j in np.flatnonzero(labels)}


def test_rooms_of_vectors(env):
    e = env.unwrapped
    vectors = np.array(
        [[3.0, 4.2, 0.0, 0.0], [9.0, 3.0, 1.0, 1.0], [3.0, 9.0, 2.0, 0.0], [6.0, 3.0, 0.0, 0.0], [3.0, 6.0, 0.0, 0.0]],
        np.float32,
    )
    # the start pose, the gallery, the office; x = 6 and z = 6 lie on shared walls: the first room listed
    assert [e.room_names[i] for i in e.rooms_of_vectors(vectors)] == [
        "tv_room",
        "gallery",
        "office",
        "tv_room",
        "tv_room",
    ]


def test_labels_of_counts_hand_made():
    counts = {n: 0 for n in ("tv", "clock", "couch", "barrel")}
    one_px_tv = {**counts, "tv": 1, "clock": 300}
    assert label_set(labels_of_counts(one_px_tv, True, 1)) == {"clock", "tv_on"}
    assert label_set(labels_of_counts(one_px_tv, False, 1)) == {"clock", "tv_off"}
    assert label_set(labels_of_counts(one_px_tv, True, 4)) == {"clock"}  # v0's threshold misses it
    # the exclusive category keeps the object covering most pixels
    env_like = type("E", (), {"min_pixels": 1, "tv_on": True})()
    assert Explore3DEnv.category_of_counts(env_like, one_px_tv) == "clock"
    at_threshold = {**counts, "couch": 4, "barrel": 3}
    assert label_set(labels_of_counts(at_threshold, True, 4)) == {"couch"}
    assert label_set(labels_of_counts(at_threshold, True, 1)) == {"couch", "barrel"}
    assert not labels_of_counts(counts, True, 1).any()
    assert labels_of_counts({}, False, 1).shape == (len(LABELS),)  # missing objects count 0 pixels


# The TV at the left edge of the view from the TV room's east side: a 10-pixel sliver beside the clock.
SMALL_TV = (4.5, 3.5, math.radians(120.0))


def test_small_active_tv_is_labelled_but_not_the_category(env):
    env.reset(seed=0)
    x, z, d = SMALL_TV
    c = counts_at(env, (x, 0.0, z), d)
    assert 1 <= c["tv"] <= 30 and c["clock"] > 10 * c["tv"], c
    keep = env.get_state()
    v = np.array([[x, z, d, 1.0], [x, z, d, 0.0]], np.float32)
    labels = env.labels_of_vectors(v)
    assert label_set(labels[0]) == {"clock", "tv_on"} and label_set(labels[1]) == {"clock", "tv_off"}
    assert [CATEGORIES[i] for i in env.categories_of_vectors(v)] == ["clock", "clock"]
    now = env.get_state()  # the pose and TV are restored
    assert np.array_equal(now["pos"], keep["pos"]) and now["dir"] == keep["dir"] and now["tv_on"] == keep["tv_on"]
    # info carries the same labels when asked for visibility
    env.info_visibility = True
    try:
        env.set_state({"pos": np.array([x, 0.0, z]), "dir": d, "tv_on": False})
        env.step(-PRESS)
        *_, info = env.step(PRESS)  # turns the TV on from here (toggle anywhere)
        assert info["tv_on"] and info["category"] == "clock"
        assert label_set(info["labels"]) == {"clock", "tv_on"} and info["visible"] == {"clock", "tv"}
    finally:
        env.info_visibility = False


def test_tiny_grim_countbased_pretrained_run_on_explore3d(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "grimgep.cli",
        "train",
        "tiny",
        "--env-id",
        "grimgep/Explore3D-v1",  # no --test-sets: the env's own ("objects"), not PlaygroundRGB's
        "--sampler.name",
        "grim-countbased",
        "--grim.clustering.embedder",
        "pretrained",
        "--grim.clustering.n-clusters",
        "3",
        "--grim.clustering.pca-dim",
        "5",
        "--eval-parallel",
        "4",
        "--run-dir",
        str(tmp_path / "run"),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "run folder" in out.stdout
    from grimgep.training import runs

    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    assert [r["epoch"] for r in rows] == ["1", "2"] and rows[-1]["test_objects"] != ""
    assert json.loads((tmp_path / "run" / runs.CONFIG).read_text())["test_sets"] == ["objects"]
    last = rows[-1]  # the finer measures of the evaluation and of where the agent went
    for room in ("tv_room", "gallery", "office"):  # every room holds test goals; none stands in a doorway
        assert 0 <= float(last[f"eval_objects_room_{room}"]) <= 1
    assert "eval_objects_room_doorway" not in last
    assert 0 <= float(last["eval_objects_in_goal_room"]) <= 1 and float(last["eval_objects_distance"]) >= 0
    assert 0 <= float(last["eval_objects_heading_deg"]) <= 180
    for r in rows:
        for col in ("stored_outside_start", "stored_episodes_left_start", "episodes_left_start"):
            assert 0 <= float(r[col]) <= 1, col
    assert 0 < float(rows[-1]["grim_room_purity"]) <= 1  # cluster quality from the 3D ground truth
    for r in rows:  # the goals' rooms: one room (or the doorway) per goal
        shares = [float(r[f"goal_room_{room}"]) for room in ("tv_room", "gallery", "office", "doorway")]
        assert sum(shares) == pytest.approx(1.0) and all(0 <= s <= 1 for s in shares)
    for r in rows:  # whether an episode left the TV room, by its goal's room (NaN: no such goal this epoch)
        for col in ("left_start_goal_outside", "left_start_goal_inside"):
            assert r[col] == "" or 0 <= float(r[col]) <= 1, col
    rec = runs.read_jsonl(tmp_path / "run" / runs.CLUSTERS)[-1]
    assert rec["rooms"] == ["tv_room", "gallery", "office", "doorway"] and len(rec["tv_on_fraction"]) == 3
    # every stored goal candidate counted by cluster and room: the clusters' sizes exactly
    assert [sum(c) for c in rec["room_counts"]] == rec["sizes"] and all(len(c) == 4 for c in rec["room_counts"])


def test_building_the_env_prints_no_msaa_fallback_line():
    """MiniWorld's "Falling back to num_samples=4" (once per env on Mesa's llvmpipe) is dropped;
    other output is not (the print after construction is kept)."""
    code = "import gymnasium as gym, grimgep; e = gym.make('grimgep/Explore3D-v1'); print('built'); e.close()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "built" in out.stdout and "Falling back" not in out.stdout


BAD_INPUTS = [  # (call on the env, text the ValueError must hold)
    (lambda e: e.step(np.array([np.nan, 0, 0, 0, 1.0, 0, 1.0])), "action must be finite"),
    (lambda e: e.step(np.full(7, np.inf)), "action must be finite"),
    (lambda e: e.step("forward"), "action must be 7 numbers"),
    (lambda e: e.step(np.zeros(3)), "action must have shape (7,)"),
    (lambda e: e.set_state(None), "state must be a dict with pos, dir and tv_on"),
    (lambda e: e.set_state({"pos": [1.0, 0.0]}), "state must be a dict with pos, dir and tv_on"),
    (lambda e: e.set_state({"pos": [1.0, 0.0], "dir": 0.0, "tv_on": False}), "state pos must be 3 finite numbers"),
    (lambda e: e.set_state({"pos": [np.nan, 0.0, 1.0], "dir": 0.0, "tv_on": False}), "state pos must be 3 finite"),
    (lambda e: e.set_state({"pos": ["a", 0.0, 1.0], "dir": 0.0, "tv_on": False}), "state pos must be 3 numbers"),
    (lambda e: e.set_state({**START, "tv_image": np.zeros((4, 4))}), "tv_image must be None or a uint8"),
    (lambda e: e.render_state(None), "state must be a dict"),
]


@pytest.mark.parametrize("k", range(len(BAD_INPUTS)))
def test_bad_input_raises_and_leaves_the_env_unchanged(env, k):
    call, expected = BAD_INPUTS[k]
    env.reset(seed=0)
    for _ in range(3):
        env.step(PRESS)  # the TV on: its image is part of the state
    state, steps, obs = env.get_state(), env.step_count, env.render_obs()
    with pytest.raises(ValueError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        call(env)
    after = env.get_state()
    np.testing.assert_array_equal(after["pos"], state["pos"])
    assert (after["dir"], after["tv_on"], env.step_count) == (state["dir"], state["tv_on"], steps)
    np.testing.assert_array_equal(env.render_obs(), obs)


@pytest.mark.parametrize("when", ["starting envs", "training"])
def test_killed_trainer_leaves_no_env_worker(tmp_path, when):
    """SIGKILL a 3D training while its MiniWorld env processes start, or mid-run: they end with it."""
    import signal
    import time

    from procs import session_processes, wait_until_gone

    from grimgep.training import runs

    cmd = [
        sys.executable,
        "-m",
        "grimgep.cli",
        "train",
        "tiny",
        "--env-id",
        "grimgep/Explore3D-v1",
        "--test-sets",
        "objects",
        "--eval-parallel",
        "2",
        "--epochs",
        "50",
        "--run-dir",
        str(tmp_path / "run"),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 300
        metrics = tmp_path / "run" / runs.METRICS
        while time.time() < deadline:
            assert proc.poll() is None, "the run ended early"
            if when == "training" and metrics.exists() and runs.read_metrics(metrics):
                break
            if when == "starting envs" and len(session_processes(proc.pid)) >= 3:  # the trainer and 2 env workers
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the trainer only
        proc.wait()
        assert wait_until_gone(proc.pid, timeout=60) == []  # env workers notice once their imports are done
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
