"""GRIMGEP: learning-progress-guided masking of any underlying goal sampler.

Each epoch (paper, Algorithm 2 in blue, appendix B):
1. the clustering component trains its embedder and refits a GMM on the stored states, and
   labels every stored state;
2. the ALP estimation component recomputes the performance ``-||z(last) - z(goal)||`` of every
   attempted (goal, last state) pair (of the last ``history_epochs`` epochs, when that is set) with
   the underlying explorer's *current* reward VAE,
   assigns the goals to clusters, averages per cluster and epoch, keeps the last ``window``
   epochs, and takes ``ALP = |mean(first half) - mean(second half)|``;
3. for every goal to sample, the bandit draws a cluster (``0.8 ALP^T / sum ALP^T + 0.2 / C``,
   or uniformly for GRIM-UNI) and the goal is drawn from the underlying sampler's distribution
   masked to that cluster (:func:`grimgep.grim.bandit.sample_in_clusters`, batched).

The same sampling replaces ``p_imgep`` everywhere: exploration goals, HER replacement goals
and the reward VAE's training batches.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch
from sklearn.mixture import GaussianMixture

from grimgep import checks
from grimgep.grim import alp as alp_math
from grimgep.grim import bandit
from grimgep.grim.clustering import (
    EMBEDDERS,
    Embedder,
    blas_threads,
    check_embedder,
    estimator_arrays,
    estimator_from_arrays,
    fit_gmm,
)
from grimgep.grim.config import AlpEstimator, ClusterSampling, FitSample, GrimConfig, HistoryReading
from grimgep.grim.records import ClusterRecord, ClusterState
from grimgep.imgep.samplers import EpochReport, GoalSampler, categorical_sample, check_sampler
from grimgep.imgep.vae import LATENT_CHUNK
from grimgep.perf import Laps

#: Permutations in the shuffled-epochs noise estimate written to ``clusters.jsonl``.
SHUFFLES = 64


class PerformanceHistory:
    """Every attempted goal: its image, the episode's last state, the epoch (growing arrays; the
    oldest pairs are dropped by :meth:`forget_before` when ``GrimConfig.history_epochs`` is set)."""

    def __init__(self, image_shape):
        self.goals = np.zeros((0, *image_shape), np.uint8)  # (P, H, W, 3)
        self.lasts = np.zeros((0, *image_shape), np.uint8)  # (P, H, W, 3)
        self.epochs = np.zeros(0, np.int64)  # (P,)
        self.goal_cache: np.ndarray | None = None  # (P, F) embedder features, if it caches
        self.n = 0

    def add(self, goals: np.ndarray, lasts: np.ndarray, epoch: int, cache: np.ndarray | None) -> None:
        k = len(goals)
        if self.n + k > len(self.goals):  # amortised growth
            cap = max(2 * len(self.goals), self.n + k, 64)
            self.goals = _grow(self.goals, cap)
            self.lasts = _grow(self.lasts, cap)
            self.epochs = _grow(self.epochs, cap)
            if cache is not None:
                self.goal_cache = _grow(
                    np.zeros((0, cache.shape[1]), np.float32) if self.goal_cache is None else self.goal_cache, cap
                )
        sl = slice(self.n, self.n + k)
        self.goals[sl], self.lasts[sl], self.epochs[sl] = goals, lasts, epoch
        if cache is not None:
            self.goal_cache[sl] = cache
        self.n += k

    def forget_before(self, epoch: int) -> int:
        """Drop the pairs attempted before ``epoch`` (a prefix: pairs are added in epoch order), in place
        (the arrays keep their capacity). Returns how many were dropped. Pairs of epochs 3, 3, 4, 5 and
        ``epoch=4``: the first two go, and the pairs of 4 and 5 move to rows 0 and 1."""
        s = int(np.searchsorted(self.epochs[: self.n], epoch, side="left"))  # first pair of epoch >= epoch
        if s == 0:
            return 0
        m = self.n - s  # pairs kept
        for a in (self.goals, self.lasts, self.epochs) + (() if self.goal_cache is None else (self.goal_cache,)):
            a[:m] = a[s : self.n]  # numpy copies overlapping slices as if through a buffer
        self.n = m
        return s

    def state_dict(self) -> dict:
        n = self.n
        return {
            "goals": self.goals[:n],
            "lasts": self.lasts[:n],
            "epochs": self.epochs[:n],
            "goal_cache": None if self.goal_cache is None else self.goal_cache[:n],
        }

    def load_state_dict(self, d: dict) -> None:
        self.goals, self.lasts, self.epochs = d["goals"].copy(), d["lasts"].copy(), d["epochs"].copy()
        self.goal_cache = None if d["goal_cache"] is None else d["goal_cache"].copy()
        self.n = len(self.epochs)


class ChunkedLatents:
    """The reward VAE's latents of a growing image array (the history's goals or last states), by
    whole chunks of :data:`~grimgep.imgep.vae.LATENT_CHUNK`, kept while the VAE stays the same.

    ``encode`` itself works in chunks of that size, so a whole chunk's latents are the same bits
    whether it is encoded alone or inside the full array, and the last, partial chunk is encoded
    at its own size each time, as the full array's call would: the result equals
    ``encode(images[:n])`` exactly. The VAE counts as the same while ``encode`` of a fixed probe
    image gives the same bits (any change of its weights changes them)."""

    def __init__(self):
        self.chunks: list[np.ndarray] = []  # (LATENT_CHUNK, latent) each, for images[k * C : (k + 1) * C]
        self.probe: np.ndarray | None = None  # encode(the first image alone) when the chunks were computed

    def __call__(self, encode: Callable[[np.ndarray], np.ndarray], images: np.ndarray, n: int) -> np.ndarray:
        """Latents (n, latent) of ``images[:n]``."""
        if n == 0:
            return encode(images[:0])
        probe = encode(images[:1])
        if self.probe is None or not np.array_equal(probe, self.probe):
            self.chunks, self.probe = [], probe
        C = LATENT_CHUNK
        while len(self.chunks) < n // C:
            k = len(self.chunks)
            self.chunks.append(encode(images[k * C : (k + 1) * C]))
        tail = encode(images[(n // C) * C : n]) if n % C else None
        parts = self.chunks[: n // C] + ([] if tail is None else [tail])
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def clear(self) -> None:
        self.chunks, self.probe = [], None


def add_draws(counts: np.ndarray, clusters: np.ndarray, k: int) -> np.ndarray:
    """``counts`` (>= k,) of drawn clusters, plus the draws ``clusters`` (n,) in [0, k): one
    bincount per call, where appending every draw grew an array by each of the epoch's many
    sampling calls (HER and VAE batches included)."""
    if len(counts) < k:
        counts = np.pad(counts, (0, k - len(counts)))
    return counts + np.bincount(clusters, minlength=len(counts))


def draws_per_cluster(counts: np.ndarray, k: int) -> np.ndarray:
    """The logged ``sampled_all``: ``counts`` over at least ``k`` clusters (the refit's), and over
    every cluster drawn before it when the refit has fewer (as ``np.bincount(draws, minlength=k)``)."""
    nz = np.flatnonzero(counts)
    n = max(k, int(nz[-1]) + 1 if len(nz) else 0)
    out = np.zeros(n, np.int64)
    out[: min(n, len(counts))] = counts[:n]
    return out


def _grow(a: np.ndarray, cap: int) -> np.ndarray:
    out = np.zeros((cap, *a.shape[1:]), a.dtype)
    out[: len(a)] = a
    return out


class Grimgep:
    """GRIMGEP around any goal sampler: itself a :class:`~grimgep.imgep.samplers.GoalSampler`.

    ``inner`` is any :class:`~grimgep.imgep.samplers.GoalSampler`; its ``goal_probs()`` is
    ``p_imgep``. Once the clustering is fitted and the exploration phase has begun, every goal
    (all three uses) is a cluster from the ALP bandit, then a state from ``p_imgep`` masked to
    it; before that, ``inner`` samples alone. Every call the loop makes is forwarded to ``inner``
    (``begin_epoch``, ``add_states``, ``refresh``, ``end_epoch`` with the epoch's outcome, whose
    goals are the ones GRIMGEP drew), and the reports are merged. The epoch's update
    (clustering, ALP, bandit) is :meth:`end_epoch`. Wrapping a sampler::

        inner = samplers.make_sampler("countbased", SamplerConfig(), space)
        sampler = Grimgep(inner, GrimConfig(), space, image_shape=(48, 48, 3))
        idx = sampler.sample(16, np.random.default_rng(0))
    """

    def __init__(
        self,
        inner: GoalSampler,
        cfg: GrimConfig,
        space,
        image_shape=(48, 48, 3),
        mode: ClusterSampling = ClusterSampling.lp,
        device: torch.device | str = "cpu",
        seed: int = 0,
        embedder: Embedder | None = None,
    ):
        """``space``: the buffer's :class:`~grimgep.imgep.samplers.GoalSpace` (capacity, goal
        candidates, exploration start); states outside the candidates (reset frames) belong to
        no cluster and are never sampled. ``mode``: the bandit's :class:`ClusterSampling`.
        ``embedder``: an :class:`~grimgep.grim.clustering.Embedder` object of your own (default:
        the one ``cfg.clustering.embedder`` names)."""
        cfg.validate()
        check_sampler(inner, "the sampler GRIMGEP wraps")
        if not isinstance(mode, ClusterSampling):
            raise TypeError(f"mode must be a ClusterSampling (lp or uni), got {mode!r}")
        capacity = space.capacity
        self.inner, self.cfg, self.mode, self.space = inner, cfg, mode, space
        self.seed = seed
        if embedder is None:
            embedder = EMBEDDERS[cfg.clustering.embedder](
                cfg.clustering, capacity, image_shape, torch.device(device), seed + 2
            )
        check_embedder(embedder, "GRIMGEP's embedder")
        self.embedder = embedder
        self.history = PerformanceHistory(image_shape)
        # the history's latents under the current reward VAE: unchanged pairs are not re-encoded each epoch
        self.goal_latents, self.last_latents = ChunkedLatents(), ChunkedLatents()
        self.candidates = np.asarray(space.candidates, bool)
        if self.candidates.shape != (capacity,):
            raise ValueError(f"candidates must be a bool mask of shape ({capacity},), got {self.candidates.shape}")
        self.labels = np.full(capacity, -1, np.int64)  # (capacity,) cluster of every stored state, -1 = none
        self.n_stored = 0  # stored states are the flat indices 0 .. n_stored - 1
        self.sizes = np.zeros(0, np.int64)  # (K,) stored states per cluster
        self.fitted = False
        self.exploring = False  # epoch > space.start_exploration
        self.probs: np.ndarray | None = None  # (K,) bandit probabilities
        self.alp: np.ndarray | None = None  # (K,)
        self.history_lengths = np.zeros(0, np.int64)  # (K,) epochs in each cluster's history, at the last update
        self.gmm = None
        self.sampled = np.zeros(0, np.int64)  # (K,) draws of each cluster since the last update (all uses)
        self._cdf: tuple | None = None  # (p_imgep object, labels version, ClusterCDF) cache
        self._version = 0  # bumped whenever labels change
        self._goals: tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None = None  # this epoch's
        # exploration goals: (flat indices, their clusters or None, their embedder cache or None)
        self.time_add_states = 0.0  # seconds in add_states since the last update (embedding new states)
        self.gmm_warm: dict[int, dict] = {}  # each k's last GMM fit, the next fit's warm start (gmm_warm_start)
        self.leaning: tuple[int, float] | None = None  # (cluster, share) of the draws until the next update

    @property
    def active(self) -> bool:
        """Goals come from the bandit and the masked ``p_imgep`` (fitted, exploration begun)."""
        return self.fitted and self.exploring

    # -- GoalSampler ---------------------------------------------------------------------
    def begin_epoch(self, epoch: int) -> None:
        self.inner.begin_epoch(epoch)
        self.exploring = epoch > self.space.start_exploration

    def refresh(self, ctx) -> None:
        self.inner.refresh(ctx)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.active:
            return self.sample_masked(self.inner.goal_probs(), n, rng)[0]
        return self.inner.sample(n, rng)

    def sample_goals(self, n: int, rng: np.random.Generator) -> np.ndarray:
        clusters = None
        if self.active and self.cfg.fair_start_goals:
            owed = bandit.fair_start_clusters(
                self.history_lengths, self.sizes > 0, min(self.cfg.fair_start_goals, n), rng
            )
            drawn = categorical_sample(self.draw_probs(), n - len(owed), rng)
            clusters = np.concatenate([owed, drawn])
            idx = self.states_in(self.inner.goal_probs(), clusters, rng)
        elif self.active:
            idx, clusters = self.sample_masked(self.inner.goal_probs(), n, rng)
        else:
            idx = self.inner.sample_goals(n, rng)  # the inner sampler may remember its goals
        # kept with the goals: the buffer may overwrite their slots before end_epoch
        self._goals = (idx, clusters, self.embedder.goal_cache(idx))
        return idx

    def end_epoch(self, outcome) -> EpochReport:
        """Record the epoch's (goal, last state) pairs, then :meth:`update`. Reports the
        ``grim_*`` columns and the epoch's ``clusters.jsonl`` line, a typed
        :class:`~grimgep.grim.records.ClusterRecord`."""
        if self._goals is None or not np.array_equal(self._goals[0], outcome.goal_idx):
            raise ValueError("end_epoch: outcome.goal_idx must be the goals sample_goals drew this epoch")
        _, clusters, cache = self._goals
        self._goals = None
        t0 = time.perf_counter()
        self.history.add(outcome.goal_images, outcome.last_images, outcome.epoch, cache)
        if self.cfg.history_epochs:  # keep epochs epoch - history_epochs + 1 .. epoch
            if self.history.forget_before(outcome.epoch - self.cfg.history_epochs + 1):
                self.goal_latents.clear()  # the pairs moved: every chunk holds other images now
                self.last_latents.clear()
        record = self.update(outcome.images, outcome.reward_encode, outcome.rng, outcome.epoch)
        record = dataclasses.replace(record, exploration_clusters=[] if clusters is None else clusters.tolist())
        metrics = {
            "grim_n_clusters": record.n_clusters,
            "grim_alp_max": max(record.alp),
            "grim_active": int(clusters is not None),
        }
        seconds = time.perf_counter() - t0
        inner = self.inner.end_epoch(outcome)  # the wrapped sampler learns from the same outcome
        if inner.record is not None:
            record = dataclasses.replace(record, inner=inner.record)
        # add_states (embedding the epoch's new states) is timed by the loop around the rollout, not here
        return EpochReport({**inner.metrics, **metrics}, record, seconds + inner.seconds)

    def goal_probs(self) -> np.ndarray:
        """The distribution (n_stored,) :meth:`sample` draws from: once active, the bandit's
        probability of each state's cluster times ``p_imgep`` normalised within that cluster
        (``p(i) = P(c_i) p_imgep(i) / sum_{j in c_i} p_imgep(j)``; uniform within a cluster where
        ``p_imgep`` has no mass, as :func:`~grimgep.grim.bandit.sample_from_cluster_cdf` draws);
        before, ``inner``'s."""
        if not self.active:
            return self.inner.goal_probs()
        p = np.asarray(self.inner.goal_probs(), np.float64)  # (N,)
        K = len(self.sizes)
        labels = self.labels[: len(p)]
        inside = labels >= 0
        c = np.where(inside, labels, 0)
        mass = np.bincount(labels[inside], weights=p[inside], minlength=K)  # (K,) p_imgep's mass per cluster
        count = np.bincount(labels[inside], minlength=K)  # (K,) states per cluster
        share = np.where(mass[c] > 0, p / np.where(mass[c] > 0, mass[c], 1.0), 1.0 / np.maximum(count[c], 1))
        return np.where(inside, self.draw_probs()[c] * share, 0.0)

    def lean(self, cluster: int, share: float) -> None:
        """A diagnostic, not the paper's method: until the next update, ``share`` of every cluster draw
        (exploration, HER and VAE goals alike) goes to ``cluster`` of the current clustering, the bandit
        drawing the rest (``(1 - share) P + share 1_cluster``). The caller chooses the cluster (the
        training loop's ``--oracle-lean``, from ground truth GRIMGEP never sees); an update clears it."""
        if not 0.0 <= share < 1.0:
            raise ValueError(f"share must be in [0, 1), got {share}")
        if not 0 <= cluster < len(self.sizes):
            raise ValueError(f"cluster must be in [0, {len(self.sizes)}), got {cluster}")
        self.leaning = (int(cluster), float(share))

    def draw_probs(self) -> np.ndarray:
        """(K,) the probability of drawing each cluster: the bandit's, with the :meth:`lean` if one is set
        and its cluster still holds states."""
        if self.leaning is None or self.sizes[self.leaning[0]] == 0:
            return self.probs
        k, share = self.leaning
        p = (1.0 - share) * self.probs
        p[k] += share
        return p

    def cluster_labels(self, flat_idx: np.ndarray) -> tuple[np.ndarray, int]:
        """The cluster of each stored state at ``flat_idx`` (-1: none), and the number of clusters."""
        idx = checks.indices("flat_idx", flat_idx, max(self.n_stored, 0))
        return self.labels[idx], len(self.sizes)

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        """New stored states: cache their embedding inputs and label them with the current GMM."""
        self.inner.add_states(flat_idx, images)
        t0 = time.perf_counter()
        self._add_states(flat_idx, images)
        self.time_add_states += time.perf_counter() - t0

    def _add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        flat_idx, images = checks.new_states(flat_idx, images, len(self.labels))
        self.embedder.add_states(flat_idx, images)
        self.n_stored = max(self.n_stored, int(np.max(flat_idx)) + 1) if len(flat_idx) else self.n_stored
        if not self.fitted:
            return
        old = self.labels[flat_idx]
        np.subtract.at(self.sizes, old[old >= 0], 1)
        new = np.where(self.candidates[flat_idx], self.gmm.predict(self.embedder.embed_new(flat_idx, images)), -1)
        self.labels[flat_idx] = new
        self._version += 1
        np.add.at(self.sizes, new[new >= 0], 1)
        if np.any((self.sizes == 0) & (self.probs > 0)):  # a cluster emptied by the ring buffer
            self.probs = bandit.cluster_probabilities(
                self.alp, self.sizes > 0, self.cfg.temperature, self.cfg.uniform_share, self.mode
            )

    def update(
        self,
        images: np.ndarray,  # (N, H, W, 3) stored states
        reward_encode: Callable[[np.ndarray], np.ndarray],
        rng: np.random.Generator,
        epoch: int = 0,
    ) -> ClusterRecord:
        """Refit the clustering, relabel states, recompute ALPs and the bandit. Returns the epoch's
        :class:`~grimgep.grim.records.ClusterRecord` (``epoch``: the epoch it ends), with the seconds
        each phase took (``timings``; ``add_states``: embedding the states stored since the last
        update, the warm-up's too at the first). Ground truth plays no part: the training loop adds
        each cluster's composition, from :attr:`labels`, to the record."""
        clock = Laps({"add_states": self.time_add_states})
        self.leaning = None  # the lean named a cluster of the clustering this refit replaces
        emb_stats, aics = self._refit(images, rng, clock)
        K = self.gmm.n_components
        values, lengths, alp_paper, noise, shuffled = self._histories(reward_encode, K, epoch)
        self.alp = (
            alp_math.denoised_alp(alp_paper, noise) if self.cfg.alp_estimator is AlpEstimator.denoised else alp_paper
        )
        self.probs = bandit.cluster_probabilities(
            self.alp, self.sizes > 0, self.cfg.temperature, self.cfg.uniform_share, self.mode
        )
        clock.lap("alp")
        self.history_lengths = np.asarray(lengths, np.int64)
        self.time_add_states = 0.0
        record = ClusterRecord(
            epoch=epoch,
            n_clusters=K,
            alp=self.alp.tolist(),
            probs=self.probs.tolist(),
            sizes=self.sizes.tolist(),
            history_lengths=lengths.tolist(),
            alp_paper=alp_paper.tolist(),
            alp_noise=noise.tolist(),
            alp_shuffled=shuffled.tolist(),
            histories=[[round(float(v), 5) for v in values[c, : lengths[c]]] for c in range(K)],
            sampled_all=draws_per_cluster(self.sampled, K).tolist(),
            aic={str(k): v for k, v in aics.items()},
            embedder=dict(emb_stats),
            timings={k: round(v, 4) for k, v in clock.timings.items()},
        )
        self.sampled = np.zeros(0, np.int64)
        return record

    def _refit(self, images: np.ndarray, rng: np.random.Generator, clock: Laps) -> tuple[dict, dict]:
        """The clustering component: train the embedder, embed every stored state, fit the GMM on a
        subsample, label the goal candidates. Returns the embedder's statistics and the AICs."""
        n = len(images)
        self.n_stored = n
        cand = np.flatnonzero(self.candidates[:n])  # (Nc,) the goal candidates among the stored states
        m = min(len(cand), self.cfg.clustering.fit_max_states)
        weights = self.fit_weights(cand)  # (Nc,) or None: uniform, the paper's
        if weights is None:
            emb_stats = self.embedder.train(lambda bs: images[cand[np.sort(rng.integers(len(cand), size=bs))]], cand)
        else:  # the embedder's own fit (PCA) on a novelty-weighted draw too: it draws every candidate it is given
            pick = cand[np.sort(rng.choice(len(cand), m, replace=False, p=weights))]
            emb_stats = self.embedder.train(lambda bs: images[np.sort(rng.choice(cand, size=bs, p=weights))], pick)
        clock.lap("embedder_train")
        x = self.embedder.embed_stored(images, n)  # (N, d)
        clock.lap("embed_stored")
        fit = x[cand[np.sort(rng.choice(len(cand), m, replace=False, p=weights))]]
        self.gmm, aics = fit_gmm(fit, self.cfg.clustering, rng, self.gmm_warm, self.embedder.drift())
        clock.lap("gmm_fit")
        self.labels[:] = -1
        with blas_threads():
            self.labels[cand] = self.gmm.predict(x[cand])
        clock.lap("predict")
        self.sizes = np.bincount(self.labels[cand], minlength=self.gmm.n_components)
        self.fitted = True
        self._version += 1
        return emb_stats, aics

    def fit_weights(self, cand: np.ndarray) -> np.ndarray | None:
        """The fit sample's distribution over the candidates ``cand`` (Nc,): None for the uniform draw (the
        paper's); for ``fit_sample = novelty`` the underlying sampler's ``p_imgep`` on them, renormalised
        (uniform where it has fewer positive entries than the sample needs)."""
        if self.cfg.clustering.fit_sample is not FitSample.novelty:
            return None
        p = np.asarray(self.inner.goal_probs(), np.float64)[cand]  # (Nc,)
        if np.count_nonzero(p) < min(len(cand), self.cfg.clustering.fit_max_states):
            return None
        return p / p.sum()

    def _histories(self, reward_encode: Callable[[np.ndarray], np.ndarray], K: int, epoch: int = 0):
        """The ALP estimation component on the attempted pairs, under the current clustering and reward
        VAE: ``(values (K, window), lengths (K,), alp_paper (K,), noise (K,), shuffled (K,))``. The
        calendar reading (``cfg.history_reading``) uses the pairs of the last ``window`` epochs up to
        ``epoch`` (0: the newest pair's), the attempts reading every pair."""
        h = self.history
        if not h.n:
            return np.zeros((K, 0)), np.zeros(K, np.int64), np.zeros(K), np.zeros(K), np.zeros(K)
        goal_x = self.embedder.embed_goals(h.goals[: h.n], None if h.goal_cache is None else h.goal_cache[: h.n])
        goal_clusters = self.gmm.predict(goal_x)
        z_goal = self.goal_latents(reward_encode, h.goals, h.n)  # = reward_encode(h.goals[: h.n])
        z_last = self.last_latents(reward_encode, h.lasts, h.n)
        perf = -np.linalg.norm(z_last - z_goal, axis=1)
        epochs = h.epochs[: h.n]
        if self.cfg.history_reading is HistoryReading.calendar:
            now = epoch or int(epochs.max())
            recent = epochs > now - self.cfg.window  # (P,) the pairs of the last `window` epochs
            perf, goal_clusters, epochs = perf[recent], goal_clusters[recent], epochs[recent]
        values, lengths = alp_math.cluster_histories(perf, goal_clusters, epochs, K, self.cfg.window)
        alp_paper = alp_math.alp_from_histories(values, lengths)  # (K,)
        noise = alp_math.alp_noise_from_histories(values, lengths)  # (K,) ALP from noise alone
        # the shuffled-epochs estimate, for the logs: its own generator, so the run's draws stay the same
        shuffled = alp_math.alp_shuffled(values, lengths, np.random.default_rng([self.seed, h.n]), SHUFFLES)
        return values, lengths, alp_paper, noise, shuffled

    def sample_masked(
        self, p_imgep: np.ndarray | None, n: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """n goals: a cluster each from the bandit, then a state from p_imgep masked to it.

        ``p_imgep=None`` means uniform. Returns (flat state indices (n,), clusters (n,)).
        """
        clusters = categorical_sample(self.draw_probs(), n, rng)
        return self.states_in(p_imgep, clusters, rng), clusters

    def states_in(self, p_imgep: np.ndarray | None, clusters: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One state per entry of ``clusters`` (n,), from p_imgep masked to that cluster (None: uniform)."""
        cached = self._cdf
        if cached is None or cached[0] is not p_imgep or cached[1] != self._version:
            K = len(self.sizes)
            labels = self.labels[: self.n_stored]
            labels = np.where(labels < 0, K, labels)  # states of no cluster: an extra bin, never drawn
            p = np.ones(len(labels)) if p_imgep is None else p_imgep
            self._cdf = cached = (p_imgep, self._version, bandit.prepare_cluster_cdf(p, labels, K + 1))
        idx = bandit.sample_from_cluster_cdf(cached[2], clusters, rng)
        self.sampled = add_draws(self.sampled, clusters, len(self.probs))
        return idx

    @staticmethod
    def cluster_state_of(d: dict) -> ClusterState | None:
        """The clustering in a :meth:`state_dict` read back from a checkpoint (None: the state of
        another sampler): the one reader of that dict's layout besides :meth:`load_state_dict`."""
        if "labels" not in d or "inner" not in d:
            return None
        return ClusterState(
            bool(d["fitted"]),
            np.asarray(d["labels"]),
            np.asarray(d["sizes"]),
            None if d["alp"] is None else np.asarray(d["alp"]),
            None if d["probs"] is None else np.asarray(d["probs"]),
        )

    def state_dict(self) -> dict:
        return (
            {
                "inner": self.inner.state_dict(),
                "embedder": self.embedder.state_dict(),
                "history": self.history.state_dict(),
                "labels": self.labels,
                "sizes": self.sizes,
                "fitted": self.fitted,
                "probs": self.probs,
                "alp": self.alp,
                "gmm": estimator_arrays(self.gmm),
                "sampled_counts": self.sampled,
                "n_stored": self.n_stored,
                "history_lengths": self.history_lengths,
            }
            | ({"gmm_warm": {str(k): v for k, v in self.gmm_warm.items()}} if self.gmm_warm else {})
            | ({"leaning": np.array(self.leaning)} if self.leaning is not None else {})
        )

    def load_state_dict(self, d: dict) -> None:
        self.inner.load_state_dict(d["inner"])
        self.embedder.load_state_dict(d["embedder"])
        self.history.load_state_dict(d["history"])
        self.goal_latents.clear()
        self.last_latents.clear()
        self.labels, self.sizes, self.fitted = d["labels"], d["sizes"], bool(d["fitted"])
        self.probs, self.alp = d["probs"], d["alp"]
        self.sampled = np.asarray(d["sampled_counts"], np.int64)
        self.gmm = estimator_from_arrays(GaussianMixture, d["gmm"])
        self.gmm_warm = {int(k): v for k, v in d.get("gmm_warm", {}).items()}  # saved only when there is one
        self.n_stored = int(d["n_stored"])
        self.history_lengths = np.asarray(d["history_lengths"], np.int64)
        lean = d.get("leaning")  # saved only when a lean is set
        self.leaning = None if lean is None else (int(lean[0]), float(lean[1]))
