import numpy as np
import pytest
import torch

from grimgep.imgep import samplers
from grimgep.imgep.samplers import (
    CountBased,
    GoalSpace,
    RefreshContext,
    SamplerConfig,
    SkewFit,
    categorical_sample,
    count_codes,
    count_priorities,
    make_sampler,
    normalise,
    skew_weights,
)
from grimgep.training import config as config_mod


def test_count_codes_hand_computed_one_pixel_cells():
    img = np.zeros((1, 3, 3, 3), np.uint8)
    assert count_codes(img)[0] == 0
    img[0, 0, 0, 0] = 255  # cell 0, red -> digit 3 at position 0
    assert count_codes(img)[0] == 3
    img[0, 0, 0, 1] = 128  # cell 0, green: 128 * 4 / 256 = 2 -> 2 * 4^1
    assert count_codes(img)[0] == 3 + 2 * 4
    img[0, 2, 2, 2] = 64  # last cell, blue: digit 1 at position 26
    assert count_codes(img)[0] == 3 + 8 + 4**26


def test_count_codes_area_downsizing():
    img = np.zeros((1, 6, 6, 3), np.uint8)
    img[0, 0, 0, 0] = 255  # block (0,0) red mean = 255/4 = 63.75 -> digit 0
    assert count_codes(img)[0] == 0
    img[0, 0:2, 0:2, 0] = 255  # full block -> mean 255 -> digit 3
    img[0, 4, 4:6, 1] = 255  # block (2,2) green: mean 127.5 -> digit 1 at position 8*3+1
    assert count_codes(img)[0] == 3 + 1 * 4**25


def test_count_priorities_and_sampler_counts_everything_ever_seen():
    a = np.zeros((3, 3, 3), np.uint8)
    b = np.full((3, 3, 3), 255, np.uint8)
    s = CountBased(SamplerConfig(name="countbased", alpha=-1.0), space(4))
    s.add_states(np.array([0, 1, 2]), np.stack([a, a, b]))
    np.testing.assert_allclose(s.priorities(3), [0.5, 0.5, 1.0])
    # slot 2 (b) is overwritten by a: b's count stays in the history but no stored state has it
    s.add_states(np.array([2, 3]), np.stack([a, b]))
    np.testing.assert_array_equal(s.state_counts(4), [3, 3, 3, 2])
    np.testing.assert_allclose(s.priorities(4), [1 / 3, 1 / 3, 1 / 3, 0.5])
    np.testing.assert_allclose(count_priorities(np.array([1, 4, 16]), -0.5), [1, 0.5, 0.25])


def test_skew_weights_hand_computed():
    log_px = np.log([1.0, 2.0, 4.0])
    np.testing.assert_allclose(skew_weights(log_px, -1.0), np.array([1, 0.5, 0.25]) / 1.75)
    np.testing.assert_allclose(skew_weights(log_px, -0.5), np.array([1, 2**-0.5, 0.5]) / (1.5 + 2**-0.5))
    np.testing.assert_allclose(skew_weights(log_px, 0.0), np.ones(3) / 3)
    # huge log-densities do not overflow
    assert np.isfinite(skew_weights(np.array([-1e5, -2e5]), -1.0)).all()


def test_categorical_sample_matches_probabilities():
    probs = normalise(np.array([1.0, 0.0, 3.0, 6.0]))
    idx = categorical_sample(probs, 200_000, np.random.default_rng(0))
    freq = np.bincount(idx, minlength=4) / len(idx)
    np.testing.assert_allclose(freq, probs, atol=0.005)
    assert freq[1] == 0


def test_normalise_rejects_zero_negative_and_nan():
    with pytest.raises(ValueError, match="all zero"):
        normalise(np.zeros(3))
    with pytest.raises(ValueError, match="goal priorities must be >= 0"):
        normalise(np.array([1.0, -0.5, 2.0]))  # a positive sum no longer hides a negative weight
    with pytest.raises(ValueError, match="goal priorities must be finite"):
        normalise(np.array([1.0, np.nan]))


def space(capacity: int) -> GoalSpace:
    """Every slot a goal candidate, no uniform phase."""
    return GoalSpace(capacity, np.ones(capacity, bool))


class FakeVAE:
    def __init__(self):
        self.decoder_logvars = []  # what each call asked for

    def log_px(self, images, device, generator, k, estimator, decode_dtype=None, decoder_logvar=None):
        self.decoder_logvars.append(decoder_logvar)
        return images.reshape(len(images), -1)[:, 0].astype(np.float64) * np.log(2.0)


