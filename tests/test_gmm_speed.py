"""GRIMGEP's GMM fit made cheaper without changing it: AIC from the fit's own E-step, BLAS
limited to torch's threads, and the opt-in warm start (``ClusteringConfig.gmm_warm_start``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from sklearn.decomposition import PCA
from sklearn.mixture import GaussianMixture

from grimgep.grim import clustering
from grimgep.grim.clustering import ClusteringConfig, PretrainedEmbedder, affine_map, fit_aic, fit_gmm
from grimgep.grim.config import GrimConfig
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.samplers import GoalSpace, OnlineRIG, SamplerConfig
from grimgep.imgep.vae import clustering_vae_config
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train
from grimgep.training.loop import Trainer

CENTRES = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [10, 10, 10]], float)
CANDIDATES = (1, 3, 5, 7, 9)


def blobs(rng: np.random.Generator, n: int = 200, dtype=np.float64) -> np.ndarray:
    return np.concatenate([c + rng.normal(size=(n, 3)) for c in CENTRES]).astype(dtype)


def rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q


def fit_gmm_before(x: np.ndarray, cfg: ClusteringConfig, rng: np.random.Generator):
    """``fit_gmm`` as it was: plain GaussianMixture per k, AIC by ``gmm.aic`` (an extra pass)."""
    ks = [cfg.n_clusters] if cfg.n_clusters else list(cfg.aic_candidates)
    ks = [k for k in ks if k <= len(x)] or [1]
    best, best_aic, aics = None, np.inf, {}
    for k in ks:
        gmm = GaussianMixture(
            k,
            covariance_type=cfg.gmm_covariance,
            max_iter=cfg.gmm_max_iter,
            reg_covar=1e-4,
            random_state=int(rng.integers(2**31)),
        )
        gmm.fit(x)
        aics[k] = aic = float(gmm.aic(x))
        if aic < best_aic:
            best, best_aic = gmm, aic
    return best, aics


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_aic_from_the_fit_equals_sklearn_aic(dtype):
    x = blobs(np.random.default_rng(0), dtype=dtype)
    for k in (1, 3, 5, 8):
        gmm = clustering._fit_one(x, k, ClusteringConfig(), seed=k, init=None)
        assert fit_aic(gmm, x) == pytest.approx(float(gmm.aic(x)), rel=1e-9)
    assert fit_aic(GaussianMixture(2, random_state=0).fit(x), x) == float(
        GaussianMixture(2, random_state=0).fit(x).aic(x)
    )  # a model without the recorded score: the usual extra pass


@pytest.mark.parametrize("torch_threads", [None, 1])
def test_cold_fit_is_the_fit_of_before(torch_threads):
    """Warm start off: the same k, AICs, parameters and rng stream as the old ``fit_gmm``
    (with BLAS limited to one thread: the same to rounding), and a plain GaussianMixture."""
    x = blobs(np.random.default_rng(1), dtype=np.float32)
    cfg = ClusteringConfig(aic_candidates=CANDIDATES)
    before_threads = torch.get_num_threads()
    try:
        if torch_threads:
            torch.set_num_threads(torch_threads)
        r_old, r_new = np.random.default_rng(7), np.random.default_rng(7)
        old, old_aics = fit_gmm_before(x, cfg, r_old)
        new, new_aics = fit_gmm(x, cfg, r_new, warm={})
    finally:
        torch.set_num_threads(before_threads)
    assert type(new) is GaussianMixture and new.n_components == old.n_components == 5
    assert new_aics.keys() == old_aics.keys()
    for k in old_aics:
        assert new_aics[k] == pytest.approx(old_aics[k], rel=1e-9)
    np.testing.assert_allclose(new.means_, old.means_, rtol=1e-5)
    np.testing.assert_array_equal(new.predict(x), old.predict(x))
    assert r_new.bit_generator.state == r_old.bit_generator.state


def test_blas_is_limited_to_torch_threads_inside_the_fit_only():
    def blas() -> dict[str, int]:
        return {lib.filepath: lib.num_threads for lib in clustering._blas().lib_controllers if lib.user_api == "blas"}

    before = blas()
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with clustering.blas_threads():
            inside = blas()
        torch.set_num_threads(64)  # never raised above what BLAS has
        with clustering.blas_threads():
            high = blas()
    finally:
        torch.set_num_threads(threads)
    assert len(inside) >= 2 and set(inside.values()) == {1}  # numpy's and scipy's OpenBLAS
    assert high == before and blas() == before


def test_warm_start_gives_the_cold_fit_on_separated_blobs():
    """Epoch 2's data: new draws of the same blobs in a rotated, shifted and scaled embedding
    (as a retrained embedder would give); the warm fits, carried by the drift map, select the
    same k with the same log-likelihood as the cold fits, and skip k-means."""
    rng = np.random.default_rng(2)
    cfg = ClusteringConfig(aic_candidates=CANDIDATES, gmm_warm_start=True)
    warm: dict = {}
    first, _ = fit_gmm(blobs(rng), cfg, np.random.default_rng(0), warm)
    assert first.n_components == 5 and sorted(warm) == list(CANDIDATES)
    a, b = 0.5 * rotation(0), np.array([3.0, -2.0, 1.0])
    x2 = blobs(rng) @ a + b
    cold, cold_aics = fit_gmm(x2, dataclasses.replace(cfg, gmm_warm_start=False), np.random.default_rng(1))
    kmeans_calls = []
    original = clustering._GaussianMixture._initialize_parameters

    def spy(self, X, random_state, xp=None):
        kmeans_calls.append(self.means_init is None)
        return original(self, X, random_state, xp=xp)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(clustering._GaussianMixture, "_initialize_parameters", spy)
        hot, hot_aics = fit_gmm(x2, cfg, np.random.default_rng(1), warm, drift=(a, b))
    assert kmeans_calls == [False] * len(CANDIDATES)  # every k started from its previous fit
    assert hot.n_components == cold.n_components == 5
    assert hot.score(x2) == pytest.approx(cold.score(x2), abs=1e-3)
    assert hot_aics[5] == pytest.approx(cold_aics[5], rel=1e-4)
    np.testing.assert_allclose(np.sort(hot.means_, 0), np.sort(CENTRES @ a + b, 0), atol=0.3)


def test_warm_start_falls_back_to_k_means():
    """No drift map, or another embedding dimension: exactly the cold fit (and the next warm
    state is this epoch's fits); warm start off keeps no state."""
    rng = np.random.default_rng(3)
    cfg = ClusteringConfig(aic_candidates=CANDIDATES, gmm_warm_start=True)
    x1, x2 = blobs(rng), blobs(rng)
    cold, cold_aics = fit_gmm(x2, dataclasses.replace(cfg, gmm_warm_start=False), np.random.default_rng(5))
    for drift in (None, (np.eye(3)[:, :2], np.zeros(2))):  # none; a map to 2 dims (x2 has 3)
        warm: dict = {}
        fit_gmm(x1, cfg, np.random.default_rng(4), warm)
        gmm, aics = fit_gmm(x2, cfg, np.random.default_rng(5), warm, drift)
        assert aics == cold_aics
        np.testing.assert_array_equal(gmm.means_, cold.means_)
        np.testing.assert_array_equal(warm[5]["means"], gmm.means_)
    off: dict = {1: {}}
    fit_gmm(x2, dataclasses.replace(cfg, gmm_warm_start=False), np.random.default_rng(5), off)
    assert off == {}


def test_drift_maps_of_the_embedders():
    rng = np.random.default_rng(4)
    before = rng.normal(size=(500, 3))
    a, b = rotation(1) * 1.7, np.array([0.5, -1.0, 2.0])
    got_a, got_b = affine_map(before, before @ a + b)
    np.testing.assert_allclose(got_a, a, atol=1e-10)
    np.testing.assert_allclose(got_b, b, atol=1e-10)
    assert affine_map(before[:10], before[:10]) is None  # too few pairs
    # the pretrained embedder: features fixed, PCA refitted; exact for features in both subspaces
    emb = PretrainedEmbedder.__new__(PretrainedEmbedder)
    basis = rng.normal(size=(4, 40))
    feats = (rng.normal(size=(300, 4)) * [5, 4, 3, 2]) @ basis + rng.normal(size=40)
    emb.prev_pca, emb.pca = PCA(4).fit(feats[:200]), PCA(4).fit(feats[100:])
    a, b = emb.drift()
    np.testing.assert_allclose(emb.prev_pca.transform(feats) @ a + b, emb.pca.transform(feats), atol=1e-8)
    emb.prev_pca = None
    assert emb.drift() is None


def make_grim(warm_start: bool) -> Grimgep:
    cfg = GrimConfig(
        clustering=ClusteringConfig(
            vae=clustering_vae_config(),
            vae_batches_per_epoch=2,
            aic_candidates=(1, 2, 3),
            fit_max_states=60,
            gmm_warm_start=warm_start,
        )
    )
    space = GoalSpace(80, np.ones(80, bool))
    return Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(48, 48, 3), seed=0)


