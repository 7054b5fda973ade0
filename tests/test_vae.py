import copy
import math

import numpy as np
import pytest
import torch
from torch.distributions import Normal

from grimgep.imgep.vae import ConvVAE, VAEConfig, VAETrainer, clustering_vae_config, reward_vae_config, to_float

TINY = VAEConfig(
    latent_dim=2,
    enc_kernels=(3,),
    enc_channels=(2,),
    enc_strides=(3,),
    dec_kernels=(),
    dec_channels=(),
    dec_strides=(),
    dec_input_channels=2,
)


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
    w = vae.log_px_terms(x, eps, decoder_logvar=0.0)  # (K, B), identity-variance decoder
    mu, logvar = vae.encode(x)
    std = (0.5 * logvar).exp()
    for k in range(5):
        for b in range(3):
            z = mu[b] + eps[k, b] * std[b]
            recon = vae.decode(z[None])[0]
            direct = (
                Normal(0.0, 1.0).log_prob(z).sum()
                + Normal(recon, 1.0).log_prob(x[b]).sum()
                - Normal(mu[b], std[b]).log_prob(z).sum()
            )
            torch.testing.assert_close(w[k, b], direct, rtol=1e-5, atol=1e-3)


def test_skewfit_density_uses_rlkits_decoder_variance_e():
    """rlkit: p(x|z) = N(decode(z), exp(1)) per pixel. Hand formula on fixed tensors, the
    encoder and decoder replaced by known maps so every term is computed by hand."""

    class Fixed(ConvVAE):
        def encode(self, x):
            return torch.tensor([[0.5, -1.0]]), torch.tensor([[math.log(0.25), 0.0]])  # std 0.5 and 1

        def decode(self, z):
            return torch.full((len(z), 3, 2, 2), 0.5)

    vae = Fixed(TINY, (12, 12, 3))
    x = torch.tensor([0.0, 1.0, 0.5, 0.25] * 3).view(1, 3, 2, 2)  # 12 pixels
    eps = torch.tensor([[[2.0, 0.0]]])  # (K=1, B=1, L=2): z = (0.5 + 2 * 0.5, -1) = (1.5, -1)
    sq = 3 * (0.25 + 0.25 + 0.0 + 0.0625)  # sum of (x - 0.5)^2 over the 12 pixels = 1.6875
    log_pz = -0.5 * (1.5**2 + 1.0) - math.log(2 * math.pi)
    log_qz = -0.5 * (2.0**2 + 0.0) - 0.5 * math.log(0.25) - math.log(2 * math.pi)
    for logvar in (1.0, 0.0):
        log_pxz = -0.5 * (sq / math.exp(logvar) + 12 * (math.log(2 * math.pi) + logvar))
        w = vae.log_px_terms(x, eps, decoder_logvar=logvar)
        assert w.shape == (1, 1)
        assert abs(float(w) - (log_pz + log_pxz - log_qz)) < 1e-4
    assert abs(float(vae.log_px_terms(x, eps)) - float(vae.log_px_terms(x, eps, decoder_logvar=1.0))) == 0  # default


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


def test_a_training_step_is_adams_first_step_on_the_loss_and_is_seeded():
    """One batch: the reported loss is the model's loss on it (the trainer's generator, seeded as the
    trainer seeds it), and every parameter moves by Adam's first step, ``-lr g / (|g| + eps)``; two
    trainers of one seed give the same losses over 20 steps."""
    cpu = torch.device("cpu")
    imgs = np.random.default_rng(0).integers(0, 255, (64, 12, 12, 3), dtype=np.uint8)
    tr = VAETrainer(TINY, (12, 12, 3), cpu, seed=1)
    ref = copy.deepcopy(tr.model).train()
    loss, _ = ref.loss(to_float(imgs[:32], cpu), torch.Generator(device=cpu).manual_seed(1))
    loss.backward()
    got = tr.train_batches([imgs[:32]])
    assert got["loss"] == pytest.approx(loss.item(), rel=1e-6)
    group = tr.opt.param_groups[0]
    for p0, p1 in zip(ref.parameters(), tr.model.parameters(), strict=True):
        want = p0.detach() - TINY.lr * p0.grad / (p0.grad.abs() + group["eps"])  # the config's rate
        torch.testing.assert_close(p1.detach(), want, rtol=1e-5, atol=1e-8)
    losses = []
    for _ in range(2):
        tr = VAETrainer(TINY, (12, 12, 3), cpu, seed=1)
        losses.append([tr.train_batches([imgs[:32], imgs[32:]])["loss"] for _ in range(20)])
    assert losses[0] == losses[1]


def test_latent_means_chunks_match_one_pass():
    torch.manual_seed(0)
    vae = ConvVAE(TINY, (12, 12, 3))
    imgs = np.random.default_rng(1).integers(0, 255, (10, 12, 12, 3), dtype=np.uint8)
    np.testing.assert_allclose(
        vae.latent_means(imgs, torch.device("cpu"), batch=3),
        vae.latent_means(imgs, torch.device("cpu"), batch=100),
        rtol=1e-5,
        atol=1e-6,
    )


