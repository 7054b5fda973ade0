"""Which clustering gives Explore3D's rare out-of-room states clusters of their own? Candidates compared offline.

Run (nothing is trained; run folders are read, never written)::

    nice -n 10 .venv/bin/python studies/cluster_study.py RUN [RUN ...] [--mix-from RUN] [--shares 0.01 0.05]
        [--mix-size 0] [--candidates NAME ...] [--tv-sample 3000] [--seed 0] [--cache DIR] [--out FILE [--overwrite]]

``RUN``: Explore3D run folders of a sweep, each with its ``checkpoint.pt`` (a GRIM run with the pretrained
embedder brings its cached backbone features; for any other run, e.g. the oracle-goal probe, they are computed
here with :class:`~grimgep.grim.clustering.PretrainedEmbedder`, about 3-6 ms a state on one thread; ``--cache``
keeps them for the next call). ``--mix-from RUN`` (one with enough states outside the start room) also builds
buffers of controlled room mix from its stored frames: for each ``--shares`` s, ``round(s * size)`` states drawn
without replacement from its out-of-room goal candidates and the rest from its start-room ones (``--mix-size``; 0:
the largest size that needs no repeat, at most the largest real buffer's).

GRIMGEP's 3D runs cluster every epoch: EfficientNet-Lite0 features (96x96 input) of the goal candidates, PCA to 25
dims fitted on 2,000 random candidates, a full-covariance GMM with k = 25 fitted on another 2,000, then every
candidate labelled. In Explore3D about 1% of a run's candidates lie outside the TV room, and no cluster is made of
them. Each candidate clustering below (:data:`CANDIDATES`, ``--list`` prints them; the two ``oracle-init`` ones
are diagnostics that read the ground truth, to tell a fit that cannot hold a cluster outside from one that does
not find it) is refitted twice with different random draws, on one thread, and scored per refit:

* ``held``: the share of out-of-room states in clusters whose majority (> 1/2) lies outside the start room;
* those clusters, and their sizes;
* ``kept``: a cluster outside in refit 1 is kept when some cluster of refit 2 is mostly outside too and holds at
  least half of its states (matched by overlap): kept clusters of refit 1 / its clusters outside;
* ``tv_isolation`` (:func:`grimgep.training.ground_truth.cluster_quality`) on ``--tv-sample`` candidates rendered
  for the env's ground truth (does the TV still get clusters of its own?);
* CPU and wall seconds of a refit (one thread; CPU seconds are the cost to compare, the cores being shared).

Per buffer it also prints its size, its states by room, and how far the embeddings separate the rooms at all: of
the 10 nearest neighbours of (up to 2,000) out-of-room states, the share outside too (PCA-25 backbone features
and reward-VAE latents; the base rate is the buffer's share outside), where CountBased's novelty lies, how many
start-room frames show another room's objects (through the doors), and, for a GRIM run, its own last clustering
scored the same way.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import pathlib
import sys
import time
import warnings
from collections.abc import Callable

import numpy as np
import torch
from scipy.special import logsumexp
from sklearn.cluster import KMeans
from sklearn.decomposition import PCA
from sklearn.mixture import BayesianGaussianMixture, GaussianMixture
from sklearn.neighbors import NearestNeighbors
from threadpoolctl import threadpool_limits

from grimgep.grim.clustering import PretrainedEmbedder, blas_threads, fit_gmm
from grimgep.grim.config import ClusteringConfig
from grimgep.imgep.config import SamplerConfig
from grimgep.imgep.samplers import GoalSpace, make_sampler
from grimgep.imgep.vae import ConvVAE
from grimgep.suite.report import start_room_of
from grimgep.suite.rooms import _array, rooms_of_checkpoint
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.ground_truth import cluster_quality

#: The clustering of the experiment's GRIM runs (horizon-3d), when no run given is a GRIM run of the pretrained
#: embedder: k = 25, PCA 25, fit on 2,000, full covariances, 100 EM iterations.
DESIGN = ClusteringConfig(embedder="pretrained", n_clusters=25, fit_max_states=2000)
#: States per chunk when the CountBased codes are computed (float64 copies of the images: ~550 MB a chunk).
COUNT_CHUNK = 10_000


# ------------------------------------------------------------------------------------------------ buffers


@dataclasses.dataclass(frozen=True)
class Buffer:
    """The goal candidates of one buffer, and what the candidates and the scores need of them."""

    name: str
    images: np.ndarray  # (N, H, W, 3) uint8
    features: np.ndarray  # (N, F) float32 pooled backbone features
    latents: np.ndarray  # (N, L) float32 reward-VAE latent means
    novelty: np.ndarray  # (N,) CountBased goal_probs over these N states (sum 1)
    rooms: np.ndarray  # (N,) int64 room index into room_names
    vectors: np.ndarray  # (N, 4) float32 ground-truth vectors (x, z, dir, tv_on)
    room_names: tuple[str, ...]
    start: int  # index of the start room in room_names
    tv_rows: np.ndarray  # (m,) rows rendered for the TV's ground truth
    tv_on: np.ndarray  # (m,) bool: the rendered state shows the active TV
    looks_out: np.ndarray  # (m,) bool: the rendered state shows an object of another room than the start room
    origin: str = "goal candidates"  # what its states are, for the report
    run_labels: np.ndarray | None = None  # (N,) a GRIM run's own last clustering of them (None: none)

    @property
    def outside(self) -> np.ndarray:
        """(N,) bool: the state lies outside the start room (doorway included)."""
        return self.rooms != self.start


def draw(n: int, m: int, rng: np.random.Generator, weights: np.ndarray | None = None) -> np.ndarray:
    """Sorted rows (min(m, n),) of n: m drawn without replacement, uniformly or by ``weights`` (n,) >= 0
    (successive draws, as ``Generator.choice``); ``m <= 0`` or ``m >= n``: every row."""
    if m <= 0 or m >= n:
        return np.arange(n)
    if weights is None:
        return np.sort(rng.choice(n, m, replace=False))
    w = np.asarray(weights, np.float64)  # summed in float64: a float32 sum is off by more than choice allows
    return np.sort(rng.choice(n, m, replace=False, p=w / w.sum()))


def candidate_rows(lengths: np.ndarray, states_per_episode: int) -> np.ndarray:
    """Flat indices (Nc,) of the goal candidates of a buffer of episodes with ``lengths`` (E,) transitions:
    steps 1 .. length of each episode (no reset frame, no padding), as :class:`~grimgep.imgep.buffer.EpisodeBuffer`."""
    step = np.arange(states_per_episode)[None, :]  # (1, S)
    lengths = np.asarray(lengths, np.int64)[:, None]  # (E, 1)
    return np.flatnonzero(((step >= 1) & (step <= lengths)).reshape(-1))


def novelty_weights(images: np.ndarray, sampler_cfg: SamplerConfig) -> np.ndarray:
    """CountBased's ``goal_probs()`` (N,) over the states ``images`` (N, H, W, 3) uint8, every one a candidate and
    counted once (a run's counts also hold the states its buffer has dropped: these are the buffer's alone)."""
    n = len(images)
    sampler = make_sampler("countbased", sampler_cfg, GoalSpace(capacity=n, candidates=np.ones(n, bool)))
    for i in range(0, n, COUNT_CHUNK):
        sampler.add_states(np.arange(i, min(i + COUNT_CHUNK, n)), images[i : i + COUNT_CHUNK])
    sampler.begin_epoch(sampler.space.start_exploration + 1)  # exploring: the priorities, not uniform
    return np.asarray(sampler.goal_probs(), np.float64)


def rendered_truth(
    vectors: np.ndarray, m: int, env_id: str, start_room: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rows (m,), tv_on (m,) bool, looks_out (m,) bool)``: m states of ``vectors`` (N, 4) drawn uniformly and
    rendered for the env's ground truth (about 1 ms a state): the frame shows the active TV; it shows an object
    of a room other than ``start_room`` (Explore3D's objects, placed in their rooms)."""
    import gymnasium as gym

    import grimgep  # noqa: F401  (registers the envs)

    rows = draw(len(vectors), m, rng)
    env = gym.make(env_id).unwrapped
    try:
        _, labels, _ = env.ground_truth(np.zeros(len(rows), np.int8), vectors[rows])  # (m, labels)
        names = list(env.label_names)
        room = [env.room_of(env.objects[n if n in env.objects else "tv"].pos) for n in names]  # tv_on/off: the TV
        other = np.array([r != start_room for r in room])  # (labels,)
        tv_on = labels[:, names.index(env.distractor_label)]
    finally:
        env.close()
    return rows, np.asarray(tv_on, bool), labels[:, other].any(1)