def test_skewfit_uniform_before_start_then_skewed():
    s = SkewFit(SamplerConfig(name="skewfit", alpha=-1.0, start_skew_epoch=2), space(3))
    imgs = np.zeros((3, 3, 3, 3), np.uint8)
    imgs[:, 0, 0, 0] = [0, 1, 2]  # log p = 0, log 2, log 4
    s.add_states(np.arange(3), imgs)
    ctx = lambda ep: RefreshContext(ep, imgs, FakeVAE(), torch.device("cpu"), torch.Generator())  # noqa: E731
    s.refresh(ctx(2))  # epochs 1 and 2 (start_skew_epoch = 2) are uniform
    np.testing.assert_allclose(normalise(s.priorities(3)), np.ones(3) / 3)
    s.refresh(ctx(3))
    np.testing.assert_allclose(s.priorities(3), np.array([1, 0.5, 0.25]) / 1.75)
    vae = FakeVAE()  # the density's decoder log-variance comes from the config (rlkit's 1 by default)
    s.refresh(RefreshContext(4, imgs, vae, torch.device("cpu"), torch.Generator()))
    s.cfg = SamplerConfig(name="skewfit", start_skew_epoch=2, skew_decoder_logvar=0.0)
    s.refresh(RefreshContext(5, imgs, vae, torch.device("cpu"), torch.Generator()))
    assert vae.decoder_logvars == [1.0, 0.0]


def test_config_validation():
    with pytest.raises(ValueError, match=r"alpha must be in \[-1, 0\]"):
        SamplerConfig(name="skewfit", alpha=0.5).validate()
    with pytest.raises(ValueError, match="unknown goal sampler"):
        make_sampler("novelty", SamplerConfig(), space(3))
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-novelty"
    with pytest.raises(ValueError, match="unknown goal sampler 'novelty'.*register_sampler"):
        cfg.validate()


def test_priority_sampler_uniform_before_exploration_never_on_reset_frames():
    """p_imgep: uniform over the candidates before start_exploration, the priorities after."""
    cand = np.array([False, True, True, False, True, True])
    s = CountBased(SamplerConfig(alpha=-1.0), GoalSpace(6, cand, start_exploration=1))
    a, b = np.zeros((3, 3, 3), np.uint8), np.full((3, 3, 3), 255, np.uint8)
    s.add_states(np.arange(6), np.stack([a, a, a, a, a, b]))
    s.begin_epoch(1)  # epoch 1 of start_exploration = 1: uniform
    np.testing.assert_allclose(s.goal_probs(), [0, 0.25, 0.25, 0, 0.25, 0.25])
    s.begin_epoch(2)  # counts: a x5 -> 1/5, b x1 -> 1; over candidates 1, 2, 4, 5
    np.testing.assert_allclose(s.goal_probs(), np.array([0, 0.2, 0.2, 0, 0.2, 1.0]) / 1.6)
    assert s.goal_probs() is s.goal_probs()  # cached until the distribution changes
    drawn = s.sample(10_000, np.random.default_rng(0))
    assert not np.isin(drawn, [0, 3]).any()
    assert abs(np.mean(drawn == 5) - 1.0 / 1.6) < 0.02


def test_user_sampler_plugs_in_by_name():
    class Newest(samplers.PrioritySampler):
        def __init__(self, cfg, space):
            super().__init__(cfg, space)
            self.age = np.zeros(space.capacity)

        def stored(self, flat_idx, images):
            self.age[flat_idx] = self.age.max() + 1

        def priorities(self, n):
            return self.age[:n]

        def state(self):
            return {"age": self.age}

        def load_state(self, d):
            self.age = d["age"]

    samplers.register_sampler("newest", Newest)
    try:
        s = make_sampler("newest", SamplerConfig(name="newest"), space(4))
        s.add_states(np.array([0, 1]), np.zeros((2, 3, 3, 3), np.uint8))
        s.add_states(np.array([2]), np.zeros((1, 3, 3, 3), np.uint8))
        np.testing.assert_array_equal(s.priorities(3), [1, 1, 2])
        s.begin_epoch(1)
        np.testing.assert_allclose(s.goal_probs(), [0.25, 0.25, 0.5])
        restored = Newest(SamplerConfig(), space(4))
        restored.load_state_dict(s.state_dict())
        restored.begin_epoch(1)
        np.testing.assert_allclose(restored.goal_probs(), s.goal_probs())
    finally:
        del samplers.SAMPLERS["newest"]
