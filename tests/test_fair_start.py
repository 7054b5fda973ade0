"""GRIMGEP's fair start for new clusters (``GrimConfig.fair_start_goals``), beyond the paper: hand
values of the owed clusters, and the wrapper on hand-built histories with a hand-made embedding."""

import numpy as np
import pytest

from grimgep.grim import bandit
from grimgep.grim.clustering import ClusteringConfig
from grimgep.grim.config import GrimConfig
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.config import SamplerConfig
from grimgep.imgep.samplers import EpochOutcome, GoalSpace, OnlineRIG, categorical_sample
from grimgep.suite.experiments import Method, method_of
from grimgep.training import config as config_mod


def test_owed_clusters_hand_values():
    rng = np.random.default_rng(0)
    lengths, every = np.array([0, 3, 1, 0]), np.ones(4, bool)
    assert sorted(bandit.fair_start_clusters(lengths, every, 2, rng).tolist()) == [0, 3]
    got = bandit.fair_start_clusters(lengths, every, 3, rng).tolist()
    assert sorted(got[:2]) == [0, 3] and got[2] == 2  # fewest entries first
    assert bandit.fair_start_clusters(lengths, every, 9, rng).tolist()[2:] == [2]  # each owed cluster once
    assert bandit.fair_start_clusters(lengths, np.array([1, 1, 1, 0], bool), 3, rng).tolist() == [0, 2]
    assert bandit.fair_start_clusters(lengths, every, 0, rng).tolist() == []
    assert bandit.fair_start_clusters(np.array([2, 5, 50]), np.ones(3, bool), 2, rng).tolist() == []
    # ties in random order: both orders of clusters 0 and 3 occur
    firsts = {int(bandit.fair_start_clusters(lengths, every, 1, np.random.default_rng(s))[0]) for s in range(20)}
    assert firsts == {0, 3}
    with pytest.raises(ValueError, match="quota must be an int >= 0"):
        bandit.fair_start_clusters(lengths, every, -1, rng)
    with pytest.raises(ValueError, match="lengths"):
        bandit.fair_start_clusters(np.array([0, 1]), every, 1, rng)


class Brightness:
    """A hand-made embedding: a state's mean pixel value, one feature (GRIMGEP's Embedder protocol)."""

    def __init__(self, capacity: int):
        self.features = np.zeros((capacity, 1))

    @staticmethod
    def of(images: np.ndarray) -> np.ndarray:
        return images.reshape(len(images), -1).mean(1, keepdims=True)

    def add_states(self, flat_idx, images):
        self.features[flat_idx] = self.of(images)

    def train(self, sample_images, candidates):
        return {}

    def embed_stored(self, images, n_states):
        return self.features[:n_states]

    def embed_new(self, flat_idx, images):
        return self.features[flat_idx]

    def embed_goals(self, goal_images, goal_cache):
        return self.of(goal_images)

    def goal_cache(self, flat_idx):
        return None

    def drift(self):
        return None

    def state_dict(self):
        return {"features": self.features}

    def load_state_dict(self, d):
        self.features = d["features"]


#: 30 dark states, 30 grey ones, 4 bright ones (the rare region): flat indices 0-29, 30-59, 60-63.
LEVELS = np.array([10] * 30 + [128] * 30 + [245] * 4)


def _images() -> np.ndarray:
    jitter = np.arange(len(LEVELS)) % 3  # no zero-variance blob for the GMM
    return np.broadcast_to((LEVELS + jitter)[:, None, None, None], (len(LEVELS), 8, 8, 3)).astype(np.uint8).copy()


