"""GRIMGEP's sampling math as pure, batched numpy functions.

* :func:`cluster_histories` + :func:`alp_from_histories`: the ALP estimation component
  (paper, Algorithm "ALP estimation component" and its ALP equation);
* :func:`cluster_probabilities`: the cluster bandit (``0.8 * ALP^T / sum ALP^T + 0.2 / C``);
* :func:`masked_distribution`: ``p(g) = prior(g) p_imgep(g) / sum prior p_imgep``;
* :func:`sample_in_clusters`: one goal per sampled cluster, for many goals at once.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from grimgep import checks


def alp_of_history(h: np.ndarray) -> float:
    """ALP of one history ``h`` (n,) of per-epoch mean performances, oldest first.

    ``ALP = |mean(first half) - mean(second half)|`` with halves of ``m = n // 2`` entries:
    ``h[:m]`` and ``h[n - m:]``. For odd ``n`` the middle entry belongs to neither half (the
    paper's equation for even ``l``, made symmetric). Fewer than 2 entries: ALP 0.
    """
    h = np.asarray(h, dtype=np.float64)
    n = len(h)
    m = n // 2
    if m == 0:
        return 0.0
    return float(abs(h[:m].mean() - h[n - m :].mean()))


def cluster_histories(
    performance: np.ndarray,  # (P,) recomputed performance of every (goal, last state) pair
    clusters: np.ndarray,  # (P,) cluster of each pair's goal under the current clustering
    epochs: np.ndarray,  # (P,) epoch each goal was attempted in
    n_clusters: int,
    window: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cluster histories of per-epoch mean performance, the last ``window`` epochs each.

    Returns ``values (C, window)`` and ``lengths (C,)``: cluster c's history, oldest first, is
    ``values[c, :lengths[c]]``. An epoch in which no goal of cluster c was attempted adds no
    entry to c's history.
    """
    if n_clusters < 0 or window <= 0:
        raise ValueError(f"need n_clusters >= 0 and window > 0, got {n_clusters} and {window}")
    performance = checks.finite("performance", checks.vector("performance", performance))
    clusters = checks.indices("clusters", clusters, n_clusters, length=len(performance))
    epochs = checks.indices("epochs", epochs, np.iinfo(np.int64).max, length=len(performance))
    values = np.zeros((n_clusters, window))
    lengths = np.zeros(n_clusters, np.int64)
    if len(performance) == 0:
        return values, lengths
    # group pairs by (cluster, epoch): a key ordered by cluster, then epoch
    key = clusters * (epochs.max() + 1) + epochs
    uniq, inv = np.unique(key, return_inverse=True)  # uniq sorted by (cluster, epoch)
    sums = np.bincount(inv, weights=performance, minlength=len(uniq))
    counts = np.bincount(inv, minlength=len(uniq))
    means = sums / counts  # (G,) one per (cluster, epoch) group
    g_cluster = uniq // (epochs.max() + 1)
    # position of each group counted from the newest of its cluster: 0 = newest
    per_cluster = np.bincount(g_cluster, minlength=n_clusters)  # groups per cluster
    starts = np.cumsum(per_cluster) - per_cluster  # first group of each cluster
    rank = np.arange(len(uniq)) - starts[g_cluster]  # 0 = oldest
    from_newest = per_cluster[g_cluster] - 1 - rank
    keep = from_newest < window
    lengths = np.minimum(per_cluster, window)
    # slot within the kept window, oldest first
    slot = lengths[g_cluster] - 1 - from_newest
    values[g_cluster[keep], slot[keep]] = means[keep]
    return values, lengths


def alp_from_histories(values: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Batched :func:`alp_of_history` over histories ``values[c, :lengths[c]]`` -> (C,)."""
    values = np.asarray(values, np.float64)
    if values.ndim != 2:
        raise ValueError(f"values must be (C, window), got shape {values.shape}")
    C, W = values.shape
    lengths = checks.indices("lengths", lengths, W + 1, length=C)
    checks.finite("values", values)
    m = lengths // 2  # (C,)
    col = np.arange(W)[None, :]
    first = col < m[:, None]
    second = (col >= (lengths - m)[:, None]) & (col < lengths[:, None])
    denom = np.maximum(m, 1)
    a = (values * first).sum(1) / denom
    b = (values * second).sum(1) / denom
    return np.where(m > 0, np.abs(a - b), 0.0)


def cluster_probabilities(
    alp: np.ndarray,  # (C,) ALP of every cluster
    available: np.ndarray,  # (C,) bool: the cluster holds at least one stored state
    temperature: float = 5.0,
    uniform_share: float = 0.2,
    mode: str = "lp",
) -> np.ndarray:
    """The cluster bandit: ``p(c) = (1 - u) ALP_c^T / sum ALP^T + u / C`` over available clusters.

    ``C`` counts the available clusters only; unavailable ones get probability 0. When every
    available ALP is 0, or ``mode == "uni"`` (the GRIM-UNI ablation), the choice is uniform.
    ALPs are divided by their maximum before the power (the ratio is unchanged) so that small
    ALPs do not underflow.
    """
    if mode not in ("lp", "uni"):
        raise ValueError(f"cluster sampling must be 'lp' or 'uni', got {mode!r}")
    available = checks.vector("available", available, dtype=bool)
    alp = checks.weights("alp", alp, length=len(available))
    if temperature <= 0 or not 0 <= uniform_share <= 1:
        raise ValueError(f"need temperature > 0 and uniform_share in [0, 1], got {temperature} and {uniform_share}")
    C = int(available.sum())
    if C == 0:
        raise ValueError("no cluster holds a stored state: nothing to sample from")
    uniform = np.where(available, 1.0 / C, 0.0)
    a = np.where(available, alp, 0.0)
    top = a.max()
    if mode == "uni" or top <= 0:
        return uniform
    w = (a / top) ** temperature
    return (1 - uniform_share) * w / w.sum() + uniform_share * uniform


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
