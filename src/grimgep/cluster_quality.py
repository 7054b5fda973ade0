"""How well GRIMGEP's clusters separate what the ground truth separates (for logging only).

GRIMGEP can avoid the distractor only if some clusters hold (nearly) only states showing the
active TV: the bandit then gives those clusters a low probability as their learning progress
stays flat. These pure functions measure that on a sample of stored states, from their cluster
labels and ground truth the algorithm never sees:

* ``tv_isolation``: the share of TV-on states that lie in clusters made mostly (at least
  ``threshold``, 80% by default) of TV-on states;
* ``room_purity``: the share of states in their cluster's majority room (1.0: every cluster
  lies in one room; the share of the largest room for a single cluster).
"""

from __future__ import annotations

import numpy as np

#: A cluster is a *TV cluster* when at least this share of its states shows the active TV.
TV_CLUSTER_THRESHOLD = 0.8


def composition(clusters: np.ndarray, classes: np.ndarray, n_clusters: int, n_classes: int) -> np.ndarray:
    """Counts (K, C): states of each class in each cluster; states of cluster -1 are left out.

    ``clusters`` (n,) int in [-1, K), ``classes`` (n,) int in [0, C).
    """
    clusters, classes = np.asarray(clusters, np.int64), np.asarray(classes, np.int64)
    if clusters.shape != classes.shape:
        raise ValueError(f"clusters {clusters.shape} and classes {classes.shape} must have the same shape")
    keep = clusters >= 0
    counts = np.zeros((n_clusters, n_classes))
    np.add.at(counts, (clusters[keep], classes[keep]), 1.0)
    return counts


def cluster_quality(clusters: np.ndarray, tv_on: np.ndarray, rooms: np.ndarray, n_clusters: int, n_rooms: int,
                    threshold: float = TV_CLUSTER_THRESHOLD) -> dict:
    """Quality of a clustering against the TV and the rooms.

    ``clusters`` (n,) int in [-1, K) (-1: in no cluster, left out), ``tv_on`` (n,) bool (the
    state shows the active TV), ``rooms`` (n,) int in [0, R).

    Returns ``tv_isolation`` (NaN without TV-on states), ``tv_clusters`` (how many clusters are
    TV clusters), ``tv_state_share`` (share of the states showing the active TV), ``room_purity``
    (NaN without states), and per cluster ``tv_on_fraction`` (K,) and ``room_composition`` (K, R)
    (shares; rows of empty clusters are zero).
    """
    tv_counts = composition(clusters, np.asarray(tv_on, bool).astype(np.int64), n_clusters, 2)  # (K, 2)
    room_counts = composition(clusters, rooms, n_clusters, n_rooms)  # (K, R)
    size = tv_counts.sum(1)  # (K,)
    n = size.sum()
    tv_frac = np.divide(tv_counts[:, 1], size, out=np.zeros(n_clusters), where=size > 0)  # (K,)
    is_tv = (size > 0) & (tv_frac >= threshold)
    n_tv = tv_counts[:, 1].sum()
    return {
        "tv_isolation": float(tv_counts[is_tv, 1].sum() / n_tv) if n_tv else float("nan"),
        "tv_clusters": int(is_tv.sum()),
        "tv_state_share": float(n_tv / n) if n else float("nan"),
        "room_purity": float(room_counts.max(1).sum() / n) if n else float("nan"),
        "tv_on_fraction": tv_frac,
        "room_composition": room_counts / np.maximum(size, 1)[:, None],
    }
