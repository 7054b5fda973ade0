"""GRIMGEP's novelty-weighted fit sample (``--grim.clustering.fit-sample novelty``, beyond the paper): on a
hand-built buffer, a rare, well-separated region gets a component of its own, where the paper's uniform
draw of the same size leaves it inside another."""

from __future__ import annotations

import numpy as np
import pytest
from test_fair_start import LEVELS, Brightness, _images

from grimgep.grim.clustering import ClusteringConfig
from grimgep.grim.config import FitSample, GrimConfig
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.config import SamplerConfig
from grimgep.imgep.samplers import GoalSpace, OnlineRIG, normalise

BRIGHT = np.flatnonzero(LEVELS == 245)  # 4 of 64 states: the rare region


class Novel(OnlineRIG):
    """The underlying sampler's p_imgep: the 4 bright states 30 times as likely as the others (as
    CountBased weights states it has seen rarely)."""

    def goal_probs(self) -> np.ndarray:
        w = np.where(LEVELS == 245, 30.0, 1.0)[: self.n_stored]
        return normalise(w)


def fitted(sample: FitSample, seed: int) -> Grimgep:
    images = _images()
    space = GoalSpace(len(images), np.ones(len(images), bool), start_exploration=0)
    clustering = ClusteringConfig(n_clusters=3, fit_max_states=8, fit_sample=sample)
    g = Grimgep(Novel(SamplerConfig(), space), GrimConfig(clustering=clustering), space, (8, 8, 3), seed=0,
                embedder=Brightness(len(images)))  # fmt: skip
    g.add_states(np.arange(len(images)), images)
    g.update(images, lambda x: x.reshape(len(x), -1)[:, :1].astype(np.float32), np.random.default_rng(seed))
    return g


def own_cluster(g: Grimgep) -> bool:
    """The bright states share one cluster, and no other state is in it."""
    labels = g.labels[: len(LEVELS)]
    mine = set(labels[BRIGHT].tolist())
    return len(mine) == 1 and not np.isin(np.delete(labels, BRIGHT), list(mine)).any()


@pytest.mark.parametrize("seed", range(5))
def test_a_rare_region_gets_its_own_component_with_the_novelty_weighted_sample(seed) -> None:
    assert own_cluster(fitted(FitSample.novelty, seed))


def test_the_uniform_sample_of_the_same_size_mostly_misses_it() -> None:
    """8 of 64 states drawn uniformly hold a bright one with probability 1 - C(60,8)/C(64,8) = 0.42; with these
    five generators the region has its own component once (seed 4), against five times under the novelty draw."""
    assert [own_cluster(fitted(FitSample.uniform, seed)) for seed in range(5)] == [False] * 4 + [True]


def test_novelty_weights_are_the_inner_distribution_and_uniform_is_the_papers_draw() -> None:
    g = fitted(FitSample.novelty, 0)
    cand = np.arange(len(LEVELS))
    np.testing.assert_allclose(g.fit_weights(cand), g.inner.goal_probs())
    assert fitted(FitSample.uniform, 0).fit_weights(cand) is None
    with pytest.raises(ValueError, match="fit_sample must be one of \\['uniform', 'novelty'\\], got 'weighted'"):
        ClusteringConfig(fit_sample="weighted").validate()


def test_the_novelty_fit_method_and_its_experiment() -> None:
    from grimgep.suite.experiments import EXPERIMENTS, Method, method_of
    from grimgep.training import config as config_mod

    m = Method("grim-countbased", -1.0, novelty_fit_k=50)
    assert m.key == "grim-countbased-a1-nov50" and m.label.endswith("novelty-weighted fit, k = 50")
    assert m.reference == Method("grim-countbased", -1.0)
    cfg = m.apply(config_mod.tiny())
    assert cfg.grim.clustering.fit_sample is FitSample.novelty and cfg.grim.clustering.n_clusters == 50
    assert (
        method_of(cfg) == m and method_of(Method("grim-countbased", -1.0).apply(config_mod.tiny())).novelty_fit_k == 0
    )
    exp = EXPERIMENTS["horizon-clusters"]
    assert exp.methods == (m,) and exp.seeds == 2 and exp.base().epochs == 300
    with pytest.raises(ValueError, match="novelty_fit_k 50 needs a GRIM method"):
        Method("countbased", -1.0, novelty_fit_k=50)
