"""Configs of the underlying IMGEP's parts (reward VAE, SAC, HER, goal sampler).

Plain dataclasses with no heavy imports: reading or validating a config never loads torch.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from grimgep import checks

RECON_REDUCTIONS = ("mean", "sum")


@dataclasses.dataclass
class VAEConfig:
    """Architecture and optimisation of a conv beta-VAE."""

    latent_dim: int = 16
    """Size of the representation (latent means are what the policy and reward see)."""
    beta: float = 20.0
    """Weight of the KL term."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 128
    """States per training batch."""
    enc_kernels: tuple[int, ...] = (5, 3, 3)
    """Encoder conv kernel sizes."""
    enc_channels: tuple[int, ...] = (16, 32, 64)
    """Encoder conv channels."""
    enc_strides: tuple[int, ...] = (3, 2, 2)
    """Encoder conv strides."""
    dec_kernels: tuple[int, ...] = (3, 3)
    """Decoder transposed-conv kernel sizes (before the output layer)."""
    dec_channels: tuple[int, ...] = (32, 16)
    """Decoder transposed-conv channels (before the output layer)."""
    dec_strides: tuple[int, ...] = (2, 2)
    """Decoder transposed-conv strides (before the output layer)."""
    dec_input_channels: int = 64
    """Channels of the 3x3 tensor the decoder starts from."""
    recon_reduction: str = "mean"
    """`mean`: squared error averaged over batch and pixels (rlkit's `ConvVAETrainer`);
    `sum`: summed over the pixels of an image, averaged over the batch."""
    min_variance: float = 1e-3
    """Posterior variance floor: logvar = log(min_variance) + |fc(h)| (rlkit); 0 = an
    unconstrained logvar clamped to [-10, 10]."""
    clamp_output: bool = True
    """Clamp the decoder mean to [0, 1] (rlkit's identity-variance Gaussian decoder)."""

    def validate(self) -> None:
        if self.latent_dim <= 0 or self.batch_size <= 0 or self.lr <= 0 or self.beta < 0:
            raise ValueError("VAE latent_dim, batch_size and lr must be > 0 and beta >= 0")
        if not len(self.enc_kernels) == len(self.enc_channels) == len(self.enc_strides) > 0:
            raise ValueError("VAE enc_kernels, enc_channels and enc_strides must have the same, non-zero length")
        if not len(self.dec_kernels) == len(self.dec_channels) == len(self.dec_strides):
            raise ValueError("VAE dec_kernels, dec_channels and dec_strides must have the same length")
        if self.recon_reduction not in RECON_REDUCTIONS:
            raise ValueError(f"VAE recon_reduction must be one of {RECON_REDUCTIONS}, got {self.recon_reduction!r}")
        if not 0 <= self.min_variance < 1:
            raise ValueError(f"VAE min_variance must be in [0, 1) (rlkit: 1e-3; 0 = no floor), got {self.min_variance}")


def reward_vae_config() -> VAEConfig:
    """The reward VAE of RIG / Skew-Fit's Visual Door experiment."""
    return VAEConfig()


def clustering_vae_config() -> VAEConfig:
    """GRIMGEP's clustering VAE (paper, Table "Clustering VAE hyperparameters")."""
    return VAEConfig(
        latent_dim=3,
        beta=1.0,
        enc_kernels=(5, 3),
        enc_channels=(4, 4),
        enc_strides=(3, 2),
        dec_kernels=(3, 3),
        dec_channels=(4, 4),
        dec_strides=(2, 2),
        dec_input_channels=4,
    )


class SACImpl(enum.StrEnum):
    """Which SAC trains (``--sac.impl``)."""

    fused = "fused"
    """The fast SAC (``grimgep.imgep.sac``), float32 or bf16."""
    plain = "plain"
    """The same losses as CleanRL writes them (``grimgep.imgep.sac_plain``), float32 only."""


#: SAC implementations (``--sac.impl``), the :class:`SACImpl` values.
SAC_IMPLS = tuple(SACImpl)


