import numpy as np
import pytest

from grimgep.training.ground_truth import cluster_quality, composition


def test_composition_matches_a_loop_and_skips_unclustered_states():
    rng = np.random.default_rng(0)
    clusters = rng.integers(-1, 4, 300)
    classes = rng.integers(0, 3, 300)
    naive = np.zeros((4, 3))
    for c, k in zip(clusters, classes):
        if c >= 0:
            naive[c, k] += 1
    np.testing.assert_array_equal(composition(clusters, classes, 4, 3), naive)
    with pytest.raises(ValueError, match="same shape"):
        composition(clusters, classes[:10], 4, 3)


def test_cluster_quality_hand_computed():
    # cluster 0: 4 TV-on + 1 TV-off (80% TV: a TV cluster), all in room 2
    # cluster 1: 1 TV-on + 3 others (25%), rooms 0, 0, 1, 2
    # cluster 2: empty; one state in no cluster (-1), TV-on, left out
    clusters = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, -1])
    tv_on = np.array([1, 1, 1, 1, 0, 1, 0, 0, 0, 1], bool)
    rooms = np.array([2, 2, 2, 2, 2, 0, 0, 1, 2, 0])
    q = cluster_quality(clusters, tv_on, rooms, n_clusters=3, n_rooms=3)
    assert q["tv_isolation"] == pytest.approx(4 / 5)  # 4 of the 5 clustered TV-on states
    assert q["tv_clusters"] == 1
    assert q["tv_state_share"] == pytest.approx(5 / 9)
    assert q["room_purity"] == pytest.approx((5 + 2) / 9)  # cluster 0: 5 in room 2; cluster 1: 2 in room 0
    np.testing.assert_allclose(q["tv_on_fraction"], [0.8, 0.25, 0.0])
    np.testing.assert_allclose(q["room_composition"], [[0, 0, 1], [0.5, 0.25, 0.25], [0, 0, 0]])
    # just under the threshold: no TV cluster at all
    q = cluster_quality(clusters, tv_on, rooms, 3, 3, threshold=0.81)
    assert q["tv_isolation"] == 0.0 and q["tv_clusters"] == 0


def test_cluster_quality_edge_cases():
    q = cluster_quality(np.array([0, 1]), np.array([False, False]), np.array([0, 1]), 2, 2)
    assert np.isnan(q["tv_isolation"]) and q["room_purity"] == 1.0 and q["tv_clusters"] == 0
    q = cluster_quality(np.array([-1, -1]), np.array([True, False]), np.array([0, 1]), 2, 2)
    assert np.isnan(q["room_purity"]) and np.isnan(q["tv_isolation"])
