"""GRIMGEP's configs (clustering, ALP, bandit) and its typed choices.

Plain dataclasses with no heavy imports: reading or validating a config never loads torch.
"""

from __future__ import annotations

import dataclasses
import enum

from grimgep import checks
from grimgep.imgep.config import VAEConfig, clustering_vae_config


class ClusterSampling(enum.StrEnum):
    """How GRIMGEP's bandit draws a cluster per goal (the CLI's `--cluster-sampling` values)."""

    lp = "lp"
    """By absolute learning progress: ``(1 - u) ALP^T / sum ALP^T + u / C`` (GRIMGEP)."""
    uni = "uni"
    """Uniformly over the non-empty clusters (the GRIM-UNI ablation)."""


class AlpEstimator(enum.StrEnum):
    """How a cluster's ALP is estimated from its history (``--grim.alp-estimator`` values)."""

    paper = "paper"
    """``|mean(first half) - mean(second half)|`` (the paper's equation)."""
    denoised = "denoised"
    """The paper's ALP less the ALP the history's noise alone gives, floored at 0:
    ``max(ALP - 2 s / sqrt(pi m), 0)``, ``s`` the within-half standard deviation and ``m`` the
    half length (:func:`grimgep.grim.alp.alp_noise_from_histories`). A cluster where nothing is
    learnt then has ALP 0 instead of a positive one from the noise of its half-means."""


class HistoryReading(enum.StrEnum):
    """Which epochs a cluster's performance history holds (``--grim.history-reading``): the paper keeps
    "only the last l epochs" of each history."""

    calendar = "calendar"
    """The last ``window`` epochs of the run: an entry for each of them in which a goal of the cluster
    was attempted (the paper's loop appends each epoch's mean, then keeps the last l epochs)."""
    attempts = "attempts"
    """The last ``window`` epochs in which a goal of the cluster was attempted, however far back (for a
    cluster drawn once in ten epochs, 500 epochs): the reading every archived experiment ran with."""


class FitSample(enum.StrEnum):
    """Which stored states the clustering is fitted on (``--grim.clustering.fit-sample``)."""

    uniform = "uniform"
    """``fit_max_states`` goal candidates drawn uniformly (the paper's reading: all states, subsampled)."""
    novelty = "novelty"
    """Beyond the paper: ``fit_max_states`` candidates drawn without replacement by the underlying sampler's
    ``p_imgep`` (CountBased's or Skew-Fit's novelty), for the PCA and the GMM, so that rare states weigh in
    the fit; every candidate is still labelled."""


class GmmCovariance(enum.StrEnum):
    """The GMM's covariance (``--grim.clustering.gmm-covariance``: sklearn's ``covariance_type``)."""

    full = "full"
    tied = "tied"
    diag = "diag"
    spherical = "spherical"


class BackboneRuntime(enum.StrEnum):
    """Where the pretrained backbone runs (``--grim.clustering.backbone-runtime``)."""

    auto = "auto"
    """ONNX Runtime on a CPU device, PyTorch on CUDA."""
    torch = "torch"
    onnx = "onnx"


#: Embedders of the clustering component, by name (built by ``grimgep.grim.clustering.EMBEDDERS``;
#: :func:`grimgep.grim.clustering.register_embedder` adds a name here).
EMBEDDER_NAMES: list[str] = ["vae", "pretrained"]


