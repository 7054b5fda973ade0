import dataclasses
import json

import numpy as np
import pytest
import torch

from grimgep.grim.clustering import ClusteringConfig, fit_gmm
from grimgep.grim.config import GrimConfig
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.config import SamplerConfig
from grimgep.imgep.samplers import GoalSpace, OnlineRIG
from grimgep.imgep.vae import clustering_vae_config
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.epoch import EpochPhases
from grimgep.training.lifecycle import train
from grimgep.training.loop import Trainer


@pytest.mark.integration
@pytest.mark.parametrize("name", ["grim-onlinerig", "grim-skewfit", "grim-countbased"])
def test_tiny_end_to_end_each_grim_config(tmp_path, name):
    cfg = config_mod.tiny()
    cfg.sampler = dataclasses.replace(cfg.sampler, name=name, alpha=-0.5)
    cfg.eval_every = 2
    train(cfg, tmp_path / "run", progress=False)
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert rows[0]["grim_active"] == "0" and rows[1]["grim_active"] == "1"  # start_exploration = 1
    log = runs.read_jsonl(tmp_path / "run" / runs.CLUSTERS)
    assert [r["epoch"] for r in log] == [1, 2]
    last = log[-1]
    K = last["n_clusters"]
    assert len(last["alp"]) == len(last["sizes"]) == len(last["probs"]) == len(last["composition"]) == K
    # every stored state but the reset frames (step 0 of each episode) is in a cluster
    assert sum(last["sizes"]) == (cfg.warmup_steps // 50 + 2 * cfg.goals_per_epoch) * 50
    assert sum(last["probs"]) == pytest.approx(1.0)
    assert len(last["exploration_clusters"]) == cfg.goals_per_epoch
    for comp, size in zip(last["composition"], last["sizes"]):
        if size:
            assert sum(comp) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.integration
def test_grim_sampling_is_used_for_all_three_uses(tmp_path, monkeypatch):
    """Once active, GRIMGEP's masked sampling draws the exploration goals, the reward VAE's
    batches and the HER goals: each use is recorded by the loop phase it happens in."""
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    cfg.epochs = 2
    phase = ["warm-up"]
    masked: dict[tuple[int, str], int] = {}  # (epoch, phase) -> masked draws
    original = Grimgep.sample_masked

    def spy(self, p, n, rng):
        key = (tr_epoch[0], phase[0])
        masked[key] = masked.get(key, 0) + 1
        return original(self, p, n, rng)

    tr_epoch = [0]

    def in_phase(name, method):
        def wrapped(self, *args, **kwargs):
            tr_epoch[0], before, phase[0] = self.epoch, phase[0], name
            try:
                return method(self, *args, **kwargs)
            finally:
                phase[0] = before

        return wrapped

    monkeypatch.setattr(Grimgep, "sample_masked", spy)
    monkeypatch.setattr(EpochPhases, "collect", in_phase("explore", EpochPhases.collect))
    monkeypatch.setattr(EpochPhases, "train_reward_vae", in_phase("vae", EpochPhases.train_reward_vae))
    monkeypatch.setattr(EpochPhases, "train_sac", in_phase("her", EpochPhases.train_sac))
    train(cfg, tmp_path / "run", progress=False)
    # epoch 0: not fitted yet, nothing masked; epoch 1 (start_exploration = 1): every use masked
    assert not any(e == 0 for e, _ in masked)
    assert masked[(1, "explore")] == 1
    assert masked[(1, "vae")] == cfg.vae_schedule.batches(1)
    assert masked[(1, "her")] == cfg.sac_updates_per_epoch


@pytest.mark.integration
def test_resume_with_grim_reproduces(tmp_path, monkeypatch):
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    cfg.epochs, cfg.checkpoint_every, cfg.eval_every = 3, 1, 3
    train(cfg, tmp_path / "a", progress=False)
    original = Trainer.run_epoch

    def crashing(self):
        if self.phases.epoch == 2:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(Trainer, "run_epoch", crashing)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "b", progress=False)
    monkeypatch.setattr(Trainer, "run_epoch", original)
    train(cfg, tmp_path / "b", resume=True, progress=False)
    a, b = (runs.results_only(runs.read_metrics(tmp_path / d / runs.METRICS)) for d in "ab")
    assert a == b
    la = runs.read_jsonl(tmp_path / "a" / runs.CLUSTERS)
    lb = runs.read_jsonl(tmp_path / "b" / runs.CLUSTERS)
    assert [r["alp"] for r in la] == [r["alp"] for r in lb]