@torch.no_grad()
def _hand_loss(vae, x, eps, beta, reduction):
    """The loss written out element by element: rlkit's ConvVAE + ConvVAETrainer formula."""
    mu, logvar = vae.encode(x)
    b, L = mu.shape
    rec_terms, kls = [], []
    for i in range(b):
        z = mu[i] + eps[i] * (0.5 * logvar[i]).exp()
        recon = vae.decode(z[None])[0]
        err = [(float(recon.flatten()[j]) - float(x[i].flatten()[j])) ** 2 for j in range(x[i].numel())]
        rec_terms.append(err)
        kls.append(
            sum(
                -0.5 * (1 + float(logvar[i, d]) - float(mu[i, d]) ** 2 - math.exp(float(logvar[i, d])))
                for d in range(L)
            )
        )
    if reduction == "mean":  # -log_prob = F.mse_loss(..., mean) over batch and pixels
        rec = sum(sum(t) for t in rec_terms) / sum(len(t) for t in rec_terms)
    else:
        rec = sum(sum(t) for t in rec_terms) / b
    return rec + beta * sum(kls) / b, rec, sum(kls) / b


def test_loss_matches_hand_formula_rlkit_mean_and_sum():
    x = torch.rand(3, 3, 12, 12, generator=torch.Generator().manual_seed(4))
    for reduction in ("mean", "sum"):
        cfg = VAEConfig(**{**TINY.__dict__, "beta": 20.0, "recon_reduction": reduction})
        torch.manual_seed(0)
        vae = ConvVAE(cfg, (12, 12, 3))
        eps = torch.randn((3, 2), generator=torch.Generator().manual_seed(9))
        total, parts = vae.loss(x, torch.Generator().manual_seed(9))
        want, rec, kl = _hand_loss(vae, x, eps, 20.0, reduction)
        assert math.isclose(float(parts["recon"]), rec, rel_tol=1e-5)
        assert math.isclose(float(parts["kl"]), kl, rel_tol=1e-4, abs_tol=1e-7)
        assert math.isclose(float(total), want, rel_tol=1e-5)
    # the two readings differ by the image size: sum = mean * H * W * C
    torch.manual_seed(0)
    a = ConvVAE(VAEConfig(**{**TINY.__dict__, "recon_reduction": "mean"}), (12, 12, 3))
    torch.manual_seed(0)
    s = ConvVAE(VAEConfig(**{**TINY.__dict__, "recon_reduction": "sum"}), (12, 12, 3))
    ra = a.loss(x, torch.Generator().manual_seed(1))[1]["recon"]
    rs = s.loss(x, torch.Generator().manual_seed(1))[1]["recon"]
    torch.testing.assert_close(rs, ra * 12 * 12 * 3)


def test_rlkit_decoder_range_and_variance_floor():
    torch.manual_seed(0)
    vae = ConvVAE(TINY, (12, 12, 3))
    with torch.no_grad():  # push the decoder far outside [0, 1]
        for p in vae.decoder.parameters():
            p.mul_(1000.0)
    x = torch.rand(5, 3, 12, 12)
    out = vae.decode(torch.randn(5, 2) * 10)
    assert out.min() >= 0.0 and out.max() <= 1.0 and (out == 0).any() and (out == 1).any()
    _, logvar = vae.encode(x)
    assert torch.all(logvar >= math.log(1e-3) - 1e-6)  # log(min_variance) + |fc|
    raw = ConvVAE(VAEConfig(**{**TINY.__dict__, "clamp_output": False, "min_variance": 0.0}), (12, 12, 3))
    with torch.no_grad():
        for p in raw.decoder.parameters():
            p.mul_(1000.0)
    o = raw.decode(torch.randn(5, 2) * 10)
    assert o.min() < 0 or o.max() > 1


def test_log_px_with_a_bf16_decoder_is_the_fp32_estimate_up_to_rounding():
    """`--precision bf16` decodes under autocast; densities stay float32 and within bf16 rounding.

    The squared error of each pixel is computed from a bfloat16 decoder mean (8 significant
    bits): per image the estimate moved by at most 0.0063 nats here, against a spread of about
    1,000 nats between these images, so the skewed priorities keep their order.
    """
    torch.manual_seed(0)
    vae = ConvVAE(reward_vae_config())
    imgs = np.random.default_rng(1).integers(0, 255, (16, 48, 48, 3), dtype=np.uint8)
    imgs[8:] //= 4  # two groups of clearly different density
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    f32 = vae.log_px(imgs, torch.device("cpu"), g(), 4)
    b16 = vae.log_px(imgs, torch.device("cpu"), g(), 4, decode_dtype=torch.bfloat16)
    assert b16.dtype == np.float64
    assert np.abs(b16 - f32).max() < 0.02
    assert not np.array_equal(b16, f32)  # the decoder really ran in bf16
    assert np.array_equal(np.argsort(f32), np.argsort(b16))
