import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import grimgep
from grimgep.envs import playground as pg
from grimgep.envs.playground import CATEGORIES, PlaygroundRGBEnv, PlaygroundState


@pytest.mark.parametrize("env_id", [e for e in grimgep.ENV_IDS if "Playground" in e])
def test_check_env_registered(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=False)
    assert env.spec.max_episode_steps == 50


def test_check_env_with_render_mode_and_size():
    env = PlaygroundRGBEnv(height=64, width=40, render_mode="rgb_array")
    check_env(env)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, 40, 3) and obs.dtype == np.uint8
    assert np.array_equal(env.render(), obs)


def rollout(seed, actions):
    env = gym.make("grimgep/PlaygroundRGB-v1")
    obs, _ = env.reset(seed=seed)
    frames = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        frames.append(obs)
    return np.stack(frames)


def test_seeded_determinism_and_truncation():
    actions = np.random.default_rng(3).uniform(-1, 1, (50, 3)).astype(np.float32)
    assert np.array_equal(rollout(7, actions), rollout(7, actions))
    env = gym.make("grimgep/PlaygroundRGB-v1")
    env.reset(seed=0)
    for t in range(50):
        *_, term, trunc, _ = env.step(actions[t])
        assert not term
        assert trunc == (t == 49)


def make_in(state: PlaygroundState, seed=0, **kwargs) -> PlaygroundRGBEnv:
    env = PlaygroundRGBEnv(**kwargs)
    env.reset(seed=seed)
    env.set_state(state)
    return env


def test_tv_on_frames_change_tv_off_frames_do_not():
    env = make_in(PlaygroundState(room=pg.TV, gripper=pg.INITIAL_TV.copy()))
    still = np.array([0.0, 0.0, -1.0], np.float32)
    a, *_ = env.step(still)
    b, *_ = env.step(still)
    assert np.array_equal(a, b)  # TV off, nothing moved: identical frames
    on, *_, info = env.step(np.array([0, 0, 1], np.float32))  # close over the TV
    assert info["tv_on"] and info["category"] == "tv_on"
    frames = [on] + [env.step(still)[0] for _ in range(10)]
    changed = [not np.array_equal(x, y) for x, y in zip(frames, frames[1:])]
    assert all(changed)

    # background colours cycle through the fixed set of 5
    def dominant(f):
        colours, counts = np.unique(f.reshape(-1, 3), axis=0, return_counts=True)
        return tuple(int(c) for c in colours[np.argmax(counts)])

    assert {dominant(f) for f in frames} <= set(pg.TV_ON_BACKGROUNDS)


CLOSE = np.array([0, 0, 1], np.float32)


@pytest.mark.parametrize("where", [(0.0, -0.7), (-0.75, -0.75), (0.75, 0.75), (0.7, 0.0)])
def test_closing_anywhere_in_the_tv_room_turns_it_on(where):
    """v1 (the paper): "a TV that can be turned on by closing the gripper", anywhere in its room."""
    env = make_in(PlaygroundState(room=pg.TV, gripper=np.array(where)))
    assert np.max(np.abs(env.get_state().tv_pos - np.array(where))) > pg.TV_HALF.max()  # not over the TV
    *_, info = env.step(CLOSE)
    assert info["tv_on"]
    # v0's rule: only over the TV
    env = make_in(PlaygroundState(room=pg.TV, gripper=np.array(where)), tv_trigger="over")
    *_, info = env.step(CLOSE)
    assert not info["tv_on"] and info["category"] == "tv_off"
    env = make_in(PlaygroundState(room=pg.TV, gripper=pg.INITIAL_TV.copy()), tv_trigger="over")
    assert env.step(CLOSE)[-1]["tv_on"]


def test_closing_in_other_rooms_leaves_the_tv_off():
    for room in (pg.START, pg.OBJECT):
        env = make_in(PlaygroundState(room=room, gripper=np.array([0.0, 0.7])))
        *_, info = env.step(CLOSE)
        assert not info["tv_on"] and not env.get_state().tv_on


