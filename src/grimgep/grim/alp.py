"""GRIMGEP's ALP estimation component as pure, batched numpy functions.

:func:`cluster_histories` + :func:`alp_from_histories` (paper, Algorithm "ALP estimation
component" and its ALP equation); the bandit that uses the ALPs is :mod:`grimgep.grim.bandit`.
"""

from __future__ import annotations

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


def _halves(values: np.ndarray, lengths: np.ndarray):
    """Checked histories ``values (C, window)`` and their halves: ``(values, m (C,), first (C, W),
    second (C, W), a (C,), b (C,))``, ``m = lengths // 2`` entries per half, ``first`` / ``second``
    the masks of ``values[c, :m]`` and ``values[c, n - m : n]``, ``a`` / ``b`` their means (0 where m = 0).
    Example: n = 5, m = 2: first covers slots 0-1, second slots 3-4, slot 2 neither."""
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
    return values, m, first, second, a, b


def alp_from_histories(values: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Batched :func:`alp_of_history` over histories ``values[c, :lengths[c]]`` -> (C,)."""
    _, m, _, _, a, b = _halves(values, lengths)
    return np.where(m > 0, np.abs(a - b), 0.0)


def alp_noise_from_histories(values: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The ALP each history (C, window) would show from noise alone, if its entries were i.i.d.

    With halves of ``m = n // 2`` entries of variance ``s^2`` and no trend, the half-mean
    difference is ``N(0, 2 s^2 / m)``, so ``E|a - b| = 2 s / sqrt(pi m)``. ``s^2`` is the pooled
    variance *within* the two halves (``2m - 2`` degrees of freedom), so a real change between
    the halves does not inflate it; for ``m = 1`` (two entries, no within-half spread) it is the
    variance of the two entries, ``(h1 - h0)^2 / 2``, which makes the noise ``sqrt(2 / pi) ALP``.
    Fewer than 2 entries: 0. Returns (C,).
    """
    values, m, first, second, a, b = _halves(values, lengths)
    ss = (((values - a[:, None]) ** 2) * first).sum(1) + (((values - b[:, None]) ** 2) * second).sum(1)
    dof = 2 * m - 2
    s2 = np.where(dof > 0, ss / np.maximum(dof, 1), (a - b) ** 2 / 2)  # m = 1: the two entries' variance
    return np.where(m > 0, 2 * np.sqrt(s2) / np.sqrt(np.pi * np.maximum(m, 1)), 0.0)


def alp_shuffled(values: np.ndarray, lengths: np.ndarray, rng: np.random.Generator, n_perm: int = 64) -> np.ndarray:
    """Mean ALP of each history (C, window) with its entries' order shuffled, over ``n_perm``
    permutations: the ALP the same values give when their epochs carry no order. (C,).

    Batched: one random key per (permutation, cluster, slot), slots past a history's length
    keyed last, so one ``argsort`` permutes every history's own entries at once.
    """
    values = np.asarray(values, np.float64)
    if values.ndim != 2 or n_perm <= 0:
        raise ValueError(f"need values (C, window) and n_perm > 0, got shape {values.shape} and {n_perm}")
    C, W = values.shape
    lengths = checks.indices("lengths", lengths, W + 1, length=C)
    keys = rng.random((n_perm, C, W))
    keys[:, np.arange(W)[None, :] >= lengths[:, None]] = 2.0  # padding stays at the end
    order = np.argsort(keys, axis=-1)  # (P, C, W)
    shuffled = np.take_along_axis(np.broadcast_to(values, (n_perm, C, W)), order, axis=-1)
    alps = alp_from_histories(shuffled.reshape(n_perm * C, W), np.tile(lengths, n_perm))
    return alps.reshape(n_perm, C).mean(0)


def denoised_alp(alp: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Noise-aware ALP: ``max(ALP - noise, 0)`` per cluster (C,)."""
    alp = checks.finite("alp", checks.vector("alp", alp))
    noise = checks.finite("noise", checks.vector("noise", noise))
    if alp.shape != noise.shape:
        raise ValueError(f"alp {alp.shape} and noise {noise.shape} must have the same shape")
    return np.maximum(alp - noise, 0.0)