@dataclasses.dataclass
class ClusteringConfig:
    """Embedding + GMM of GRIMGEP's clustering component."""

    embedder: str = "vae"
    """`vae` (clustering VAE, the paper's 2D setting) or `pretrained` (backbone + PCA, 3D)."""
    n_clusters: int = 0
    """GMM components; 0 selects k by AIC among `aic_candidates` every epoch (paper 2D)."""
    aic_candidates: tuple[int, ...] = (1, 3, 5, 7, 9, 11, 13, 15, 17, 19)
    """Candidate component counts for AIC selection."""
    fit_max_states: int = 5000
    """GMM (and PCA) fit on at most this many random stored states; prediction covers all."""
    fit_sample: FitSample = FitSample.uniform
    """How those states are drawn: `uniform` (the paper's), or `novelty` (by the underlying sampler's
    distribution: beyond the paper, ``docs/horizon/clusters.md``)."""
    gmm_covariance: GmmCovariance = GmmCovariance.full
    """sklearn GaussianMixture covariance_type."""
    gmm_max_iter: int = 100
    """EM iterations per GMM fit."""
    gmm_warm_start: bool = False
    """Start each candidate k's EM from the previous epoch's fit with that k, carried into the new
    embedding by the embedder's drift map (the PCA change; for the clustering VAE, a least-squares
    affine map between its two latest embeddings); k-means when there is none. Same EM (tol,
    `gmm_max_iter`) and AIC rule. Off by default: on `repro-2d` / `repro-3d` embeddings the warm fits,
    chained over epochs, were no faster than k-means starts and ended in worse optima (2D: another k
    in 4 of 14 fits; 3D: 1.4 nats per state lower on average), ``benchmarks/bench_grim_share.py``."""
    vae: VAEConfig = dataclasses.field(default_factory=clustering_vae_config)
    """The clustering VAE (embedder `vae`)."""
    vae_batches_per_epoch: int = 100
    """Clustering-VAE batches (of `vae.batch_size`) trained each epoch; the paper does not give a number."""
    backbone: str = "efficientnet-lite0"
    """Embedder `pretrained`: `efficientnet-lite0`, or a path to a TorchScript (.pt) or ONNX (.onnx) file
    mapping float images (B, 3, H, W) scaled as (x - 127) / 128 to features (B, F) or maps (B, F, h, w)."""
    backbone_runtime: BackboneRuntime = BackboneRuntime.auto
    """Embedder `pretrained` with `efficientnet-lite0`: `auto` (ONNX Runtime on a CPU device, PyTorch on CUDA),
    `torch`, or `onnx` (the backbone exported to ONNX once per process, in memory, and run by ONNX Runtime)."""
    backbone_input: int = 96
    """Embedder `pretrained`: side (pixels) the frames are resized to, bilinearly, before the backbone; 0 keeps
    them as they are (48x48 gives EfficientNet-Lite0 a 2x2 last feature map). 96: rooms separate better than
    at 48 (purity 0.72 vs 0.53) at a quarter of 224's cost (``studies/embedder_input_probe.py``)."""
    pca_dim: int = 25
    """Embedder `pretrained`: PCA dimension (paper: 25)."""

    def validate(self) -> None:
        if self.embedder not in EMBEDDER_NAMES:
            raise ValueError(
                f"unknown embedder {self.embedder!r}; choose one of {EMBEDDER_NAMES} (an embedder of your own: "
                "grimgep.grim.clustering.register_embedder in a module named by --imports)"
            )
        if self.n_clusters < 0 or (self.n_clusters == 0 and not self.aic_candidates):
            raise ValueError("n_clusters must be >= 0 (0 = AIC selection, which needs aic_candidates)")
        if any(k <= 0 for k in self.aic_candidates) or self.fit_max_states <= 1 or self.pca_dim <= 0:
            raise ValueError("aic_candidates must be > 0, fit_max_states > 1 and pca_dim > 0")
        if self.vae_batches_per_epoch < 0:
            raise ValueError("vae_batches_per_epoch must be >= 0")
        for name, kind in (
            ("gmm_covariance", GmmCovariance),
            ("backbone_runtime", BackboneRuntime),
            ("fit_sample", FitSample),
        ):
            setattr(self, name, checks.choice(kind, getattr(self, name), name))  # typed from here on
        if self.backbone_input < 0 or 0 < self.backbone_input < 32:
            raise ValueError(f"backbone_input must be 0 (frames as they are) or >= 32, got {self.backbone_input}")
        self.vae.validate()