def test_new_states_get_labels_and_cluster_sizes_follow_the_ring():
    cfg = GrimConfig(
        clustering=ClusteringConfig(
            vae=clustering_vae_config(), vae_batches_per_epoch=1, n_clusters=2, fit_max_states=100
        )
    )
    space = GoalSpace(40, np.ones(40, bool))
    g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(48, 48, 3), seed=0)
    rng = np.random.default_rng(0)
    dark = np.zeros((20, 48, 48, 3), np.uint8)
    bright = np.full((20, 48, 48, 3), 250, np.uint8)
    imgs = np.concatenate([dark, bright])
    g.add_states(np.arange(40), imgs)
    g.update(imgs, lambda x: x.reshape(len(x), -1)[:, :4].astype(np.float32), rng)
    assert sorted(g.sizes.tolist()) == [20, 20]
    bright_label = g.labels[39]
    g.add_states(np.arange(10), bright[:10])  # overwrite 10 dark states with bright ones
    assert g.labels[0] == bright_label
    assert g.sizes[bright_label] == 30 and g.sizes.sum() == 40
    idx, clusters = g.sample_masked(None, 1000, rng)
    assert np.all(g.labels[idx] == clusters)
    labels, k = g.cluster_labels(np.array([0, 39]))
    assert labels.tolist() == [bright_label, bright_label] and k == 2
    roomy = GoalSpace(50, np.ones(50, bool))  # 50 slots, 40 stored: slot 45 holds no state yet
    g = Grimgep(OnlineRIG(SamplerConfig(), roomy), cfg, roomy, image_shape=(48, 48, 3), seed=0)
    g.add_states(np.arange(40), imgs)
    with pytest.raises(ValueError, match=r"flat_idx must lie in \[0, 40\)"):
        g.cluster_labels(np.array([45]))  # more than it holds: refused, not a -1 label


def test_aic_selection_finds_separated_blobs():
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [10, 10, 10]], float)
    x = np.concatenate([c + rng.normal(size=(200, 3)) for c in centres])
    gmm, aics = fit_gmm(x, ClusteringConfig(aic_candidates=(1, 3, 5, 7, 9)), rng)
    assert gmm.n_components == 5 and min(aics, key=aics.get) == 5
    fixed, _ = fit_gmm(x, ClusteringConfig(n_clusters=3), rng)
    assert fixed.n_components == 3


def test_grim_names_and_validation():
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-nope"
    with pytest.raises(ValueError, match="unknown goal sampler 'nope'.*countbased"):
        cfg.validate()
    cfg = config_mod.tiny()
    cfg.cluster_sampling = "bandit"
    with pytest.raises(ValueError, match="cluster_sampling must be one of \\['lp', 'uni'\\]"):
        cfg.validate()
    p = config_mod.paper()
    assert (p.grim.temperature, p.grim.uniform_share, p.grim.window) == (5.0, 0.2, 50)
    assert p.grim.clustering.aic_candidates == tuple(range(1, 20, 2))
    c = p.grim.clustering.vae
    assert (c.latent_dim, c.beta, c.enc_kernels, c.enc_channels, c.enc_strides) == (3, 1.0, (5, 3), (4, 4), (3, 2))
    assert (c.dec_kernels, c.dec_channels, c.dec_strides) == ((3, 3), (4, 4), (2, 2))
    # configs round-trip through JSON
    assert config_mod.from_dict(json.loads(json.dumps(config_mod.to_dict(p)))) == p


@pytest.mark.integration
def test_pretrained_embedder_efficientnet_caches_features_and_pca():
    from grimgep.grim.clustering import PretrainedEmbedder, efficientnet_lite0

    cfg = ClusteringConfig(embedder="pretrained", pca_dim=4, fit_max_states=50)
    emb = PretrainedEmbedder(cfg, capacity=30, image_shape=(48, 48, 3), device=torch.device("cpu"), seed=0)
    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 255, (30, 48, 48, 3), dtype=np.uint8)
    emb.add_states(np.arange(30), imgs)
    assert emb.features.shape == (30, 1280)  # EfficientNet-Lite0 + global average pooling
    # the cache holds each state's own features: the PyTorch backbone, computed independently
    net = efficientnet_lite0()
    x = torch.nn.functional.interpolate(
        torch.from_numpy(imgs[:5]).permute(0, 3, 1, 2).float().sub(127.0).div(128.0),
        size=(96, 96),
        mode="bilinear",
        align_corners=False,
    )
    with torch.no_grad():
        expected = net(x).numpy()
    np.testing.assert_allclose(emb.features[:5], expected, rtol=1e-3, atol=1e-4)
    assert np.abs(emb.features[0] - emb.features[1]).max() > 1e-2  # not one vector for every image
    emb.add_states(np.array([2]), imgs[[7]])  # a slot overwritten: its cached features follow
    np.testing.assert_array_equal(emb.features[2], emb.features[7])
    emb.add_states(np.array([2]), imgs[[2]])
    emb.train(None, np.arange(30))
    x = emb.embed_stored(imgs, 30)
    assert x.shape == (30, 4)
    np.testing.assert_allclose(emb.embed_goals(None, emb.goal_cache(np.array([3, 7]))), x[[3, 7]], rtol=1e-5)