def check_run(run: pathlib.Path) -> config_mod.TrainConfig:
    """The config of an Explore3D run folder holding a checkpoint; ``SystemExit`` saying what is wrong otherwise."""
    if not (run / runs.CONFIG).exists():
        raise SystemExit(f"{run} is not a run folder (no {runs.CONFIG}): give run folders of a sweep")
    if not (run / runs.CHECKPOINT).exists():
        raise SystemExit(f"{run} has no {runs.CHECKPOINT}: nothing to cluster (archives keep none; train it first)")
    cfg = config_mod.load(run / runs.CONFIG, validate=False)
    if not cfg.env_id.split("/")[-1].startswith("Explore3D"):
        raise SystemExit(f"{run} is a run of {cfg.env_id}, not of Explore3D: this study needs Explore3D's rooms")
    return cfg


def design_of(cfgs: list[config_mod.TrainConfig]) -> ClusteringConfig:
    """The clustering of the first GRIM run of the pretrained embedder among ``cfgs``, else :data:`DESIGN`."""
    for cfg in cfgs:
        if cfg.sampler.name.startswith("grim-") and cfg.grim.clustering.embedder == "pretrained":
            return cfg.grim.clustering
    return DESIGN


def checkpoint_features(
    ckpt: dict, cfg: config_mod.TrainConfig, rows: np.ndarray, design: ClusteringConfig
) -> np.ndarray | None:
    """A GRIM run's cached backbone features (Nc, F) of the candidates at flat indices ``rows`` (Nc,), when its
    embedder is the design's; None otherwise (compute them: :meth:`PretrainedEmbedder.features_of`)."""
    c = cfg.grim.clustering
    cached = ckpt.get("sampler", {}).get("embedder", {}).get("features")
    same = (c.embedder, c.backbone, c.backbone_input) == ("pretrained", design.backbone, design.backbone_input)
    if cached is None or not cfg.sampler.name.startswith("grim-") or not same:
        return None
    return np.ascontiguousarray(_array(cached)[rows])


