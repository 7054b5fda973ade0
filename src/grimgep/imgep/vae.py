"""Convolutional beta-VAE (RIG / Skew-Fit architecture) trained online on replay states.

The same class builds the reward VAE of the underlying explorers (latent 16, beta 20) and
GRIMGEP's small clustering VAE (latent 3, beta 1).

Decoder: a linear layer to a ``(C0, 3, 3)`` tensor, transposed convolutions, then an output
transposed convolution with stride 3 whose kernel makes the image size exact
(48x48: kernel 6, as in rlkit). Gaussian decoder with identity variance on images scaled to
``[0, 1]``.

By default the objective is rlkit's ``ConvVAE`` (``decoder_distribution=
"gaussian_identity_variance"``) with ``ConvVAETrainer``:

* the decoder mean is clamped to ``[0, 1]``;
* the encoder's log-variance is ``log(min_variance) + |fc(h)|`` (``min_variance = 1e-3``);
* ``loss = -log_prob + beta * KL`` where ``log_prob = -mean((x - x_hat)^2)`` over the batch
  *and* the pixels (``F.mse_loss`` with mean reduction), and the KL is summed over the latent
  dimensions and averaged over the batch.

``recon_reduction="sum"`` (squared error summed over the pixels, averaged over the batch)
is the alternative reading; it weighs the KL ``H * W * C`` times less at the same beta.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from grimgep.imgep.config import RECON_REDUCTIONS, VAEConfig, clustering_vae_config, reward_vae_config  # noqa: F401

LOG_2PI = math.log(2 * math.pi)
#: Log-variance of Skew-Fit's decoder density p(x|z) in rlkit (``decode`` returns ones for it).
RLKIT_DECODER_LOGVAR = 1.0


def to_float(images: np.ndarray | torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 images (B, H, W, 3) -> float (B, 3, H, W) in [0, 1] on ``device``."""
    x = torch.as_tensor(images).to(device, non_blocking=True)
    return x.permute(0, 3, 1, 2).float().div_(255.0)


#: Images per forward pass of :meth:`ConvVAE.latent_means`. A latent depends on the batch it is computed
#: in, in its last bits (oneDNN picks kernels by batch size), so callers that cache latents chunk by it.
LATENT_CHUNK = 2048