#: Where the pretrained backbone runs: the :class:`BackboneRuntime` values.
BACKBONE_RUNTIMES = tuple(BackboneRuntime)


@dataclasses.dataclass
class GrimConfig:
    """GRIMGEP's hyperparameters (paper values by default)."""

    temperature: float = 5.0
    """T: the bandit's exponent on ALP."""
    uniform_share: float = 0.2
    """Share of the bandit's probability spread uniformly over clusters."""
    window: int = 50
    """l: epochs kept in each cluster's performance history."""
    history_reading: HistoryReading = HistoryReading.calendar
    """`calendar`: a history holds the run's last `window` epochs (those with attempts); `attempts`: the last
    `window` epochs with attempts, however old (``docs/horizon``: at epoch 200 of a 3D run every cluster's
    50 such epochs reach back 96 to 200 epochs, and the two readings' bandits are 0.73 apart in total variation)."""
    history_epochs: int = 0
    """Keep the (goal, last state) pairs of the last this many epochs only, and forget older ones; 0 keeps every
    pair (the paper's rule). Every stored pair is re-encoded each epoch, so with 0 a GRIMGEP epoch's time and
    memory grow with the run (``docs/benchmarks/long-runs.md``); a cap of at least `window`
    bounds both. A cluster whose goals were attempted in fewer than `window` of those epochs then has a
    shorter history than under the paper's rule."""
    alp_estimator: AlpEstimator = AlpEstimator.paper
    """`paper` (|difference of the half-means|) or `denoised` (that less its noise estimate, floored at 0)."""
    fair_start_goals: int = 0
    """Fair start for new clusters (beyond the paper; 0, the default, is the paper's rule): up to this many of
    each epoch's exploration goals go, one each, to the clusters whose ALP cannot be estimated yet (fewer than
    two epochs of attempts in their history), fewest attempts first; the bandit draws the others. Under the
    paper's rule such a cluster has ALP 0 and only the uniform share (0.2 / 25 = 0.008 of a goal), so a cluster
    of rare states is refitted away before it is ever estimated. HER and VAE goals keep the bandit's draw."""
    clustering: ClusteringConfig = dataclasses.field(default_factory=ClusteringConfig)
    """Embedder and GMM."""

    def validate(self) -> None:
        self.alp_estimator = checks.choice(AlpEstimator, self.alp_estimator, "alp_estimator")  # typed from here on
        self.history_reading = checks.choice(HistoryReading, self.history_reading, "history_reading")
        check_bandit(self.temperature, self.uniform_share)
        if self.window < 2:
            raise ValueError(f"grim window must be >= 2 (ALP compares two halves of it), got {self.window}")
        if not isinstance(self.fair_start_goals, int) or self.fair_start_goals < 0:
            raise ValueError(
                f"grim fair_start_goals must be an int >= 0 (0: the paper's rule), got {self.fair_start_goals!r}"
            )
        if self.history_epochs != 0 and self.history_epochs < self.window:
            raise ValueError(
                f"grim history_epochs must be 0 (keep every pair, the paper's rule) or at least the window "
                f"({self.window}), got {self.history_epochs}: a shorter memory would cut every cluster's history"
            )
        self.clustering.validate()


def check_bandit(temperature: float, uniform_share: float) -> None:
    """The cluster bandit's parameters, as :class:`GrimConfig` and :func:`grimgep.grim.bandit.cluster_probabilities`
    both accept them: ``temperature`` finite and > 0, ``uniform_share`` in [0, 1]."""
    import math

    if not (isinstance(temperature, (int, float)) and math.isfinite(temperature) and temperature > 0):
        raise ValueError(
            f"grim temperature must be a finite number > 0 (the bandit raises ALP to it), got {temperature}"
        )
    if not (isinstance(uniform_share, (int, float)) and 0 <= uniform_share <= 1):
        raise ValueError(f"grim uniform_share must be in [0, 1], got {uniform_share}")