@dataclasses.dataclass
class SACConfig:
    """Hyper-parameters of :class:`SAC`."""

    hidden_sizes: tuple[int, ...] = (400, 300)
    """Hidden layer widths of the policy and of each Q network (ReLU MLPs)."""
    lr: float = 1e-3
    """Adam learning rate of the policy, the Q networks and the entropy coefficient."""
    gamma: float = 0.99
    """Discount factor, in (0, 1]."""
    tau: float = 1e-3
    """Polyak coefficient of the soft target update done after every gradient step, in (0, 1]."""
    batch_size: int = 1024
    """Minibatch size the caller is expected to sample (informational for :class:`SAC`)."""
    target_entropy: float | None = None
    """Target policy entropy of the automatic temperature tuning; None means ``-act_dim``."""
    init_log_alpha: float = 0.0
    """Initial value of ``log(alpha)``, the log entropy coefficient."""
    impl: SACImpl = SACImpl.fused
    """`fused`: the fast SAC (``grimgep.imgep.sac``, float32 or bf16); `plain`: the same losses written as
    CleanRL writes them (``grimgep.imgep.sac_plain``: nn.Linear, autograd; float32 only), the reference
    the fused one is tested against. Both start from the same weights for a seed."""

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad field and what to do about it."""
        sizes = tuple(self.hidden_sizes)
        if len(sizes) == 0:
            raise ValueError("SACConfig.hidden_sizes is empty: give at least one hidden width, e.g. (400, 300)")
        if any(int(h) != h or h <= 0 for h in sizes):
            raise ValueError(f"SACConfig.hidden_sizes={sizes}: every hidden width must be a positive integer")
        if not self.lr > 0:
            raise ValueError(f"SACConfig.lr={self.lr}: the learning rate must be > 0, e.g. 1e-3")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"SACConfig.gamma={self.gamma}: the discount must be in (0, 1], e.g. 0.99")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"SACConfig.tau={self.tau}: the polyak coefficient must be in (0, 1], e.g. 1e-3")
        if int(self.batch_size) != self.batch_size or self.batch_size <= 0:
            raise ValueError(f"SACConfig.batch_size={self.batch_size}: the batch size must be a positive integer")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ValueError(f"SACConfig.target_entropy={self.target_entropy}: give a finite float or None (-act_dim)")
        self.impl = checks.choice(SACImpl, self.impl, "SACConfig.impl")  # typed from here on
        if not math.isfinite(self.init_log_alpha):
            raise ValueError(f"SACConfig.init_log_alpha={self.init_log_alpha}: give a finite float, e.g. 0.0")


@dataclasses.dataclass
class HERConfig:
    """Goal relabelling fractions of SAC batches (must sum to 1)."""

    rollout: float = 0.2
    """Keep the goal the episode was collected with."""
    buffer: float = 0.5
    """Replace with a goal drawn from the goal-sampling distribution over the buffer."""
    future: float = 0.3
    """Replace with a state achieved later in the same episode."""

    def validate(self) -> None:
        fr = (self.rollout, self.buffer, self.future)
        if min(fr) < 0 or abs(sum(fr) - 1.0) > 1e-6:
            raise ValueError(f"HER fractions rollout/buffer/future must be >= 0 and sum to 1, got {fr}")


#: The underlying samplers grimgep ships, name -> the label figures and tables print: the one table of
#: sampler names (:data:`grimgep.imgep.samplers.SAMPLERS` builds them; ``register_sampler`` adds yours).
SAMPLER_LABELS: dict[str, str] = {"onlinerig": "OnlineRIG", "skewfit": "Skew-Fit", "countbased": "CountBased"}
BUILTIN_SAMPLERS: tuple[str, ...] = tuple(SAMPLER_LABELS)

#: The rule every registry of grimgep follows (samplers, embedders, experiments): a built-in name is
#: refused; a name of yours registered again replaces the earlier entry, so importing a module twice
#: (a sweep worker, a notebook cell run again) is harmless.
REGISTRY_RULE = "built-in names are refused; registering one of your names again replaces it"


@dataclasses.dataclass
class SamplerConfig:
    """Which goal sampler, and its parameters."""

    name: str = "onlinerig"
    """`onlinerig` (uniform), `skewfit`, `countbased`, or a name registered with
    `grimgep.imgep.samplers.register_sampler` (by a module of `--imports` or an entry point of the
    `grimgep.samplers` group); prefix `grim-` (e.g. `grim-countbased`) wraps it in GRIMGEP."""
    options: dict[str, str] = dataclasses.field(default_factory=dict)
    """Settings of a registered sampler with a settings class of its own, as `--sampler.options NAME VALUE ...`
    (each converted to the type of that class's field); the built-in samplers read the fields below."""
    alpha: float = -1.0
    """Exponent in [-1, 0] of Skew-Fit's density or CountBased's count (0 = uniform)."""
    start_skew_epoch: int = 10
    """Skew-Fit: epochs of uniform priorities before skewing starts."""
    skew_num_samples: int = 10
    """Skew-Fit: K latent samples per state in the importance-sampled log p(x)."""
    skew_estimator: str = "mean"
    """Skew-Fit: `mean` of the K log-weights (rlkit) or `logmeanexp` (IWAE)."""
    skew_decoder_logvar: float = 1.0
    """Skew-Fit: log-variance of the decoder's Gaussian p(x|z) in log p(x). 1 (variance e) is rlkit's
    `compute_log_p_log_q_log_d`, which reads the `ones_like` that `ConvVAE.decode` returns as a
    log-variance; 0 (variance 1, the VAE objective's) skews about e times more sharply at the same alpha."""
    count_grid: int = 3
    """CountBased: images are downsized to count_grid x count_grid cells."""
    count_levels: int = 4
    """CountBased: each channel is quantised to this many values."""

    def validate(self) -> None:
        """The sampler's parameters (its name is parsed where the run is built:
        :class:`grimgep.training.config.SamplerName`)."""
        if not -1.0 <= self.alpha <= 0.0:
            raise ValueError(f"sampler alpha must be in [-1, 0] (paper: -0.25, -0.5, -0.75, -1), got {self.alpha}")
        if self.skew_num_samples <= 0:
            raise ValueError("skew_num_samples must be > 0")
        if self.skew_estimator not in ("mean", "logmeanexp"):
            raise ValueError("skew_estimator must be 'mean' or 'logmeanexp'")
        if not -10.0 <= self.skew_decoder_logvar <= 10.0:
            raise ValueError(f"skew_decoder_logvar must be in [-10, 10] (rlkit: 1), got {self.skew_decoder_logvar}")
        if self.start_skew_epoch < 0:
            raise ValueError("start_skew_epoch must be >= 0")
        if self.count_grid <= 0 or not 2 <= self.count_levels <= 256:
            raise ValueError("count_grid must be > 0 and count_levels in [2, 256]")
        if self.count_levels ** (3 * self.count_grid**2) >= 2**63:
            raise ValueError("count_grid/count_levels give more cells than an int64 code holds; lower them")