def test_registered_versions_differ_only_in_tv_rules():
    v0, v1 = gym.make("grimgep/PlaygroundRGB-v0").unwrapped, gym.make("grimgep/PlaygroundRGB-v1").unwrapped
    assert (v0.tv_trigger, v0.tv_on_needs_visible) == ("over", False)
    assert (v1.tv_trigger, v1.tv_on_needs_visible) == ("room", True)
    with pytest.raises(ValueError, match="tv_trigger"):
        PlaygroundRGBEnv(tv_trigger="anywhere")


def test_tv_goal_counts_when_the_active_tv_is_visible_even_partly():
    """ "Goals depicting the active TV": the TV on and at least one of its pixels in the image."""
    env = PlaygroundRGBEnv()
    env.reset(seed=0)
    tv = np.array([0.0, 0.0])
    # TV rect [-0.22, 0.22] x [-0.16, 0.16] -> pixels rows 20..28 (8), cols 18..30 (12) at 48x48
    base = PlaygroundState(room=pg.TV, tv_on=True, tv_pos=tv, tv_background=0, gripper=np.array([0.8, 0.8]))
    assert env.unwrapped._renderer.tv_pixels(base) == 8 * 12
    # the open gripper's square ([-0.25, 0.25]^2 around it) hides the whole TV: not a TV goal
    hidden = dataclasses.replace(base.copy(), gripper=tv.copy())
    assert env._renderer.tv_pixels(hidden) == 0 and env.category_of_state(hidden) == "tv_off"
    # shifted right by 0.3: the gripper covers x in [0.05, 0.55]; TV columns of x < 0.05 stay
    partly = dataclasses.replace(base.copy(), gripper=np.array([0.3, 0.0]))
    px = env._renderer.tv_pixels(partly)
    assert 0 < px < 8 * 12
    assert env.category_of_state(partly) == "tv_on"
    img = env.render_state(partly)  # the counted pixels are TV colours in the image
    tv_colours = np.all(img == pg.TV_FRAME, -1) | np.all(img == pg.TV_SCREEN_ON, -1)
    assert tv_colours.sum() == px
    # the closed gripper is smaller: it leaves a rim of the TV visible
    closed = dataclasses.replace(base.copy(), gripper=tv.copy(), closed=True)
    assert env._renderer.tv_pixels(closed) > 0 and env.category_of_state(closed) == "tv_on"
    # the TV off, or seen from another room, is never a TV-on goal
    assert env.category_of_state(dataclasses.replace(base.copy(), tv_on=False)) == "tv_off"
    assert env._renderer.tv_pixels(dataclasses.replace(base.copy(), room=pg.START)) == 0
    # v0 counted the hidden active TV too
    v0 = PlaygroundRGBEnv(tv_on_needs_visible=False)
    assert v0.category_of_state(hidden) == "tv_on"


def test_grasp_and_carry():
    start = PlaygroundState(room=pg.OBJECT, gripper=pg.INITIAL_OBJECTS[0].copy())
    env = make_in(start)
    _, _, _, _, info = env.step(np.array([0, 0, 1], np.float32))  # close over object 0
    assert env.get_state().held == 0
    for _ in range(3):
        _, _, _, _, info = env.step(np.array([1, 1, 1], np.float32))
    expected = pg.INITIAL_OBJECTS[0] + 3 * 0.15
    np.testing.assert_allclose(info["objects"][0], expected)
    np.testing.assert_allclose(info["objects"][1], pg.INITIAL_OBJECTS[1])  # untouched
    _, _, _, _, info = env.step(np.array([1, 0, -1], np.float32))  # open: release
    np.testing.assert_allclose(info["objects"][0], expected)
    assert env.get_state().held == -1
    # carried objects stay inside the room
    env.set_state(PlaygroundState(room=pg.OBJECT, gripper=pg.INITIAL_OBJECTS[1].copy()))
    env.step(np.array([0, 0, 1], np.float32))
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([1, 1, 1], np.float32))
    assert np.all(np.abs(info["objects"]) <= pg.INNER - pg.OBJECT_HALF + 1e-9)