def test_pretrained_embedder_loads_a_torchscript_backbone(tmp_path):
    from grimgep.grim.clustering import PretrainedEmbedder

    net = torch.nn.Sequential(torch.nn.Conv2d(3, 6, 3, 2), torch.nn.ReLU())  # (B, 6, h, w) maps
    path = tmp_path / "backbone.pt"
    torch.jit.script(net).save(str(path))
    cfg = ClusteringConfig(embedder="pretrained", backbone=str(path), pca_dim=2, backbone_input=0)
    emb = PretrainedEmbedder(cfg, capacity=8, image_shape=(48, 48, 3), device=torch.device("cpu"), seed=0)
    imgs = np.random.default_rng(0).integers(0, 255, (8, 48, 48, 3), dtype=np.uint8)
    emb.add_states(np.arange(8), imgs)
    x = torch.as_tensor(imgs).permute(0, 3, 1, 2).float().sub(127).div(128)
    np.testing.assert_allclose(emb.features, net(x).mean((2, 3)).detach().numpy(), rtol=1e-5, atol=1e-6)
    with pytest.raises(FileNotFoundError, match="neither"):
        PretrainedEmbedder(
            ClusteringConfig(embedder="pretrained", backbone=str(tmp_path / "nope.pt")),
            8,
            (48, 48, 3),
            torch.device("cpu"),
            0,
        )


@pytest.mark.integration
def test_tiny_grim_run_with_pretrained_embedder(tmp_path):
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    cfg.grim.clustering.embedder = "pretrained"
    cfg.grim.clustering.n_clusters = 3
    cfg.grim.clustering.pca_dim = 5
    train(cfg, tmp_path / "run", progress=False)
    log = runs.read_jsonl(tmp_path / "run" / runs.CLUSTERS)
    assert log[-1]["n_clusters"] == 3 and "embedder_pca_explained" in log[-1]


@pytest.mark.integration
@pytest.mark.parametrize("name", ["onlinerig", "grim-countbased"])
def test_reset_frames_are_never_goals_nor_vae_data(tmp_path, name):
    """rlkit draws goals and VAE batches from next observations: step 0 of an episode never."""
    cfg = config_mod.tiny()
    cfg.sampler = dataclasses.replace(cfg.sampler, name=name)
    cfg.epochs = 2
    tr = Trainer(cfg, tmp_path)
    tr.progress = False
    tr.phases.warmup()
    for _ in range(cfg.epochs):
        tr.run_epoch()
    rng = np.random.default_rng(0)
    drawn = tr.parts.sampler.sample(5000, rng)
    assert np.all(drawn % (tr.phases.T + 1) != 0)
    assert len(np.unique(drawn % (tr.phases.T + 1))) > 40  # every other step does occur
    p_imgep = (tr.parts.sampler.inner if isinstance(tr.parts.sampler, Grimgep) else tr.parts.sampler).goal_probs()
    assert p_imgep[:: tr.phases.T + 1].sum() == 0 and p_imgep.sum() == pytest.approx(1.0)
    if isinstance(tr.parts.sampler, Grimgep):
        assert tr.parts.sampler.active
        n = tr.parts.buffer.n_states
        labels, _ = tr.parts.sampler.cluster_labels(np.arange(n))
        S = tr.phases.T + 1
        assert np.all(labels[::S] == -1) and np.all(np.delete(labels, np.arange(0, n, S)) >= 0)


