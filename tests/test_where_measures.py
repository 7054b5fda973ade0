"""The finer measures of where test episodes and the agent went, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grimgep.envs.protocol import GoalOutcomes
from grimgep.training.collect import TestSetResult, outcome_columns
from grimgep.training.ground_truth import StepRecord, StoredGroundTruth


def test_pose_errors_by_hand():
    from grimgep.envs.explore3d import pose_errors  # sets pyglet headless before MiniWorld loads

    goal_xz = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    final_xz = np.array([[3.0, 4.0], [1.0, 1.0], [2.0, 0.5]])
    goal_dir = np.array([0.0, 0.1, 3 * math.pi / 2])
    final_dir = np.array([math.pi / 2, 0.1 + 4 * math.pi, 3 * math.pi / 4])  # 90 deg; a multiple of 2 pi; 135 deg
    distance, heading = pose_errors(goal_xz, goal_dir, final_xz, final_dir)
    np.testing.assert_allclose(distance, [5.0, 0.0, 0.5])
    np.testing.assert_allclose(heading, [90.0, 0.0, 135.0], atol=1e-9)
    # the error is symmetric and never above 180
    _, back = pose_errors(final_xz, final_dir, goal_xz, goal_dir)
    np.testing.assert_allclose(back, heading, atol=1e-9)
    _, opposite = pose_errors(goal_xz[:1], np.array([0.2]), final_xz[:1], np.array([0.2 + math.pi]))
    assert opposite[0] == pytest.approx(180.0)
    _, across_zero = pose_errors(goal_xz[:1], np.array([3 * math.pi / 2]), final_xz[:1], np.array([-math.pi / 4]))
    assert across_zero[0] == pytest.approx(45.0)  # 270 deg against 315 deg


def test_outcome_columns_by_hand():
    rooms = ("tv_room", "gallery", "office", "doorway")
    o = GoalOutcomes(
        rooms,
        goal_room=np.array([0, 0, 1, 2]),
        final_room=np.array([0, 1, 0, 2]),
        distance=np.array([1.0, 2.0, 3.0, 6.0]),
        heading_error=np.array([0.0, 90.0, 180.0, 10.0]),
    )
    scores = np.array([1.0, 0.5, 0.2, 0.0])
    res = TestSetResult("objects", scores, np.zeros((4, 2, 2, 3), np.uint8), np.zeros((4, 2, 2, 3), np.uint8), o)
    assert outcome_columns(res) == {
        "eval_objects_room_tv_room": 0.75,  # (1 + 0.5) / 2
        "eval_objects_room_gallery": 0.2,
        "eval_objects_room_office": 0.0,  # no doorway column: no goal stands in a doorway
        "eval_objects_in_goal_room": 0.5,  # goals 0 and 3
        "eval_objects_distance": 3.0,
        "eval_objects_heading_deg": 70.0,
    }
    assert outcome_columns(TestSetResult("start", scores, res.goal_images, res.final_images)) == {}


class RoomsByCategory:
    """An annotator whose categories each lie in one room (as PlaygroundRGB's): room 0 is the start."""

    categories = ("a", "b", "c")
    label_names = categories
    room_names = ("start", "other")
    distractor_label = None
    gt_dim = 0

    def ground_truth(self, categories, vectors):
        cats = np.asarray(categories, np.int64)
        return cats, np.eye(3, dtype=bool)[cats], np.array([0, 1, 1])[cats]


def test_where_stored_by_hand():
    truth = StoredGroundTruth(RoomsByCategory(), capacity=12)  # 4 episodes of 3 states
    # episode 0 stays in the start room, episode 1 leaves it at its last state
    first = StepRecord(np.array([[0, 0, 0], [0, 0, 1]], np.int8), np.zeros((2, 3, 0), np.float32))
    truth.store(np.arange(6), first)
    assert truth.where_stored(3, np.arange(6)) == {
        "stored_outside_start": 1 / 6,
        "stored_episodes_left_start": 0.5,
        "episodes_left_start": 0.5,
    }
    # episode 2 is outside all along (category c)
    truth.store(np.arange(6, 9), StepRecord(np.array([[2, 2, 2]], np.int8), np.zeros((1, 3, 0), np.float32)))
    got = truth.where_stored(3, np.arange(6, 9))
    assert got == {"stored_outside_start": 4 / 9, "stored_episodes_left_start": 2 / 3, "episodes_left_start": 1.0}
    # episode 0 is overwritten by one that stays home: what is stored now counts, not what was
    truth.store(np.arange(3), StepRecord(np.array([[2, 0, 0]], np.int8), np.zeros((1, 3, 0), np.float32)))
    assert truth.where_stored(3, np.arange(3))["stored_outside_start"] == 5 / 9
    # restored from a checkpoint: the same figures
    again = StoredGroundTruth(RoomsByCategory(), capacity=12)
    again.load_state_dict(truth.state_dict())
    assert again.where_stored(3, np.arange(3)) == truth.where_stored(3, np.arange(3))


class CountingRenders(RoomsByCategory):
    """The annotator above, counting the states it is asked to 'render' (``rendered = 0`` restarts
    the count: storing states asks it for their rooms, a cheap path here)."""

    def __init__(self):
        self.rendered = 0

    def ground_truth(self, categories, vectors):
        self.rendered += len(categories)
        return super().ground_truth(categories, vectors)


def test_a_resumed_run_renders_no_state_twice():
    env = CountingRenders()
    truth = StoredGroundTruth(env, capacity=6)
    truth.store(np.arange(6), StepRecord(np.array([[0, 1, 2], [2, 1, 0]], np.int8), np.zeros((2, 3, 0), np.float32)))
    env.rendered = 0
    first = truth.labels_of(np.array([0, 1, 4]))
    assert env.rendered == 3
    again_env = CountingRenders()
    again = StoredGroundTruth(again_env, capacity=6)
    again.load_state_dict(truth.state_dict())
    again_env.rendered = 0
    np.testing.assert_array_equal(again.labels_of(np.array([0, 1, 4])), first)
    np.testing.assert_array_equal(again.rooms_of(np.array([4, 1])), truth.rooms_of(np.array([4, 1])))
    assert again_env.rendered == 0  # known before the checkpoint: not rendered again
    again.labels_of(np.array([2, 4]))
    assert again_env.rendered == 1  # state 2 was never asked for


def test_a_checkpoint_from_before_the_kept_renders_renders_every_state_again():
    from grimgep.training import compat

    env = CountingRenders()
    truth = StoredGroundTruth(env, capacity=6)
    truth.store(np.arange(3), StepRecord(np.array([[0, 1, 2]], np.int8), np.zeros((1, 3, 0), np.float32)))
    truth.labels_of(np.arange(3))
    old = {k: v for k, v in truth.state_dict().items() if k in ("categories", "vectors", "n_states")}
    again_env = CountingRenders()
    again = StoredGroundTruth(again_env, capacity=6)
    again.load_state_dict(compat.upgrade_checkpoint({"truth": old})["truth"])
    again_env.rendered = 0
    np.testing.assert_array_equal(again.labels_of(np.arange(3)), truth.labels_of(np.arange(3)))
    assert again_env.rendered == 3


def test_left_by_goal_and_rooms_now_by_hand():
    """Episodes 0-2 of 3 states: 0 stays home (goal outside), 1 leaves (goal outside), 2 leaves (goal home)."""
    truth = StoredGroundTruth(RoomsByCategory(), capacity=12)
    cats = np.array([[0, 0, 0], [0, 1, 0], [0, 0, 2]], np.int8)
    truth.store(np.arange(9), StepRecord(cats, np.zeros((3, 3, 0), np.float32)))
    got = truth.left_by_goal(3, np.arange(9), np.array([1, 1, 0]))
    assert got == {"left_start_goal_outside": 0.5, "left_start_goal_inside": 1.0}
    got = truth.left_by_goal(3, np.arange(9), np.array([0, 0, 0]))  # no goal outside: NaN, not 0
    assert np.isnan(got["left_start_goal_outside"]) and got["left_start_goal_inside"] == 2 / 3
    with pytest.raises(ValueError, match="2 goal rooms for 3 episodes"):
        truth.left_by_goal(3, np.arange(9), np.array([0, 1]))
    assert truth.rooms_now(np.array([4, 8, 0])).tolist() == [1, 1, 0]