class ConvVAE(nn.Module):
    def __init__(self, cfg: VAEConfig, image_shape: tuple[int, int, int] = (48, 48, 3)):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        h, w, c = image_shape
        if h != w:
            raise ValueError(f"the conv VAE needs square images, got {h}x{w}")
        layers: list[nn.Module] = []
        size, cin = h, c
        for k, ch, s in zip(cfg.enc_kernels, cfg.enc_channels, cfg.enc_strides):
            layers += [nn.Conv2d(cin, ch, k, s), nn.ReLU()]
            size, cin = (size - k) // s + 1, ch
            if size <= 0:
                raise ValueError(f"image size {h} is too small for the encoder's kernels/strides")
        self.encoder = nn.Sequential(*layers, nn.Flatten())
        flat = cin * size * size
        self.fc_mu = nn.Linear(flat, cfg.latent_dim)
        self.fc_logvar = nn.Linear(flat, cfg.latent_dim)
        if cfg.min_variance > 0:  # rlkit's init_w = 1e-3 for the two latent heads
            for layer in (self.fc_mu, self.fc_logvar):
                nn.init.uniform_(layer.weight, -1e-3, 1e-3)
                nn.init.uniform_(layer.bias, -1e-3, 1e-3)
        self.log_min_var = math.log(cfg.min_variance) if cfg.min_variance > 0 else None

        self.dec_in = (cfg.dec_input_channels, 3, 3)
        self.fc_dec = nn.Linear(cfg.latent_dim, int(np.prod(self.dec_in)))
        dec: list[nn.Module] = []
        size, cin = 3, cfg.dec_input_channels
        for k, ch, s in zip(cfg.dec_kernels, cfg.dec_channels, cfg.dec_strides):
            dec += [nn.ConvTranspose2d(cin, ch, k, s), nn.ReLU()]
            size, cin = (size - 1) * s + k, ch
        out_kernel = h - 3 * (size - 1)
        if out_kernel < 1:
            raise ValueError(f"decoder reaches {size}x{size} before its output layer, too big for {h}x{h} images")
        dec.append(nn.ConvTranspose2d(cin, c, out_kernel, 3))
        self.decoder = nn.Sequential(*dec)
        self.image_dim = h * w * c

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, 3, H, W) in [0, 1] -> mu, logvar (B, latent)."""
        hdn = self.encoder(x)
        if self.log_min_var is None:
            return self.fc_mu(hdn), self.fc_logvar(hdn).clamp(-10.0, 10.0)
        return self.fc_mu(hdn), self.log_min_var + self.fc_logvar(hdn).abs()

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, latent) -> mean image (B, 3, H, W) of the identity-variance Gaussian decoder
        (clamped to [0, 1] when ``clamp_output``)."""
        out = self.decoder(F.relu(self.fc_dec(z)).view(-1, *self.dec_in))
        return out.clamp(0.0, 1.0) if self.cfg.clamp_output else out

    def loss(self, x: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """beta-VAE loss on a batch: ``recon + beta * KL``.

        ``recon`` is ``mean((x - x_hat)^2)`` over batch and pixels (rlkit, ``recon_reduction=
        "mean"``) or the per-image sum of squared errors averaged over the batch (``"sum"``);
        ``KL`` is summed over latent dimensions and averaged over the batch.
        """
        mu, logvar = self.encode(x)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device)
        z = mu + eps * (0.5 * logvar).exp()
        recon = self.decode(z)
        sq = (recon - x).pow(2)
        rec = sq.mean() if self.cfg.recon_reduction == "mean" else sq.flatten(1).sum(1).mean()
        kl = (0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(1)).mean()
        total = rec + self.cfg.beta * kl
        return total, {"recon": rec.detach(), "kl": kl.detach()}

    @torch.no_grad()
    def latent_means(self, images: np.ndarray, device: torch.device, batch: int = LATENT_CHUNK) -> np.ndarray:
        """uint8 images (N, H, W, 3) -> latent means (N, latent) float32, in chunks."""
        out = np.empty((len(images), self.cfg.latent_dim), np.float32)
        for i in range(0, len(images), batch):
            mu, _ = self.encode(to_float(images[i : i + batch], device))
            out[i : i + batch] = mu.cpu().numpy()
        return out

    @torch.no_grad()
    def log_px_terms(
        self,
        x: torch.Tensor,
        eps: torch.Tensor,
        decode_dtype: torch.dtype = torch.float32,
        decoder_logvar: float = RLKIT_DECODER_LOGVAR,
    ) -> torch.Tensor:
        """Importance-sampling log-weights ``log p(z_k) + log p(x|z_k) - log q(z_k|x)``.

        x (B, 3, H, W); eps (K, B, latent) standard normal noise; returns (K, B). Each
        density is the full Gaussian log-density. ``p(x|z) = N(x; decode(z), exp(decoder_logvar))``
        per pixel: ``-0.5 * ((x - x_hat)^2 / v + log(2 pi) + log v)`` summed over the pixels.
        The default ``decoder_logvar = 1`` (variance e) is rlkit's: its ``ConvVAE.decode`` returns
        ``ones_like(x_hat)`` as the decoder's second parameter and ``compute_log_p_log_q_log_d``
        reads it as a log-variance; ``0`` is the identity variance of the training objective.
        ``decode_dtype``: the decoder's K decodes (most of the work) run under autocast in
        this dtype (bfloat16: 2.03x here, ``benchmarks/bench_precision.py``); the encoder and
        every density stay float32.
        """
        mu, logvar = self.encode(x)
        std = (0.5 * logvar).exp()
        z = mu + eps * std  # (K, B, L)
        k, b, ld = z.shape
        log_pz = -0.5 * (z.pow(2) + LOG_2PI).sum(-1)
        log_qz = -0.5 * (eps.pow(2) + LOG_2PI + logvar).sum(-1)
        with torch.autocast(x.device.type, dtype=decode_dtype, enabled=decode_dtype != torch.float32):
            recon = self.decode(z.reshape(k * b, ld)).float().view(k, b, -1)
        inv_var = math.exp(-decoder_logvar)
        log_px_z = -0.5 * ((recon - x.flatten(1)).pow(2) * inv_var + (LOG_2PI + decoder_logvar)).sum(-1)
        return log_pz + log_px_z - log_qz

    @torch.no_grad()
    def log_px(
        self,
        images: np.ndarray,
        device: torch.device,
        generator: torch.Generator,
        num_samples: int = 10,
        estimator: str = "mean",
        batch: int = 512,
        decode_dtype: torch.dtype = torch.float32,
        decoder_logvar: float = RLKIT_DECODER_LOGVAR,
    ) -> np.ndarray:
        """Importance-sampled estimate of ``log p(x)`` for uint8 images (N, H, W, 3) -> (N,).
        ``decoder_logvar``: log-variance of ``p(x|z)`` (:meth:`log_px_terms`; 1 is rlkit's).

        ``estimator="mean"`` averages the K log-weights (rlkit's Skew-Fit, an ELBO-like
        estimate); ``"logmeanexp"`` takes ``log(mean(exp(w)))`` (the IWAE bound, tighter).
        """
        if estimator not in ("mean", "logmeanexp"):
            raise ValueError(f"estimator must be 'mean' or 'logmeanexp', got {estimator!r}")
        out = np.empty(len(images), np.float64)
        for i in range(0, len(images), batch):
            x = to_float(images[i : i + batch], device)
            eps = torch.randn(
                (num_samples, len(x), self.cfg.latent_dim), generator=generator, device=generator.device
            ).to(device)
            w = self.log_px_terms(x, eps, decode_dtype, decoder_logvar)  # (K, B)
            if estimator == "mean":
                val = w.mean(0)
            else:
                val = torch.logsumexp(w, 0) - math.log(num_samples)
            out[i : i + len(x)] = val.double().cpu().numpy()
        return out


