import math

import numpy as np
import torch
from torch.distributions import Normal

from grimgep.vae import ConvVAE, VAEConfig, VAETrainer, clustering_vae_config, reward_vae_config

TINY = VAEConfig(latent_dim=2, enc_kernels=(3,), enc_channels=(2,), enc_strides=(3,), dec_kernels=(),
                 dec_channels=(), dec_strides=(), dec_input_channels=2)


def test_paper_architectures_shapes():
    vae = ConvVAE(reward_vae_config())
    x = torch.rand(4, 3, 48, 48)
    assert vae.encoder(x).shape == (4, 64 * 3 * 3)  # 48 -> 15 -> 7 -> 3
    mu, logvar = vae.encode(x)
    assert mu.shape == (4, 16) and vae.decode(mu).shape == (4, 3, 48, 48)
    assert vae.decoder[-1].kernel_size == (6, 6) and vae.decoder[-1].stride == (3, 3)
    small = ConvVAE(clustering_vae_config())
    assert small.encoder(x).shape == (4, 4 * 7 * 7)
    assert small.encode(x)[0].shape == (4, 3) and small.decode(small.encode(x)[0]).shape == (4, 3, 48, 48)


def test_importance_sampled_log_px_matches_direct_computation():
    torch.manual_seed(0)
    vae = ConvVAE(TINY, (12, 12, 3))
    x = torch.rand(3, 3, 12, 12)
    eps = torch.randn(5, 3, 2)
    w = vae.log_px_terms(x, eps)  # (K, B)
    mu, logvar = vae.encode(x)
    std = (0.5 * logvar).exp()
    for k in range(5):
        for b in range(3):
            z = mu[b] + eps[k, b] * std[b]
            recon = vae.decode(z[None])[0]
            direct = (Normal(0.0, 1.0).log_prob(z).sum() + Normal(recon, 1.0).log_prob(x[b]).sum()
                      - Normal(mu[b], std[b]).log_prob(z).sum())
            torch.testing.assert_close(w[k, b], direct, rtol=1e-5, atol=1e-3)


def test_log_px_estimators():
    torch.manual_seed(0)
    vae = ConvVAE(TINY, (12, 12, 3))
    imgs = np.random.default_rng(0).integers(0, 255, (4, 12, 12, 3), dtype=np.uint8)
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    mean = vae.log_px(imgs, torch.device("cpu"), g(), 10, "mean")
    lme = vae.log_px(imgs, torch.device("cpu"), g(), 10, "logmeanexp")
    x = torch.as_tensor(imgs).permute(0, 3, 1, 2).float() / 255
    eps = torch.randn((10, 4, 2), generator=g())
    w = vae.log_px_terms(x, eps).double()
    np.testing.assert_allclose(mean, w.mean(0).numpy(), rtol=1e-6)
    np.testing.assert_allclose(lme, (torch.logsumexp(w, 0) - math.log(10)).numpy(), rtol=1e-6)
    assert np.all(lme >= mean - 1e-9)  # Jensen


def test_training_reduces_loss_and_is_seeded():
    imgs = np.random.default_rng(0).integers(0, 255, (64, 12, 12, 3), dtype=np.uint8)
    runs = []
    for _ in range(2):
        tr = VAETrainer(TINY, (12, 12, 3), torch.device("cpu"), seed=1)
        first = tr.train_batches([imgs[:32]])["loss"]
        for _ in range(20):
            last = tr.train_batches([imgs[:32], imgs[32:]])["loss"]
        runs.append((first, last))
    assert runs[0][1] < runs[0][0]
    assert runs[0] == runs[1]


def test_latent_means_chunks_match_one_pass():
    torch.manual_seed(0)
    vae = ConvVAE(TINY, (12, 12, 3))
    imgs = np.random.default_rng(1).integers(0, 255, (10, 12, 12, 3), dtype=np.uint8)
    np.testing.assert_allclose(vae.latent_means(imgs, torch.device("cpu"), batch=3),
                               vae.latent_means(imgs, torch.device("cpu"), batch=100), rtol=1e-5, atol=1e-6)