def _wrapper(fair: int) -> tuple[Grimgep, np.ndarray]:
    """GRIMGEP over OnlineRIG, 3 clusters of the brightness embedding, after 6 epochs whose 4 goals each
    were dark or grey states (performance falling with the epoch: both have ALP > 0), never bright ones."""
    images = _images()
    n = len(images)
    space = GoalSpace(n, np.ones(n, bool), start_exploration=0)
    cfg = GrimConfig(window=10, fair_start_goals=fair, clustering=ClusteringConfig(n_clusters=3, fit_max_states=n))
    g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(8, 8, 3), seed=0, embedder=Brightness(n))
    g.add_states(np.arange(n), images)
    for epoch in range(1, 7):
        goals = np.array([0, 5, 30, 35])
        lasts = images[goals].astype(np.int64) + epoch  # the last state drifts from the goal: a trend
        g.history.add(images[goals], np.clip(lasts, 0, 255).astype(np.uint8), epoch, None)
    g.update(images, lambda x: x.reshape(len(x), -1)[:, :1].astype(np.float32), np.random.default_rng(1))
    g.begin_epoch(7)
    return g, images


def test_a_cluster_never_attempted_gets_one_goal_per_epoch_then_the_bandit_takes_over():
    g, images = _wrapper(fair=2)
    bright = int(g.labels[60])
    assert set(g.labels[60:64].tolist()) == {bright} and bright not in set(g.labels[:60].tolist())
    assert g.history_lengths[bright] == 0 and (np.delete(g.history_lengths, bright) == 6).all()
    assert g.probs[bright] == pytest.approx(0.2 / 3)  # the paper's rule: only the uniform share
    encode = lambda x: x.reshape(len(x), -1)[:, :1].astype(np.float32)  # noqa: E731
    rng = np.random.default_rng(2)
    for epoch in (7, 8):  # owed: exactly one goal in the bright cluster, first; the 9 others from the bandit
        g.begin_epoch(epoch)
        idx = g.sample_goals(10, rng)
        clusters = g.labels[idx]
        assert clusters[0] == bright and (LEVELS[idx[0]] == 245)
        g.end_epoch(EpochOutcome(epoch, idx, images[idx], images[idx], images, encode, rng))
        bright = int(g.labels[60])  # the refit may renumber the clusters
        assert g.history_lengths[bright] == epoch - 6
    # two epochs of attempts: its ALP is estimable and the bandit alone draws every goal
    g.begin_epoch(9)
    state = rng.bit_generator.state
    idx = g.sample_goals(10, rng)
    rng.bit_generator.state = state
    want = categorical_sample(g.probs, 10, rng)
    np.testing.assert_array_equal(g.labels[idx], want)


def test_fair_start_off_is_the_paper_rule_and_on_leaves_her_and_vae_goals_alone():
    off, _ = _wrapper(fair=0)
    on, _ = _wrapper(fair=2)
    np.testing.assert_array_equal(off.probs, on.probs)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    idx = off.sample_goals(10, a)
    want, _ = off.sample_masked(off.inner.goal_probs(), 10, b)  # the paper's draw, same generator state
    np.testing.assert_array_equal(idx, want)
    # HER and VAE goals (`sample`) draw from the bandit whatever the option
    np.testing.assert_array_equal(off.sample(50, np.random.default_rng(6)), on.sample(50, np.random.default_rng(6)))


def test_fair_start_survives_a_checkpoint():
    g, images = _wrapper(fair=2)
    h, _ = _wrapper(fair=2)
    h.history_lengths = np.zeros(0, np.int64)
    h.load_state_dict(g.state_dict())
    np.testing.assert_array_equal(h.history_lengths, g.history_lengths)
    np.testing.assert_array_equal(
        h.sample_goals(10, np.random.default_rng(3)), g.sample_goals(10, np.random.default_rng(3))
    )


def test_fair_start_config_method_and_validation():
    with pytest.raises(ValueError, match="fair_start_goals must be an int >= 0"):
        GrimConfig(fair_start_goals=-1).validate()
    m = Method("grim-countbased", -1.0, fair_start=2)
    assert m.key == "grim-countbased-a1-fair2" and m.label.endswith("fair start (2)")
    cfg = m.apply(config_mod.tiny())
    assert cfg.grim.fair_start_goals == 2 and method_of(cfg) == m
    assert method_of(Method("grim-countbased", -1.0).apply(config_mod.tiny())).fair_start == 0
    with pytest.raises(ValueError, match="fair_start 2 needs a GRIM-LP method"):
        Method("countbased", -1.0, fair_start=2)