def test_closed_gripper_moving_over_object_does_not_grasp():
    env = make_in(PlaygroundState(room=pg.OBJECT, gripper=np.array([-0.6, 0.6]), closed=True))
    for _ in range(4):
        env.step(np.array([0, -1, 1], np.float32))
    assert env.get_state().held == -1


@pytest.mark.parametrize(
    "room,dx,expected",
    [(pg.START, 1, "object"), (pg.START, -1, "tv"), (pg.OBJECT, -1, "start"), (pg.TV, 1, "start")],
)
def test_doors_change_room(room, dx, expected):
    env = make_in(PlaygroundState(room=room))
    rooms = []
    for _ in range(10):
        *_, info = env.step(np.array([dx, 0, -1], np.float32))
        rooms.append(info["room"])
    assert rooms[-1] == expected
    assert rooms[0] == pg.ROOM_NAMES[room]


def test_walls_block_outside_doors():
    env = make_in(PlaygroundState(room=pg.START, gripper=np.array([0.0, 0.7])))
    for _ in range(15):
        *_, info = env.step(np.array([1, 0, -1], np.float32))
    assert info["room"] == "start"
    assert info["gripper"][0] < pg.INNER


def test_object_room_has_no_east_door_and_tv_no_west_door():
    for room, dx in ((pg.OBJECT, 1), (pg.TV, -1)):
        env = make_in(PlaygroundState(room=room))
        for _ in range(15):
            *_, info = env.step(np.array([dx, 0, -1], np.float32))
        assert info["room"] == pg.ROOM_NAMES[room]


def test_object_test_set():
    env = gym.make("grimgep/PlaygroundRGB-v1").unwrapped
    goals = env.test_states("object")
    assert len(goals) == 25
    assert len({tuple(g.objects.ravel()) for g in goals}) == 25
    for g in goals:
        assert g.room == pg.OBJECT and not g.closed and np.all(g.gripper == 0)
        img = env.render_state(g)
        assert img.shape == (48, 48, 3)
    np.testing.assert_array_equal(env.evaluate(goals, goals), np.ones(25))
    initial = [PlaygroundState()] * 25
    np.testing.assert_array_equal(env.evaluate(goals, initial), np.zeros(25))
    # the initial Object-room layout reaches none of them either
    np.testing.assert_array_equal(env.evaluate(goals, [PlaygroundState(room=pg.OBJECT)] * 25), np.zeros(25))


def test_start_test_set():
    goals = PlaygroundRGBEnv.test_states("start")
    assert len(goals) == 25
    np.testing.assert_array_equal(pg.reached_batch(goals, goals), np.ones(25))
    centre = [PlaygroundState()] * 25
    assert pg.reached_batch(goals, centre).sum() == 1  # only the centre goal


def test_unknown_test_set_errors():
    with pytest.raises(ValueError, match="choose one of"):
        PlaygroundRGBEnv.test_states("kitchen")


def test_batched_evaluation_matches_single():
    rng = np.random.default_rng(0)
    goals = PlaygroundRGBEnv.test_states("object") + PlaygroundRGBEnv.test_states("start")
    finals = []
    for g in goals:
        f = g.copy()
        f.room = int(rng.choice([g.room, rng.integers(3)]))
        f.objects = f.objects + rng.uniform(-0.3, 0.3, (2, 2))
        f.gripper = f.gripper + rng.uniform(-0.3, 0.3, 2)
        finals.append(f)
    batched = pg.reached_batch(goals, finals)
    single = np.array([pg.reached(g, f) for g, f in zip(goals, finals)])
    np.testing.assert_array_equal(batched, single)
    assert 0 < batched.sum() < len(goals)  # the check is not vacuous
    with pytest.raises(ValueError, match="one final state per goal"):
        pg.reached_batch(goals, finals[:-1])