@pytest.mark.integration
@pytest.mark.parametrize("size", [48, 64, 96])
def test_onnx_backbone_equals_the_pytorch_backbone(size):
    """EfficientNet-Lite0 exported to ONNX Runtime gives PyTorch's pooled features within 1e-4."""
    from grimgep.grim.clustering import backbone_features, load_backbone

    cpu = torch.device("cpu")
    imgs = np.random.default_rng(size).integers(0, 255, (6, 48, 48, 3), dtype=np.uint8)
    ref = backbone_features(load_backbone("efficientnet-lite0", cpu, "torch"), imgs, cpu, size)
    onnx = backbone_features(load_backbone("efficientnet-lite0", cpu, "onnx"), imgs, cpu, size)
    assert ref.shape == onnx.shape == (6, 1280)
    np.testing.assert_allclose(onnx, ref, rtol=1e-4, atol=1e-4)
    assert np.abs(ref).max() > 0.5  # the comparison is not between near-zero features
    assert load_backbone("efficientnet-lite0", cpu, "auto").runtime == "onnx"  # a CPU device: ONNX Runtime


@pytest.mark.integration
def test_backbone_input_resizes_before_the_backbone():
    from grimgep.grim.clustering import backbone_features

    seen = []

    def backbone(x):
        seen.append(tuple(x.shape))
        return x.mean((2, 3)).numpy()

    imgs = np.full((3, 48, 48, 3), 255, np.uint8)
    f = backbone_features(backbone, imgs, torch.device("cpu"), size=96, batch=2)
    assert seen == [(2, 3, 96, 96), (1, 3, 96, 96)]
    np.testing.assert_allclose(f, (255 - 127) / 128, rtol=1e-6)  # a constant image stays constant
    seen.clear()
    backbone_features(backbone, imgs, torch.device("cpu"), size=0)
    assert seen == [(3, 3, 48, 48)]
    with pytest.raises(ValueError, match="backbone_input"):
        ClusteringConfig(backbone_input=16).validate()
    with pytest.raises(ValueError, match="backbone_runtime"):
        ClusteringConfig(backbone_runtime="tensorrt").validate()


@pytest.mark.integration
def test_grim_run_logs_cluster_quality(tmp_path):
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    train(cfg, tmp_path / "run", progress=False)
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    assert 0 < float(rows[-1]["grim_room_purity"]) <= 1 and rows[-1]["grim_tv_clusters"] != ""
    assert float(rows[-1]["time_sampler"]) > 0 and float(rows[-1]["time_log"]) >= 0
    rec = runs.read_jsonl(tmp_path / "run" / runs.CLUSTERS)[-1]
    K = rec["n_clusters"]
    assert rec["rooms"] == ["start", "object", "tv"]
    assert len(rec["tv_on_fraction"]) == len(rec["room_composition"]) == len(rec["composition"]) == K
    assert set(rec["quality"]) == {"tv_isolation", "tv_clusters", "tv_state_share", "room_purity"}
    assert set(rec["timings"]) == {"add_states", "embedder_train", "embed_stored", "gmm_fit", "predict", "alp"}
    # the room composition agrees with the category composition (start, object, tv_off + tv_on)
    for rooms, cats, size in zip(rec["room_composition"], rec["composition"], rec["sizes"]):
        if size:
            np.testing.assert_allclose(rooms, [cats[0], cats[1], cats[2] + cats[3]], atol=2e-4)


@pytest.mark.parametrize("estimator", ["paper", "denoised"])
def test_alp_estimator_option_and_noise_logging(estimator):
    """Both estimators log the paper's ALP, its noise estimates and the histories; the bandit uses
    the paper's ALP or max(ALP - noise, 0)."""
    from grimgep.grim import alp as A
    from grimgep.grim.config import AlpEstimator

    cfg = GrimConfig(
        alp_estimator=estimator,
        clustering=ClusteringConfig(
            vae=clustering_vae_config(), vae_batches_per_epoch=1, n_clusters=2, fit_max_states=100
        ),
    )
    space = GoalSpace(40, np.ones(40, bool))
    g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(48, 48, 3), seed=0)
    assert g.cfg.alp_estimator is AlpEstimator(estimator)
    rng = np.random.default_rng(0)
    imgs = np.concatenate([np.zeros((20, 48, 48, 3), np.uint8), np.full((20, 48, 48, 3), 250, np.uint8)])
    g.add_states(np.arange(40), imgs)
    encode = lambda x: x.reshape(len(x), -1)[:, :4].astype(np.float32) / 255  # noqa: E731
    for epoch in range(6):
        goals = rng.integers(0, 40, 8)
        lasts = imgs[rng.integers(0, 40, 8)]
        g.history.add(imgs[goals], lasts, epoch, None)
        stats = g.update(imgs, encode, rng)
    K = stats.n_clusters
    assert len(stats.histories) == K and [len(h) for h in stats.histories] == stats.history_lengths
    values = np.zeros((K, max(stats.history_lengths)))
    for c, h in enumerate(stats.histories):
        values[c, : len(h)] = h
    np.testing.assert_allclose(stats.alp_paper, A.alp_from_histories(values, stats.history_lengths), atol=1e-4)
    np.testing.assert_allclose(stats.alp_noise, A.alp_noise_from_histories(values, stats.history_lengths), atol=1e-4)
    want = stats.alp_paper if estimator == "paper" else np.maximum(np.subtract(stats.alp_paper, stats.alp_noise), 0)
    np.testing.assert_allclose(stats.alp, want, atol=1e-12)


