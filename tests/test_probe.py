"""The learnability probe: ground-truth goals over the test sets' regions, and a run with them."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from grimgep.envs.playground import OBJECT, START, SUCCESS_TOLERANCE, PlaygroundRGBEnv
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train
from grimgep.training.probe import GroundTruthProbe


def test_playground_probe_states_cover_the_test_regions():
    env = PlaygroundRGBEnv()
    states = env.probe_states(400, np.random.default_rng(0))
    rooms = np.array([s.room for s in states])
    assert set(rooms.tolist()) == {START, OBJECT}
    assert 0.4 < np.mean(rooms == OBJECT) < 0.6
    objects = np.stack([s.objects for s in states if s.room == OBJECT])  # (m, 2, 2)
    assert np.abs(objects).max() <= 0.55 + SUCCESS_TOLERANCE
    assert objects.std() > 0.3  # moved, not at their initial places
    grippers = np.stack([s.gripper for s in states if s.room == START])
    assert np.abs(grippers).max() <= 0.9 and grippers.std() > 0.4
    assert all(np.all(s.gripper == 0) for s in states if s.room == OBJECT)  # as the Object-room test goals
    assert not any(s.tv_on for s in states)
    # the same generator state gives the same goals
    again = env.probe_states(400, np.random.default_rng(0))
    assert all(np.array_equal(a.objects, b.objects) and a.room == b.room for a, b in zip(states, again))


def test_probe_goals_are_rendered_with_their_ground_truth():
    env = gym.make("grimgep/PlaygroundRGB-v1", height=48, width=48).unwrapped
    goals = GroundTruthProbe(env).goals(20, np.random.default_rng(1))
    assert goals.images.shape == (20, 48, 48, 3) and goals.images.dtype == np.uint8
    states = env.probe_states(20, np.random.default_rng(1))
    want = [env.categories.index("object" if s.room == OBJECT else "start") for s in states]
    np.testing.assert_array_equal(goals.categories, want)
    np.testing.assert_array_equal(goals.labels, np.eye(len(env.categories), dtype=bool)[want])
    np.testing.assert_array_equal(goals.rooms, [s.room for s in states])  # the room each goal's state is in
    np.testing.assert_array_equal(goals.images[0], env.render_state(states[0]))


def test_probe_needs_an_env_that_draws_probe_states():
    class Bare:
        def render_state(self, s):
            return s

    with pytest.raises(ValueError, match="probe_states, truth_of_states"):
        GroundTruthProbe(Bare())


def test_probe_refuses_grimgep():
    cfg = dataclasses.replace(config_mod.tiny(), probe=True)
    cfg.sampler = dataclasses.replace(cfg.sampler, name="grim-countbased")
    with pytest.raises(ValueError, match="--probe replaces the exploration goals"):
        cfg.validate()


@pytest.mark.integration
def test_tiny_probe_run_draws_goals_in_both_test_regions(tmp_path):
    cfg = dataclasses.replace(config_mod.tiny(), probe=True, epochs=3)
    train(cfg, tmp_path / "run", progress=False)
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    frac = {c: np.mean([float(r[f"goal_frac_{c}"]) for r in rows]) for c in ("start", "object", "tv_on")}
    assert frac["object"] > 0 and frac["start"] > 0 and frac["tv_on"] == 0
    assert frac["object"] + frac["start"] == pytest.approx(1.0)
    # the goals' rooms are logged as for stored goals: the Start room's share is the start category's
    room = {r: [float(row[f"goal_room_{r}"]) for row in rows] for r in ("start", "object", "tv")}
    assert room["start"] == [float(row["goal_frac_start"]) for row in rows] and set(room["tv"]) == {0.0}
    assert config_mod.load(tmp_path / "run" / runs.CONFIG).probe is True


@pytest.mark.integration
def test_explore3d_probe_states_spread_over_the_three_rooms():
    env = gym.make("grimgep/Explore3D-v1", height=48, width=48).unwrapped
    try:
        states = env.probe_states(60, np.random.default_rng(0))
        rooms = {env.room_of(s["pos"]) for s in states}
        assert rooms == {"tv_room", "gallery", "office"}
        cats, labels, room_idx = env.truth_of_states(states[:5])
        assert cats.shape == (5,) and labels.shape == (5, len(env.label_names))
        np.testing.assert_array_equal(room_idx, [env.room_names.index(env.room_of(s["pos"])) for s in states[:5]])
        np.testing.assert_array_equal(
            cats, env.categories_of_vectors(np.array([[s["pos"][0], s["pos"][2], s["dir"], 0.0] for s in states[:5]]))
        )
    finally:
        env.close()


def _landscape():
    import bench_modules

    return bench_modules.load("reward_landscape", "studies")


def test_landscape_pixel_distance_matches_a_naive_loop():
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 256, (4, 6, 5, 3), np.uint8), rng.integers(0, 256, (3, 6, 5, 3), np.uint8)
    want = [[np.sqrt(np.sum((ai.astype(float) / 255 - bj.astype(float) / 255) ** 2)) for bj in b] for ai in a]
    np.testing.assert_allclose(_landscape().pixel_distance(a, b), want, rtol=1e-9)


def test_landscape_walk_is_the_path_the_env_takes_east_through_the_door():
    lm = _landscape()
    states, x, first_object = lm.walk_states(0.15)
    env = PlaygroundRGBEnv()
    env.reset(seed=0)
    for s in states[:first_object]:  # stepping east at full speed visits the walk's Start-room points
        assert env.get_state().room == START and env.get_state().gripper[0] == pytest.approx(s.gripper[0])
        env.step(np.array([1.0, 0.0, -1.0]))
    assert env.get_state().room == OBJECT  # the next step is through the door, at the walk's entry point
    assert env.get_state().gripper[0] == pytest.approx(states[first_object].gripper[0])
    assert np.all(np.diff(x) > 0) and states[-1].room == OBJECT and states[-1].gripper[0] == 0


def test_landscape_v1_goals_are_nearer_the_start_room_and_v2_goals_the_object_room():
    lm = _landscape()
    v1, v2 = lm.pixel_landscape("grimgep/PlaygroundRGB-v1"), lm.pixel_landscape("grimgep/PlaygroundRGB-v2")
    assert v1["goals_nearer_object_room"] == 0 and v1["best_pixel_start_room"] > v1["best_pixel_object_room"]
    assert v2["goals_nearer_object_room"] == 25 and v2["best_pixel_object_room"] > v2["best_pixel_start_room"]


@pytest.mark.integration
def test_landscape_reads_a_run(tmp_path):
    train(dataclasses.replace(config_mod.tiny(), epochs=2), tmp_path / "run", progress=False)
    res = _landscape().measure(tmp_path / "run")
    P = len(res["x"])
    assert res["epoch"] == 2 and all(len(res[k]) == P for k in ("reward_mean", "q_mean", "action_x_mean"))
    assert all(lo <= m <= hi for lo, m, hi in zip(res["reward_min"], res["reward_mean"], res["reward_max"]))
    assert sum(res["buffer_room_share"].values()) == pytest.approx(1.0)
    # finer scores of the same 25 test episodes: success needs both objects in place, in the room
    assert res["test_objects_in_place"] <= res["test_end_in_object_room"]
    assert res["test_success"] <= res["test_objects_in_place"]