def reward_latents(ckpt: dict, cfg: config_mod.TrainConfig, images: np.ndarray) -> np.ndarray:
    """Latent means (N, L) of ``images`` (N, H, W, 3) under the checkpoint's reward VAE."""
    vae = ConvVAE(cfg.vae, images.shape[1:])
    vae.load_state_dict(ckpt["vae"]["model"])
    return vae.eval().latent_means(images, torch.device("cpu"))


def _cached(path: pathlib.Path | None, compute: Callable[[], np.ndarray]) -> np.ndarray:
    if path is not None and path.exists():
        return np.load(path)
    x = compute()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, x)
    return x


def load_buffer(
    run: pathlib.Path, design: ClusteringConfig, tv_sample: int, rng: np.random.Generator, cache: pathlib.Path | None
) -> Buffer:
    """The goal candidates of ``run``'s latest checkpoint (read, never written; checkpoints are replaced
    atomically, so one being trained on can be read). ``cache``: a folder where computed features are kept."""
    cfg = check_run(run)
    ckpt = runs.load_checkpoint(run)
    buf = ckpt["buffer"]
    obs = _array(buf["obs"])  # (E, S, H, W, 3)
    rows = candidate_rows(_array(buf["lengths"]), obs.shape[1])  # (N,)
    images = np.ascontiguousarray(obs.reshape(-1, *obs.shape[2:])[rows])  # (N, H, W, 3)
    del obs
    rooms, names = rooms_of_checkpoint(ckpt, cfg.env_id, f"{run}'s checkpoint")
    start = start_room_of(cfg.env_id)
    key = hashlib.sha1(f"{run.resolve()}:{ckpt['epoch']}:{design.backbone}:{design.backbone_input}".encode())
    where = None if cache is None else cache / f"features-{key.hexdigest()[:16]}.npy"
    features = checkpoint_features(ckpt, cfg, rows, design)
    if features is None:  # e.g. the probe: not a GRIM run
        embedder = PretrainedEmbedder(design, 1, images.shape[1:], torch.device("cpu"), cfg.seed)
        features = _cached(where, lambda: embedder.features_of(images))
    vectors = _array(ckpt["truth"]["vectors"])[rows]
    tv_rows, tv_on, looks_out = rendered_truth(vectors, tv_sample, cfg.env_id, start, rng)
    run_labels = ckpt.get("sampler", {}).get("labels")
    run_labels = None if run_labels is None else _array(run_labels)[rows].astype(np.int64)
    return Buffer(
        name=f"{run.parent.name}/{run.name} (epoch {ckpt['epoch']})",
        images=images,
        features=features,
        latents=reward_latents(ckpt, cfg, images),
        novelty=novelty_weights(images, cfg.sampler),
        rooms=rooms[rows],
        vectors=vectors,
        room_names=names,
        start=names.index(start),
        tv_rows=tv_rows,
        tv_on=tv_on,
        looks_out=looks_out,
        run_labels=run_labels if run_labels is not None and np.all(run_labels >= 0) else None,
    )


def mix_rows(inside: np.ndarray, outside: np.ndarray, size: int, share: float, rng: np.random.Generator) -> np.ndarray:
    """Sorted rows (size,): ``round(share * size)`` of ``outside`` (b,) and the rest of ``inside`` (a,), each drawn
    uniformly without replacement; ``ValueError`` when either group is too small."""
    n_out = int(round(share * size))
    n_in = size - n_out
    if not 0 <= share <= 1 or n_in > len(inside) or n_out > len(outside):
        raise ValueError(
            f"a mix of {size} states with {share:g} outside needs {n_in} inside and {n_out} outside; "
            f"there are {len(inside)} and {len(outside)}"
        )
    return np.sort(np.concatenate([rng.choice(inside, n_in, replace=False), rng.choice(outside, n_out, replace=False)]))


def largest_mix(n_inside: int, n_outside: int, share: float, cap: int) -> int:
    """The largest size <= ``cap`` whose mix (:func:`mix_rows`) needs no state twice (both group sizes grow with
    the size, so the sizes that need none are 0 .. that one)."""

    def fits(size: int) -> bool:
        n_out = round(share * size)
        return size - n_out <= n_inside and n_out <= n_outside

    size = int(min(cap, n_inside / (1 - share) if share < 1 else cap, n_outside / share if share > 0 else cap))
    while size > 0 and not fits(size):
        size -= 1
    while size < cap and fits(size + 1):  # rounding may let a few more in
        size += 1
    return size