def test_info_categories_match_state():
    env = gym.make("grimgep/PlaygroundRGB-v1")
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(2000):
        *_, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        s = env.unwrapped.get_state()
        assert info["category"] == pg.category_of(s.room, s.tv_on, info["tv_pixels"] > 0)
        assert info["tv_pixels"] == env.unwrapped._renderer.tv_pixels(s)
        assert info["room"] == pg.ROOM_NAMES[s.room]
        seen.add(info["category"])
    assert {"start", "object", "tv_off", "tv_on"} <= seen  # random closing turns the TV on in its room


def test_set_state_roundtrip_renders_same_image():
    env = make_in(PlaygroundState())
    rng = np.random.default_rng(2)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    s = env.get_state()
    other = PlaygroundRGBEnv()
    other.reset(seed=99)
    np.testing.assert_array_equal(other.set_state(s), obs)
    np.testing.assert_array_equal(other.render_state(s), obs)


def test_v2_differs_from_v1_only_in_the_object_room_floor():
    v1, v2 = gym.make("grimgep/PlaygroundRGB-v1").unwrapped, gym.make("grimgep/PlaygroundRGB-v2").unwrapped
    assert v2.object_floor == pg.OBJECT_FLOOR_V2 and v1.object_floor == pg.FLOOR[pg.OBJECT]
    assert (v2.tv_trigger, v2.tv_on_needs_visible) == (v1.tv_trigger, v1.tv_on_needs_visible)
    # the same actions give the same states; images differ exactly where the Object room's floor shows
    rng = np.random.default_rng(0)
    v1.reset(seed=0), v2.reset(seed=0)
    v1.set_state(PlaygroundState(gripper=np.array([0.7, 0.0])))
    v2.set_state(PlaygroundState(gripper=np.array([0.7, 0.0])))
    actions = [np.array([1.0, 0.0, -1.0])] * 3 + list(rng.uniform(-1, 1, (40, 3)))
    object_steps = 0
    for a in actions:
        o1, *_, i1 = v1.step(a)
        o2, *_, i2 = v2.step(a)
        assert i1["room"] == i2["room"] and np.array_equal(i1["objects"], i2["objects"])
        differs = np.any(o1 != o2, axis=-1)  # (H, W)
        if i1["room"] == "object":
            object_steps += 1
            floor = np.all(o1 == pg.FLOOR[pg.OBJECT], axis=-1)
            assert np.array_equal(differs, floor) and np.all(o2[floor] == pg.OBJECT_FLOOR_V2)
        else:
            assert not differs.any()
    assert object_steps > 0  # the walk went through the door


def test_bad_arguments():
    with pytest.raises(ValueError, match="object_floor"):
        PlaygroundRGBEnv(object_floor=(0, 300, 0))
    with pytest.raises(ValueError, match="too small"):
        PlaygroundRGBEnv(height=4)
    with pytest.raises(ValueError, match="max_step"):
        PlaygroundRGBEnv(max_step=0)


def test_ground_truth_of_stored_categories():
    """PlaygroundRGB stores each state's category: labels are its one-hot, rooms its room."""
    env = PlaygroundRGBEnv()
    cats = np.array([CATEGORIES.index(c) for c in ("start", "tv_on", "object", "tv_off")])
    c, labels, rooms = env.ground_truth(cats, np.zeros((4, 0), np.float32))
    np.testing.assert_array_equal(c, cats)
    np.testing.assert_array_equal(labels, np.eye(len(CATEGORIES), dtype=bool)[cats])
    names = [env.room_names[r] for r in rooms]
    assert names[1] == names[3] != names[0] != names[2]  # both TV states in the TV room
    assert env.state_vectors({"category": ["start", "tv_on"]}).shape == (2, 0) and env.gt_dim == 0