def test_alp_estimator_validation():
    with pytest.raises(ValueError, match="alp_estimator must be one of"):
        GrimConfig(alp_estimator="lp").validate()


def test_grim_config_and_bandit_accept_the_same_temperatures():
    from grimgep.grim import bandit

    def accepts(call) -> bool:
        try:
            call()
            return True
        except ValueError as e:
            assert "temperature must be a finite number > 0" in str(e)
            return False

    verdicts = {}
    for t in (0.0, -1.0, -0.0, float("nan"), float("inf"), -float("inf"), 1e-9, 0.5, 5, 1e6):
        by_config = accepts(lambda t=t: GrimConfig(temperature=t).validate())
        by_bandit = accepts(lambda t=t: bandit.cluster_probabilities(np.array([0.1, 0.2]), np.ones(2, bool), t))
        assert by_config == by_bandit, f"temperature {t}: config {by_config}, bandit {by_bandit}"
        verdicts[t] = by_config
    assert [t for t, ok in verdicts.items() if ok] == [1e-9, 0.5, 5, 1e6]
    assert bandit.cluster_probabilities(np.array([0.1, 0.2]), np.ones(2, bool), 0.5).sum() == pytest.approx(1)


def test_grimgep_needs_the_inner_distribution_and_forwards_end_epoch():
    """A sampler without goal_probs is refused when wrapped (not when GRIMGEP first samples); the
    wrapped sampler's end_epoch sees every epoch's outcome and its report is merged."""
    from grimgep.imgep.samplers import EpochOutcome, EpochReport

    space = GoalSpace(40, np.ones(40, bool))
    cfg = GrimConfig(
        clustering=ClusteringConfig(
            vae=clustering_vae_config(), vae_batches_per_epoch=1, n_clusters=2, fit_max_states=100
        )
    )

    class NoDistribution:
        def sample(self, n, rng):
            return rng.integers(0, 40, n)

    with pytest.raises(TypeError, match=r"lacks begin_epoch\(\).*goal_probs\(\)"):
        Grimgep(NoDistribution(), cfg, space, image_shape=(48, 48, 3))

    class Learning(OnlineRIG):
        def __init__(self, *a):
            super().__init__(*a)
            self.outcomes = []

        def end_epoch(self, outcome):
            self.outcomes.append(outcome.epoch)
            return EpochReport({"inner_seen": float(len(self.outcomes))}, {"mine": 1}, 0.5)

    inner = Learning(SamplerConfig(), space)
    g = Grimgep(inner, cfg, space, image_shape=(48, 48, 3), seed=0)
    rng = np.random.default_rng(0)
    imgs = np.concatenate([np.zeros((20, 48, 48, 3), np.uint8), np.full((20, 48, 48, 3), 250, np.uint8)])
    g.add_states(np.arange(40), imgs)
    encode = lambda x: x.reshape(len(x), -1)[:, :4].astype(np.float32) / 255  # noqa: E731
    for epoch in (1, 2, 3):
        g.begin_epoch(epoch)
        idx = g.sample_goals(4, rng)
        report = g.end_epoch(EpochOutcome(epoch, idx, imgs[idx], imgs[idx], imgs, encode, rng))
        assert report.metrics["inner_seen"] == epoch and "grim_n_clusters" in report.metrics
        assert report.record.inner == {"mine": 1} and report.seconds >= 0.5
    assert inner.outcomes == [1, 2, 3]