def mixed_buffer(
    src: Buffer, share: float, size: int, sampler_cfg: SamplerConfig, env_id: str, tv_sample: int, rng
) -> Buffer:
    """A buffer of ``size`` of ``src``'s stored frames with ``share`` of them outside the start room (its novelty
    recomputed over the mix, its TV ground truth rendered anew)."""
    rows = mix_rows(np.flatnonzero(~src.outside), np.flatnonzero(src.outside), size, share, rng)
    images = src.images[rows]
    tv_rows, tv_on, looks_out = rendered_truth(src.vectors[rows], tv_sample, env_id, src.room_names[src.start], rng)
    return dataclasses.replace(
        src,
        name=f"mix {1 - share:.0%}/{share:.0%} of {src.name}",
        origin=(
            f"stored frames of {src.name}, {len(rows) - round(share * size)} drawn uniformly without replacement from "
            f"its {int(np.sum(~src.outside))} start-room candidates and {round(share * size)} from its "
            f"{int(src.outside.sum())} outside"
        ),
        images=images,
        features=src.features[rows],
        latents=src.latents[rows],
        novelty=novelty_weights(images, sampler_cfg),
        rooms=src.rooms[rows],
        vectors=src.vectors[rows],
        tv_rows=tv_rows,
        tv_on=tv_on,
        looks_out=looks_out,
        run_labels=None,
    )


# ------------------------------------------------------------------------------------------------ candidates

#: ``(buffer, design, rng) -> labels (N,)`` int64 in [0, K): one refit of a candidate clustering.
Candidate = Callable[[Buffer, ClusteringConfig, np.random.Generator], np.ndarray]


def pca_embed(
    x: np.ndarray, fit_rows: np.ndarray, dim: int, rng: np.random.Generator, whiten: bool = False
) -> np.ndarray:
    """x (N, F) projected (N, d) by a PCA (d = min(dim, rows, F)) fitted on ``x[fit_rows]``, as the run's embedder."""
    pca = PCA(min(dim, len(fit_rows), x.shape[1]), whiten=whiten, random_state=int(rng.integers(2**31)))
    with blas_threads():
        pca.fit(x[fit_rows])
        return pca.transform(x)


def predict(model, x: np.ndarray) -> np.ndarray:
    """Labels (N,) int64 of ``x`` (N, d) under a fitted model, BLAS on torch's threads."""
    with blas_threads():
        return np.asarray(model.predict(x), np.int64)


def embedded(
    buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, fit: int, weighted: bool, source: str, whiten=False
) -> tuple[np.ndarray, np.ndarray]:
    """``(x (N, d), fit rows (m,))``: ``source`` (`features`, `latents`) through a PCA fitted on one draw of
    ``fit`` rows (0: all), and the rows of a second draw for the cluster model, as the run draws them (uniformly,
    or by CountBased novelty when ``weighted``)."""
    src = getattr(buf, source)
    w = buf.novelty if weighted else None
    x = pca_embed(src, draw(len(src), fit, rng, w), design.pca_dim, rng, whiten)
    return x, draw(len(src), fit, rng, w)


def gmm_fit(
    buf: Buffer,
    design: ClusteringConfig,
    rng: np.random.Generator,
    *,
    k: int = 0,
    fit: int = -1,
    weighted: bool = False,
    source: str = "features",
    whiten: bool = False,
    outlier: float = 0.0,
) -> np.ndarray:
    """The run's refit (:meth:`Grimgep._refit`, :func:`fit_gmm`, its GMM settings) with ``k`` components (0: the
    design's) fitted on ``fit`` states (-1: the design's ``fit_max_states``; 0: all). ``outlier`` > 0: that share
    of the states, those of lowest likelihood under the fitted GMM, make one cluster more."""
    fit = design.fit_max_states if fit < 0 else fit
    x, rows = embedded(buf, design, rng, fit, weighted, source, whiten)
    gmm, _ = fit_gmm(x[rows], dataclasses.replace(design, n_clusters=k or design.n_clusters), rng)
    if not outlier:
        return predict(gmm, x)
    with blas_threads():
        logp = gmm._estimate_weighted_log_prob(x)  # (N, K): what predict and score_samples both compute
    return rare_cluster(np.argmax(logp, 1), -logsumexp(logp, 1), outlier)


def information_criteria(gmm, x: np.ndarray, aic: float) -> dict[str, float]:
    """AIC (as :func:`fit_gmm` computes it) and BIC of a GMM just fitted on ``x`` (n, d)."""
    p = gmm._n_parameters()
    return {"aic": aic, "bic": aic - 2 * p + p * np.log(len(x))}


def ic_fit(
    buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, grid: tuple[int, ...], criterion: str
) -> np.ndarray:
    """The design's fit, with k the lowest ``criterion`` (`aic`, `bic`) over ``grid``, as :func:`fit_gmm` picks k
    by AIC among ``aic_candidates`` (one seed per k, drawn in order)."""
    x, rows = embedded(buf, design, rng, design.fit_max_states, False, "features")
    best, best_score = None, np.inf
    for k in grid:
        gmm, aics = fit_gmm(x[rows], dataclasses.replace(design, n_clusters=k), rng)
        score = information_criteria(gmm, x[rows], aics[gmm.n_components])[criterion]
        if score < best_score:
            best, best_score = gmm, score
    return predict(best, x)


def kmeans_fit(buf: Buffer, design: ClusteringConfig, rng: np.random.Generator) -> np.ndarray:
    """k-means++ (one init, as scikit-learn's default for it) with the design's k, PCA and fit sample."""
    x, rows = embedded(buf, design, rng, design.fit_max_states, False, "features")
    with threadpool_limits(torch.get_num_threads()):
        km = KMeans(design.n_clusters, init="k-means++", n_init=1, random_state=int(rng.integers(2**31)))
        km.fit(x[rows])
    return predict(km, x)