class VAETrainer:
    """Owns a :class:`ConvVAE`, its optimiser and generator; trains on uint8 batches."""

    def __init__(self, cfg: VAEConfig, image_shape: tuple[int, int, int], device: torch.device, seed: int):
        with torch.random.fork_rng(devices=[]):  # seeded init without touching global state
            torch.manual_seed(seed)
            self.model = ConvVAE(cfg, image_shape).to(device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.device = device
        self.generator = torch.Generator(device=device).manual_seed(seed)

    def train_batches(self, batches) -> dict[str, float]:
        """One Adam step per uint8 batch (B, H, W, 3); returns mean loss terms."""
        self.model.train()
        tot = {"loss": 0.0, "recon": 0.0, "kl": 0.0}
        n = 0
        acc = torch.zeros(3, device=self.device)
        for images in batches:
            x = to_float(images, self.device)
            loss, parts = self.model.loss(x, self.generator)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            acc += torch.stack([loss.detach(), parts["recon"], parts["kl"]])
            n += 1
        self.model.eval()
        if n == 0:
            return {k: float("nan") for k in tot}
        vals = (acc / n).tolist()
        return dict(zip(tot, vals))

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict(), "gen": self.generator.get_state()}

    def load_state_dict(self, d: dict) -> None:
        self.model.load_state_dict(d["model"])
        self.opt.load_state_dict(d["opt"])
        self.generator.set_state(d["gen"])