def epoch_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Dark, mid and bright frames: three clusters."""
    level = rng.choice([10, 120, 240], size=n)
    return np.clip(level[:, None, None, None] + rng.integers(-8, 9, (n, 48, 48, 3)), 0, 255).astype(np.uint8)


def test_warm_state_survives_a_checkpoint(tmp_path, monkeypatch):
    """A Grimgep saved after an update and loaded into a fresh one labels, and warm-starts, the
    next epochs exactly as the uninterrupted one."""

    def encode(x):
        return x.reshape(len(x), -1)[:, :4].astype(np.float32)

    carried = []
    original = clustering._warm_init
    monkeypatch.setattr(clustering, "_warm_init", lambda *a: carried.append(original(*a)) or carried[-1])
    data = np.random.default_rng(5)
    imgs = epoch_states(data, 80)
    later = [epoch_states(data, 20) for _ in range(2)]
    a = make_grim(True)
    a.add_states(np.arange(60), imgs[:60])
    a.update(imgs[:60], encode, np.random.default_rng(0))
    assert a.gmm_warm and a.embedder.drift() is None  # first fit: nothing to carry yet
    runs.save_checkpoint(tmp_path, a.state_dict())  # a weights-only file, as a run writes
    saved = runs.from_checkpoint(torch.load(tmp_path / runs.CHECKPOINT, weights_only=True))
    b = make_grim(True)
    b.load_state_dict(saved)
    assert b.gmm_warm.keys() == a.gmm_warm.keys()
    stored = imgs[:60]
    for i, new in enumerate(later):
        flat = np.arange(60 + 10 * i, 70 + 10 * i) % 80
        stored = np.concatenate([stored, new[:10]]) if len(stored) < 80 else stored
        for g in (a, b):
            g.add_states(flat, new[:10])
        sa = a.update(stored, encode, np.random.default_rng(10 + i))
        sb = b.update(stored, encode, np.random.default_rng(10 + i))
        assert a.embedder.drift() is not None
        assert sa.aic == sb.aic and sa.sizes == sb.sizes
        np.testing.assert_array_equal(a.labels, b.labels)
    assert len(carried) == 2 * 2 * 3 and all(c is not None for c in carried)  # 2 runs, 2 epochs, 3 k: all warm
    # a checkpoint of before the warm start (no gmm_warm, no drift state) loads: a cold start
    old = {k: v for k, v in saved.items() if k != "gmm_warm"}
    old["embedder"] = {k: v for k, v in saved["embedder"].items() if k not in ("prev_x", "written")}
    c = make_grim(True)
    c.load_state_dict(old)
    assert c.gmm_warm == {} and c.embedder.prev_x is None


@pytest.mark.integration
def test_resume_with_warm_start_reproduces(tmp_path, monkeypatch):
    """`test_resume_with_grim_reproduces` with the warm start on: a run stopped after epoch 2
    and resumed writes the same metrics and cluster logs as the uninterrupted one."""
    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    cfg.grim.clustering.gmm_warm_start = True
    cfg.epochs, cfg.checkpoint_every, cfg.eval_every = 4, 1, 4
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
    assert [(r["aic"], r["sizes"], r["alp"]) for r in la] == [(r["aic"], r["sizes"], r["alp"]) for r in lb]