def test_draw_counts_equal_the_bincount_of_every_draw():
    """GRIMGEP counts drawn clusters per call; the logged counts equal a bincount of all draws."""
    from grimgep.grim.wrapper import add_draws, draws_per_cluster

    rng = np.random.default_rng(0)
    draws, counts = [], np.zeros(0, np.int64)
    for _ in range(50):
        c = rng.integers(0, 4, rng.integers(0, 30))
        draws.append(c)
        counts = add_draws(counts, c, 4)
    every = np.concatenate(draws)
    for k in (2, 4, 6):  # a refit with fewer, as many or more clusters
        np.testing.assert_array_equal(draws_per_cluster(counts, k), np.bincount(every, minlength=k))
    assert draws_per_cluster(np.zeros(3, np.int64), 2).tolist() == [0, 0]  # nothing drawn: k zeros


def test_history_forget_before_drops_the_oldest_pairs_in_place():
    """Pairs of epochs 3, 3, 4, 5, forget before 4: the two of epoch 3 go, the others move up,
    their cached features with them, and the arrays keep their capacity."""
    from grimgep.grim.wrapper import PerformanceHistory

    h = PerformanceHistory((2, 2, 3))
    for epoch, k in ((3, 2), (4, 1), (5, 1)):
        first = h.n
        goals = np.stack([np.full((2, 2, 3), first + i, np.uint8) for i in range(k)])
        cache = np.arange(first, first + k, dtype=np.float32)[:, None] * np.ones((1, 5), np.float32)
        h.add(goals, 100 + goals, epoch, cache)
    capacity = len(h.goals)
    assert h.forget_before(4) == 2 and h.n == 2
    assert h.epochs[:2].tolist() == [4, 5]
    assert h.goals[:2, 0, 0, 0].tolist() == [2, 3] and h.lasts[:2, 0, 0, 0].tolist() == [102, 103]
    assert h.goal_cache[:2, 0].tolist() == [2.0, 3.0]
    assert len(h.goals) == capacity
    assert h.forget_before(4) == 0 and h.n == 2  # nothing older left
    assert h.state_dict()["epochs"].tolist() == [4, 5]


def test_history_epochs_keeps_the_last_epochs_and_changes_nothing_a_cluster_uses():
    """`history_epochs=M`: after every epoch the history holds exactly the uncapped history's pairs
    of the last M epochs; with one cluster attempted every epoch and M >= window, the ALPs, the
    bandit and every draw are the uncapped run's."""
    from grimgep.imgep.samplers import EpochOutcome

    def make(history_epochs):
        cfg = GrimConfig(
            window=4,
            history_epochs=history_epochs,
            clustering=ClusteringConfig(
                vae=clustering_vae_config(), vae_batches_per_epoch=1, n_clusters=1, fit_max_states=50
            ),
        )
        space = GoalSpace(40, np.ones(40, bool), start_exploration=1)
        g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(48, 48, 3), seed=0)
        g.add_states(np.arange(40), images)
        return g

    images = np.random.default_rng(1).integers(0, 255, (40, 48, 48, 3), dtype=np.uint8)
    encode = lambda x: x.reshape(len(x), -1)[:, :4].astype(np.float32) / 255  # noqa: E731
    full, capped = make(0), make(5)
    rngs = [np.random.default_rng(0), np.random.default_rng(0)]
    for epoch in range(1, 13):
        stats = []
        for g, rng in zip((full, capped), rngs):
            g.begin_epoch(epoch)
            idx = g.sample_goals(3, rng)
            last = images[rng.integers(40, size=3)]
            stats.append(g.end_epoch(EpochOutcome(epoch, idx, images[idx], last, images, encode, rng)).record)
        keep = full.history.epochs[: full.history.n] > epoch - 5
        assert (
            capped.history.epochs[: capped.history.n].tolist() == full.history.epochs[: full.history.n][keep].tolist()
        )
        np.testing.assert_array_equal(
            capped.history.goals[: capped.history.n], full.history.goals[: full.history.n][keep]
        )
        np.testing.assert_array_equal(
            capped.history.lasts[: capped.history.n], full.history.lasts[: full.history.n][keep]
        )
        assert stats[0].alp == stats[1].alp and stats[0].probs == stats[1].probs
        assert stats[0].exploration_clusters == stats[1].exploration_clusters
    assert full.history.n == 36 and capped.history.n == 15  # 12 epochs of 3 goals; the last 5 epochs


def test_history_epochs_validation():
    GrimConfig(window=50, history_epochs=50).validate()
    with pytest.raises(ValueError, match="history_epochs must be 0"):
        GrimConfig(window=50, history_epochs=49).validate()