def dp_gmm_fit(buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, upper: int = 50) -> np.ndarray:
    """A Bayesian GMM with a Dirichlet-process prior on its weights, at most ``upper`` components (it empties the
    ones it does not need), the design's covariances, EM iterations, PCA and fit sample."""
    x, rows = embedded(buf, design, rng, design.fit_max_states, False, "features")
    model = BayesianGaussianMixture(
        n_components=upper,
        weight_concentration_prior_type="dirichlet_process",
        covariance_type=design.gmm_covariance,
        max_iter=design.gmm_max_iter,
        reg_covar=1e-4,
        random_state=int(rng.integers(2**31)),
    )
    with blas_threads(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning at max_iter: the fit is scored as it is
        model.fit(x[rows])
    return predict(model, x)


def rare_cluster(labels: np.ndarray, novelty: np.ndarray, top: float) -> np.ndarray:
    """``labels`` (N,) in [0, K) with the ``top`` share of states of highest ``novelty`` (N,) moved to cluster K."""
    out = labels.copy()
    n = max(int(round(top * len(novelty))), 1)
    out[np.argsort(-novelty, kind="stable")[:n]] = labels.max() + 1
    return out


def rare_fit(buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, top: float = 0.01) -> np.ndarray:
    """The design's fit, and one extra cluster of the ``top`` share of states rarest by CountBased novelty."""
    return rare_cluster(gmm_fit(buf, design, rng), buf.novelty, top)


def weighted_rare_fit(
    buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, top: float = 0.01
) -> np.ndarray:
    """The novelty-weighted fit and the extra cluster of the rarest states together."""
    return rare_cluster(gmm_fit(buf, design, rng, weighted=True), buf.novelty, top)


def farthest_points(x: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """Rows (m,) of ``x`` (n, d), sorted: greedy farthest-point (k-center) selection from a random first row."""
    x = np.asarray(x, np.float64)
    chosen = np.empty(min(m, len(x)), np.int64)
    chosen[0] = rng.integers(len(x))
    dist = np.sum((x - x[chosen[0]]) ** 2, 1)  # (n,) squared distance to the nearest chosen row
    for i in range(1, len(chosen)):
        chosen[i] = np.argmax(dist)
        np.minimum(dist, np.sum((x - x[chosen[i]]) ** 2, 1), out=dist)
    return np.sort(chosen)


def coverage_fit(buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, pool: int = 10_000) -> np.ndarray:
    """The design's PCA and GMM, the GMM fitted on 2,000 states that cover the embedding (farthest points among
    ``pool`` uniform ones) instead of 2,000 uniform ones: rare regions weigh by their extent, not their mass."""
    x, _ = embedded(buf, design, rng, design.fit_max_states, False, "features")
    pool_rows = draw(len(x), pool, rng)
    rows = pool_rows[farthest_points(x[pool_rows], design.fit_max_states, rng)]
    gmm, _ = fit_gmm(x[rows], design, rng)
    return predict(gmm, x)


def oracle_init_fit(buf: Buffer, design: ClusteringConfig, rng: np.random.Generator, *, fit: int = -1) -> np.ndarray:
    """A diagnostic, not a candidate (it reads the ground truth): the design's fit with one of its k components
    started on the out-of-room states (their mean and covariance, from every one of them), the others on k-means
    of the fit sample's start-room states; then EM as the design's. If EM keeps that component, a GMM of this k
    and sample can hold such a cluster and the runs' fit only fails to find it; if EM dissolves it, it cannot.
    ``fit``: states the PCA and the GMM are fitted on (-1: the design's; 0: all)."""
    x, rows = embedded(buf, design, rng, design.fit_max_states if fit < 0 else fit, False, "features")
    k, d, out = design.n_clusters, x.shape[1], buf.outside
    inside_rows = rows[~out[rows]]
    with threadpool_limits(torch.get_num_threads()):
        km = KMeans(k - 1, n_init=1, random_state=int(rng.integers(2**31))).fit(x[inside_rows])
    groups = [x[inside_rows][km.labels_ == c] for c in range(k - 1)] + [x[out]]  # k groups (n_c, d)
    cov = np.stack([np.cov(g.T) if len(g) > 1 else np.zeros((d, d)) for g in groups]) + 1e-4 * np.eye(d)  # (k, d, d)
    chol = np.linalg.cholesky(cov)
    prec_chol = np.linalg.inv(chol)  # (k, d, d) L^-1
    weights = np.array([len(g) for g in groups[:-1]] + [max(int(out[rows].sum()), 1)], np.float64)
    gmm = GaussianMixture(
        k,
        covariance_type="full",
        max_iter=design.gmm_max_iter,
        reg_covar=1e-4,
        random_state=int(rng.integers(2**31)),
        weights_init=weights / weights.sum(),
        means_init=np.stack([g.mean(0) for g in groups]),
        precisions_init=np.transpose(prec_chol, (0, 2, 1)) @ prec_chol,
    )
    with blas_threads():
        gmm.fit(x[rows])
    return predict(gmm, x)


IC_GRID = (10, 25, 50, 75, 100)

#: name -> (what it is, the refit). ``paper`` first: the others' cost is given relative to it.
CANDIDATES: dict[str, tuple[str, Candidate]] = {
    "paper": ("the runs' fit: PCA 25 and GMM k = 25 each on 2,000 uniform states", gmm_fit),
    "all": ("PCA and GMM (k = 25) fitted on every state", functools.partial(gmm_fit, fit=0)),
    "k50": ("GMM k = 50, on 2,000", functools.partial(gmm_fit, k=50)),
    "k100": ("GMM k = 100, on 2,000", functools.partial(gmm_fit, k=100)),
    "aic": (f"k by AIC over {IC_GRID}, on 2,000", functools.partial(ic_fit, grid=IC_GRID, criterion="aic")),
    "bic": (f"k by BIC over {IC_GRID}, on 2,000", functools.partial(ic_fit, grid=IC_GRID, criterion="bic")),
    "novelty": ("PCA and GMM on 2,000 drawn by CountBased novelty", functools.partial(gmm_fit, weighted=True)),
    "kmeans": ("k-means++ k = 25 (PCA 25, 2,000)", kmeans_fit),
    "dpgmm": ("Bayesian GMM, Dirichlet-process prior, <= 50 components (PCA 25, 2,000)", dp_gmm_fit),
    "vae": (
        "reward-VAE latent means instead of backbone features (k = 25, 2,000)",
        functools.partial(gmm_fit, source="latents"),
    ),
    "whiten": (
        "backbone features, PCA 25 whitened (unit variance per component)",
        functools.partial(gmm_fit, whiten=True),
    ),
    "rare": ("the runs' fit + a 26th cluster: the 1% rarest states by CountBased novelty", rare_fit),
    "novelty+rare": ("the novelty-weighted fit + the 1% rarest cluster", weighted_rare_fit),
    "novelty-k50": (
        "novelty-weighted fit sample and k = 50 (both levers)",
        functools.partial(gmm_fit, weighted=True, k=50),
    ),
    "coverage": ("GMM fitted on 2,000 farthest points among 10,000 uniform (k-center coverage)", coverage_fit),
    "outlier": (
        "the runs' fit + a 26th cluster: the 1% of states of lowest likelihood under that fit",
        functools.partial(gmm_fit, outlier=0.01),
    ),
    "oracle-init": (
        "diagnostic (reads the ground truth): the runs' fit with one component started on the out-of-room states",
        oracle_init_fit,
    ),
    "oracle-init-all": (
        "diagnostic: the same, PCA and GMM fitted on every state",
        functools.partial(oracle_init_fit, fit=0),
    ),
}


# ------------------------------------------------------------------------------------------------ scores


def mostly_outside(labels: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """(K,) bool, K = labels.max() + 1: the non-empty clusters more than half of whose states (N,) lie outside."""
    k = int(labels.max()) + 1 if len(labels) else 0
    size = np.bincount(labels, minlength=k)
    out = np.bincount(labels, weights=outside.astype(np.float64), minlength=k)
    return (size > 0) & (2 * out > size)


def held_share(labels: np.ndarray, outside: np.ndarray) -> float:
    """Share of the out-of-room states (``outside`` (N,)) in clusters mostly outside (nan: none outside)."""
    if not outside.any():
        return float("nan")
    return float(np.mean(mostly_outside(labels, outside)[labels[outside]]))


def kept(labels_a: np.ndarray, labels_b: np.ndarray, outside: np.ndarray) -> tuple[int, int]:
    """``(kept, of)``: of refit a's ``of`` clusters mostly outside, those some cluster of refit b, mostly outside
    too, holds at least half of (labels (N,) each)."""
    out_a = np.flatnonzero(mostly_outside(labels_a, outside))
    out_b = mostly_outside(labels_b, outside)  # (Kb,)
    n = 0
    for c in out_a:
        members = labels_a == c
        overlap = np.bincount(labels_b[members], minlength=len(out_b))  # (Kb,) its states in each cluster of b
        n += bool(np.any(out_b & (2 * overlap >= members.sum())))
    return n, len(out_a)


@dataclasses.dataclass(frozen=True)
class Score:
    """One refit of one candidate on one buffer."""

    clusters: int  # non-empty clusters
    held: float  # held_share
    out_sizes: list[int]  # sizes of the clusters mostly outside
    tv_isolation: float
    tv_clusters: int
    cpu: float  # CPU seconds of the refit
    wall: float  # its wall seconds


def score(labels: np.ndarray, buf: Buffer, cpu: float, wall: float) -> Score:
    """The :class:`Score` of a refit's ``labels`` (N,) on ``buf``."""
    k = int(labels.max()) + 1
    size = np.bincount(labels, minlength=k)
    q = cluster_quality(labels[buf.tv_rows], buf.tv_on, buf.rooms[buf.tv_rows], k, len(buf.room_names))
    return Score(
        clusters=int(np.sum(size > 0)),
        held=held_share(labels, buf.outside),
        out_sizes=sorted((int(size[c]) for c in np.flatnonzero(mostly_outside(labels, buf.outside))), reverse=True),
        tv_isolation=q["tv_isolation"],
        tv_clusters=q["tv_clusters"],
        cpu=cpu,
        wall=wall,
    )


@dataclasses.dataclass(frozen=True)
class Row:
    """A candidate's two refits on a buffer."""

    candidate: str
    refits: tuple[Score, Score]
    kept: tuple[int, int]  # (kept, of): refit 1's clusters outside that refit 2 keeps

    @property
    def cpu(self) -> float:
        return float(np.mean([s.cpu for s in self.refits]))


def study(buf: Buffer, name: str, fn: Candidate, design: ClusteringConfig, rng: np.random.Generator) -> Row:
    """Two refits of candidate ``fn`` on ``buf`` (fresh draws from ``rng`` each), scored."""
    labels, scores = [], []
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        lab = fn(buf, design, rng)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        labels.append(lab)
        scores.append(score(lab, buf, cpu, wall))
    return Row(name, (scores[0], scores[1]), kept(labels[0], labels[1], buf.outside))


def neighbour_outside_share(x: np.ndarray, outside: np.ndarray, rng: np.random.Generator, m=2000, k=10) -> float:
    """Of the k nearest neighbours (in ``x`` (N, d), self left out) of up to m out-of-room states (``outside``
    (N,)), the share outside too: how far the embedding puts the rooms apart (base rate: ``outside.mean()``)."""
    q = np.flatnonzero(outside)
    if not len(q):
        return float("nan")
    q = q[draw(len(q), m, rng)]
    with threadpool_limits(torch.get_num_threads()):
        _, nb = NearestNeighbors(n_neighbors=k + 1, algorithm="brute").fit(x).kneighbors(x[q])
    return float(outside[nb[:, 1:]].mean())


# ------------------------------------------------------------------------------------------------ report


def _pair(a: float, b: float, fmt: str = ".3f") -> str:
    return " / ".join("-" if np.isnan(v) else format(v, fmt) for v in (a, b))


def _sizes(sizes: list[int], most: int = 8) -> str:
    if not sizes:
        return "-"
    return ", ".join(map(str, sizes[:most])) + (f", ... ({len(sizes)})" if len(sizes) > most else "")


def buffer_header(buf: Buffer, separation: dict[str, float]) -> str:
    """The buffer's size, its states by room, its TV sample, the embeddings' separation of the rooms and where
    CountBased's novelty lies."""
    by_room = ", ".join(f"{r} {int(np.sum(buf.rooms == i))}" for i, r in enumerate(buf.room_names))
    sep = ", ".join(f"{k} {v:.3f}" for k, v in separation.items())
    rarest = rare_cluster(np.zeros(len(buf.rooms), np.int64), buf.novelty, 0.01) == 1  # (N,) the 1% rarest
    rare_tv = buf.tv_on[rarest[buf.tv_rows]]  # (r,) of the rendered states among them
    rare_tv = f"{rare_tv.mean():.3f}" if len(rare_tv) else "-"
    inside = ~buf.outside[buf.tv_rows]  # (m,) the rendered states in the start room
    look = float(buf.looks_out[inside].mean()) if inside.any() else float("nan")
    look_out = buf.looks_out[~inside].mean() if (~inside).any() else float("nan")
    own = ""
    if buf.run_labels is not None:  # the clustering the run itself last fitted, scored as the refits are
        o = score(buf.run_labels, buf, float("nan"), float("nan"))
        own = (
            f" The run's own last clustering ({o.clusters} clusters): out-of-room states held {o.held:.3f}, "
            f"clusters outside {len(o.out_sizes)} ({_sizes(o.out_sizes)}), tv_isolation {o.tv_isolation:.3f}."
        )
    return (
        f"### {buf.name}\n\n{len(buf.rooms)} {buf.origin}: {by_room} (outside `{buf.room_names[buf.start]}`: "
        f"{int(buf.outside.sum())}, {buf.outside.mean():.4f}). TV ground truth rendered on {len(buf.tv_rows)} of "
        f"them ({int(buf.tv_on.sum())} show the active TV). Of the 10 nearest neighbours of out-of-room states, "
        f"the share outside: {sep} (base rate {buf.outside.mean():.4f}). CountBased novelty: the out-of-room "
        f"states hold {buf.novelty[buf.outside].sum():.3f} of its mass; of the 1% rarest states, "
        f"{buf.outside[rarest].mean():.3f} lie outside and {rare_tv} of the rendered ones show the TV. Of the "
        f"rendered start-room states, {look:.3f} show an object of another room (about "
        f"{look * np.sum(~buf.outside):.0f} states of the buffer, against its {int(buf.outside.sum())} outside; of the "
        f"rendered outside states, {look_out:.3f} do).{own}\n"
    )


def table(rows: list[Row]) -> str:
    """A Markdown table, a row per candidate; refits' values as ``refit 1 / refit 2``; cost relative to `paper`."""
    paper = next((r.cpu for r in rows if r.candidate == "paper"), float("nan"))
    lines = [
        "| candidate | clusters | out-of-room states held | clusters outside | their sizes (refit 1) "
        "| kept by refit 2 | tv_isolation | TV clusters | CPU s a refit | x paper | wall s |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        a, b = r.refits
        k, of = r.kept
        lines.append(
            f"| {r.candidate} | {a.clusters} / {b.clusters} | {_pair(a.held, b.held)} "
            f"| {len(a.out_sizes)} / {len(b.out_sizes)} | {_sizes(a.out_sizes)} "
            f"| {f'{k} of {of} ({k / of:.2f})' if of else '-'} | {_pair(a.tv_isolation, b.tv_isolation)} "
            f"| {a.tv_clusters} / {b.tv_clusters} | {r.cpu:.1f} | {r.cpu / paper:.2f} "
            f"| {np.mean([s.wall for s in r.refits]):.1f} |"
        )
    return "\n".join(lines) + "\n"


def study_buffer(buf: Buffer, names: list[str], design: ClusteringConfig, seed: int, index: int, log=print) -> str:
    """The header and table of every candidate in ``names`` on ``buf``; each candidate has a generator of its own
    (``[seed, index, its position in CANDIDATES]``), so a result does not depend on which others ran."""
    rng = np.random.default_rng([seed, index, 10_000])
    x = pca_embed(buf.features, draw(len(buf.features), design.fit_max_states, rng), design.pca_dim, rng)  # (N, d)
    separation = {
        "PCA-25 features": neighbour_outside_share(x, buf.outside, rng),
        "reward-VAE latents": neighbour_outside_share(buf.latents, buf.outside, rng),
    }
    rows = []
    for name in names:
        t0 = time.perf_counter()
        rng = np.random.default_rng([seed, index, list(CANDIDATES).index(name)])
        rows.append(study(buf, name, CANDIDATES[name][1], design, rng))
        log(f"  {buf.name}: {name} done in {time.perf_counter() - t0:.0f} s")
    return buffer_header(buf, separation) + "\n" + table(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", type=pathlib.Path, nargs="*", help="Explore3D run folders with a checkpoint.pt")
    ap.add_argument("--mix-from", type=pathlib.Path, help="a run whose stored frames build the controlled mixes")
    ap.add_argument("--shares", type=float, nargs="+", default=[0.01, 0.05], help="shares outside of the mixes")
    ap.add_argument("--mix-size", type=int, default=0, help="states of each mix; 0: the largest without repeats")
    ap.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES), metavar="NAME")
    ap.add_argument("--list", action="store_true", help="print the candidates and exit")
    ap.add_argument("--tv-sample", type=int, default=3000, help="states rendered for the TV's ground truth")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=pathlib.Path, help="a folder keeping computed backbone features between calls")
    ap.add_argument("--out", type=pathlib.Path, help="also write the report to this Markdown file")
    ap.add_argument("--overwrite", action="store_true", help="let --out replace an existing file")
    a = ap.parse_args(argv)
    if a.list:
        print("\n".join(f"{k}: {v[0]}" for k, v in CANDIDATES.items()))
        return
    if not a.runs and a.mix_from is None:
        ap.error("give run folders, --mix-from, or both")
    if a.out is not None and a.out.exists() and not a.overwrite:
        raise SystemExit(f"{a.out} exists; pass --overwrite to replace it")
    names = ["paper"] + [n for n in a.candidates if n != "paper"]  # paper first: the others' cost is relative to it
    torch.set_num_threads(1)
    threadpool_limits(1)  # BLAS and OpenMP: one thread, the refits' cost as a run's on one core
    t_start = time.perf_counter()
    paths = list(dict.fromkeys([*a.runs, *([a.mix_from] if a.mix_from else [])]))
    cfgs = {p: check_run(p) for p in paths}  # every folder checked before the long work
    design = design_of(list(cfgs.values()))
    log = functools.partial(print, file=sys.stderr, flush=True)
    parts = [
        f"# Cluster study\n\nDesign (the runs' clustering): k = {design.n_clusters}, PCA {design.pca_dim}, fit on "
        f"{design.fit_max_states}, {design.gmm_covariance} covariances, {design.gmm_max_iter} EM iterations, "
        f"{design.backbone} at {design.backbone_input} px. Seed {a.seed}; one thread.\n\n"
        "Each candidate is refitted twice with different draws; `a / b` is refit 1 / refit 2. *Held*: the share of "
        "the out-of-room states in clusters more than half outside. *Kept*: refit 1's clusters outside that some "
        "cluster of refit 2, mostly outside too, holds at least half of. *tv_isolation*: the share of the rendered "
        "TV-on states in clusters at least 80% TV-on. *CPU s*: mean CPU seconds of a refit on one thread (the "
        "cores are shared, so wall seconds overstate it); *x paper*: relative to `paper` on the same buffer.\n\n"
        + "\n".join(f"* `{n}`: {CANDIDATES[n][0]}" for n in names)
        + "\n"
    ]
    index = 0
    sizes = []
    for p in paths:
        log(f"loading {p}")
        buf = load_buffer(p, design, a.tv_sample, np.random.default_rng([a.seed, index, 20_000]), a.cache)
        sizes.append(len(buf.rooms))
        if p in a.runs:
            parts.append(study_buffer(buf, names, design, a.seed, index, log))
            index += 1
        if p == a.mix_from:
            inside, outside = int(np.sum(~buf.outside)), int(np.sum(buf.outside))
            for share in a.shares:
                size = a.mix_size or largest_mix(inside, outside, share, max(sizes))
                mix_rng = np.random.default_rng([a.seed, index, 30_000])
                mix = mixed_buffer(buf, share, size, cfgs[p].sampler, cfgs[p].env_id, a.tv_sample, mix_rng)
                parts.append(study_buffer(mix, names, design, a.seed, index, log))
                index += 1
                del mix
        del buf
    parts.append(f"Wall time of the whole study: {time.perf_counter() - t_start:.0f} s.\n")
    report = "\n".join(parts)
    print(report)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(report)


if __name__ == "__main__":
    main()
