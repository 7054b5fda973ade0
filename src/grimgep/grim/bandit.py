"""GRIMGEP's cluster bandit and the masked goal distribution (pure, batched numpy).

The bandit turns each cluster's absolute learning progress into a probability (paper, eq. 1 of
appendix B); a goal is then drawn from the underlying sampler's ``p_imgep`` masked to the
drawn cluster. Every function is tested against hand-computed values.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from grimgep import checks
from grimgep.grim.config import ClusterSampling, check_bandit


def cluster_probabilities(
    alp: np.ndarray,  # (C,) ALP of every cluster
    available: np.ndarray,  # (C,) bool: the cluster holds at least one stored state
    temperature: float = 5.0,
    uniform_share: float = 0.2,
    mode: ClusterSampling = ClusterSampling.lp,
) -> np.ndarray:
    """The cluster bandit: ``p(c) = (1 - u) ALP_c^T / sum ALP^T + u / C`` over available clusters.

    ``C`` counts the available clusters only; unavailable ones get probability 0. When every
    available ALP is 0, or ``mode`` is ``ClusterSampling.uni`` (the GRIM-UNI ablation), the choice is uniform.
    ALPs are divided by their maximum before the power (the ratio is unchanged) so that small
    ALPs do not underflow.
    """
    if not isinstance(mode, ClusterSampling):
        raise TypeError(f"mode must be a ClusterSampling (lp or uni), got {mode!r}")
    available = checks.vector("available", available, dtype=bool)
    alp = checks.weights("alp", alp, length=len(available))
    check_bandit(temperature, uniform_share)
    C = int(available.sum())
    if C == 0:
        raise ValueError("no cluster holds a stored state: nothing to sample from")
    uniform = np.where(available, 1.0 / C, 0.0)
    a = np.where(available, alp, 0.0)
    top = a.max()
    if mode is ClusterSampling.uni or top <= 0:
        return uniform
    w = (a / top) ** temperature
    return (1 - uniform_share) * w / w.sum() + uniform_share * uniform


#: A cluster's ALP is estimable once its history holds two epochs (:func:`grimgep.grim.alp.alp_of_history`).
ESTIMABLE_LENGTH = 2


def fair_start_clusters(
    lengths: np.ndarray,  # (C,) history length (epochs with attempts, in the window) of every cluster
    available: np.ndarray,  # (C,) bool: the cluster holds at least one stored state
    quota: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """The clusters owed an exploration goal this epoch under the fair start (``GrimConfig.fair_start_goals``).

    They are the available clusters whose ALP cannot be estimated yet (a history of fewer than
    :data:`ESTIMABLE_LENGTH` epochs), fewest entries first, ties in random order, at most ``quota``
    of them and each once: one goal per epoch adds one entry, so a cluster owed a goal in two
    consecutive epochs has its first ALP after them. Returns cluster indices (q,), ``q <= quota``;
    empty when every available cluster is estimable. Example: lengths ``[0, 3, 1, 0]``, all available,
    quota 2: clusters 0 and 3 in random order; quota 3: those two, then 2.
    """
    available = checks.vector("available", available, dtype=bool)
    lengths = checks.indices("lengths", lengths, np.iinfo(np.int64).max, length=len(available))
    if not isinstance(quota, (int, np.integer)) or quota < 0:
        raise ValueError(f"quota must be an int >= 0, got {quota!r}")
    owed = np.flatnonzero(available & (lengths < ESTIMABLE_LENGTH))  # (m,)
    if quota == 0 or not len(owed):
        return np.zeros(0, np.int64)
    order = np.lexsort((rng.random(len(owed)), lengths[owed]))  # by length, then a random tie-break
    return owed[order[:quota]].astype(np.int64)


def masked_distribution(prior: np.ndarray, p_imgep: np.ndarray) -> np.ndarray:
    """``p(g) = prior(g) p_imgep(g) / sum_g prior(g) p_imgep(g)`` over the stored states."""
    prior = checks.weights("prior", prior)
    w = prior * checks.weights("p_imgep", p_imgep, length=len(prior))
    total = w.sum()
    if total <= 0:
        raise ValueError("prior and p_imgep do not overlap: their product is zero everywhere")
    return w / total


def cluster_prior(labels: np.ndarray, cluster: int) -> np.ndarray:
    """The masking prior: ``1 / n_c`` on the states of ``cluster``, 0 elsewhere (N,)."""
    mask = labels == cluster
    n = mask.sum()
    if n == 0:
        raise ValueError(f"cluster {cluster} holds no stored state")
    return mask / n


@dataclasses.dataclass
class ClusterCDF:
    """Stored states grouped by cluster with the cumulative ``p_imgep`` over that order."""

    order: np.ndarray  # (N,) state indices grouped by cluster
    first: np.ndarray  # (K,) position in `order` of each cluster's first state
    sizes: np.ndarray  # (K,) states per cluster
    cdf: np.ndarray  # (N,) cumulative p_imgep along `order`
    start_mass: np.ndarray  # (K,) cdf mass before each cluster
    mass: np.ndarray  # (K,) p_imgep mass of each cluster


def prepare_cluster_cdf(p_imgep: np.ndarray, labels: np.ndarray, n_clusters: int) -> ClusterCDF:
    """Sort states by cluster once (O(N log N)); reuse the result for many draws."""
    p_all = checks.weights("p_imgep", p_imgep)
    labels = checks.indices("labels", labels, n_clusters, length=len(p_all))
    order = np.argsort(labels, kind="stable")
    sizes = np.bincount(labels, minlength=n_clusters)
    first = np.cumsum(sizes) - sizes
    p = p_all[order]
    cdf = np.cumsum(p)
    mass = np.bincount(labels, weights=p_all, minlength=n_clusters)
    start_mass = np.concatenate([[0.0], cdf])[first]
    return ClusterCDF(order, first, sizes, cdf, start_mass, mass)


def sample_from_cluster_cdf(c: ClusterCDF, goal_clusters: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One state per goal from its cluster's stretch of the cdf (one ``searchsorted``)."""
    goal_clusters = checks.indices("goal_clusters", goal_clusters, len(c.sizes))
    if np.any(c.sizes[goal_clusters] == 0):
        raise ValueError("a goal was assigned a cluster that holds no stored state")
    u = rng.random(len(goal_clusters))
    target = c.start_mass[goal_clusters] + u * c.mass[goal_clusters]
    pos = np.searchsorted(c.cdf, target, side="right")
    lo, hi = c.first[goal_clusters], c.first[goal_clusters] + c.sizes[goal_clusters] - 1
    pos = np.clip(pos, lo, hi)  # float rounding at cluster edges stays inside the cluster
    flat = c.mass[goal_clusters] <= 0  # no p_imgep mass in the cluster: uniform over its states
    if flat.any():
        pos[flat] = lo[flat] + (u[flat] * c.sizes[goal_clusters[flat]]).astype(np.int64)
    return c.order[pos]


def sample_in_clusters(
    p_imgep: np.ndarray,  # (N,) underlying sampler's probabilities over stored states
    labels: np.ndarray,  # (N,) cluster of every stored state
    goal_clusters: np.ndarray,  # (n,) the cluster sampled for each goal
    rng: np.random.Generator,
) -> np.ndarray:
    """For each goal, a state drawn from :func:`masked_distribution` with its cluster's prior.

    Batched: states are ordered by cluster, one cumulative sum of ``p_imgep`` over that
    order, and each goal's uniform number is scaled into its cluster's stretch of the cdf, so
    one ``searchsorted`` serves all goals. A cluster whose states all have ``p_imgep == 0``
    falls back to uniform over its states.
    """
    labels = checks.indices("labels", labels, np.iinfo(np.int64).max, length=len(checks.vector("p_imgep", p_imgep)))
    goal_clusters = checks.indices("goal_clusters", goal_clusters, np.iinfo(np.int64).max)
    if not len(labels):
        raise ValueError("no stored state to sample from (labels is empty)")
    k = int(max(labels.max(), goal_clusters.max(initial=0))) + 1
    return sample_from_cluster_cdf(prepare_cluster_cdf(p_imgep, labels, k), goal_clusters, rng)
