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

import dataclasses

import numpy as np

from grimgep.training import columns as C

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


def cluster_quality(
    clusters: np.ndarray,
    tv_on: np.ndarray,
    rooms: np.ndarray,
    n_clusters: int,
    n_rooms: int,
    threshold: float = TV_CLUSTER_THRESHOLD,
) -> dict:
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


class StoredGroundTruth:
    """The env's ground truth of the buffer's stored states, by flat state index (the loop's
    logger and goal statistics; never the algorithm's input, and never in the buffer).

    ``env`` is an :class:`~grimgep.envs.protocol.Annotator`. ``gt_dim == 0`` envs give each
    state's category at collection; the others give vectors, and ``env.ground_truth`` computes
    category, labels and room when first asked.
    """

    def __init__(self, env, capacity: int):
        self.env, self.capacity = env, capacity
        self.categories: tuple[str, ...] = tuple(env.categories)
        self.label_names: tuple[str, ...] = tuple(env.label_names)
        self.room_names: tuple[str, ...] = tuple(env.room_names)
        self.distractor: str | None = getattr(env, "distractor_label", None)
        self.gt_dim = int(env.gt_dim)
        self._index = {c: i for i, c in enumerate(self.categories)}
        self._cats = np.full(capacity, -1, np.int8)  # (capacity,) category index; -1: not computed yet
        self._vectors = np.zeros((capacity, self.gt_dim), np.float32)  # (capacity, gt_dim)
        self._labels = np.zeros((capacity, len(self.label_names)), bool)  # (capacity, labels)
        self._rooms = np.zeros(capacity, np.int64)  # (capacity,)
        self._known = np.zeros(capacity, bool)  # (capacity,) labels and room computed for the current state
        self.n_states = 0  # stored states are the flat indices 0 .. n_states - 1
        # rooms known at collection, without rendering: from the vectors (Explore3D's positions) or
        # from the categories stored at collection (gt_dim 0); None: only the costly path knows them
        self._cheap_rooms = hasattr(env, "rooms_of_vectors") or self.gt_dim == 0
        self._room_now = np.zeros(capacity, np.int16) if self._cheap_rooms and self.room_names else None

    # -- collection ----------------------------------------------------------------------------
    def step_record(self, n: int, T: int) -> StepRecord:
        """An empty record of one batch of ``n`` episodes of ``T + 1`` states."""
        return StepRecord(np.full((n, T + 1), -1, np.int8), np.zeros((n, T + 1, self.gt_dim), np.float32))

    def record_step(self, rec: StepRecord, t: int, info: dict, keep: np.ndarray | None = None) -> None:
        """Step ``t``'s annotation of every env from the vector env's ``info``; envs in ``keep`` (n,) bool
        (past their episode's end) repeat step ``t - 1``'s."""
        if self.gt_dim > 0:
            rec.vectors[:, t] = self.env.state_vectors(info)
        else:
            rec.categories[:, t] = [self._index[c] for c in info["category"]]
        if keep is not None and keep.any():
            rec.vectors[keep, t], rec.categories[keep, t] = rec.vectors[keep, t - 1], rec.categories[keep, t - 1]

    def store(self, flat_idx: np.ndarray, rec: StepRecord) -> None:
        """A batch's record, written at the flat indices (n * (T+1),) the buffer gave its episodes."""
        self._cats[flat_idx] = rec.categories.reshape(-1)
        self._vectors[flat_idx] = rec.vectors.reshape(len(flat_idx), self.gt_dim)
        self._known[flat_idx] = False
        if len(flat_idx):
            self.n_states = max(self.n_states, int(flat_idx.max()) + 1)
        self._note_rooms(flat_idx)

    def _note_rooms(self, flat_idx: np.ndarray) -> None:
        if self._room_now is None or not len(flat_idx):
            return
        if hasattr(self.env, "rooms_of_vectors"):
            rooms = self.env.rooms_of_vectors(self._vectors[flat_idx])
        else:
            rooms = self.env.ground_truth(self._cats[flat_idx], self._vectors[flat_idx])[2]
        self._room_now[flat_idx] = rooms

    def where_stored(self, states_per_episode: int, new_idx: np.ndarray) -> dict[str, float]:
        """Where the agent went, for the logs (``{}`` for an env whose rooms cost a render): the share
        of stored states outside the start room (``room_names[0]``), of stored episodes with any state
        outside it, and of the episodes just stored at ``new_idx`` (n * states_per_episode,) that left it."""
        if self._room_now is None:
            return {}
        outside = self._room_now[: self.n_states] != 0  # (n_states,) laid out episode by episode
        n_ep = self.n_states // states_per_episode
        new = self._room_now[new_idx].reshape(-1, states_per_episode) != 0  # (n, T+1)
        return {
            C.STORED_OUTSIDE.name(): float(outside.mean()) if self.n_states else float("nan"),
            C.STORED_EPISODES_LEFT.name(): float(outside[: n_ep * states_per_episode].reshape(n_ep, -1).any(1).mean())
            if n_ep
            else float("nan"),
            C.EPISODES_LEFT.name(): float(new.any(1).mean()) if len(new) else float("nan"),
        }

    def left_by_goal(self, states_per_episode: int, new_idx: np.ndarray, goal_rooms: np.ndarray) -> dict[str, float]:
        """Of the episodes just stored at ``new_idx`` (n * states_per_episode,), whose goals lie in the
        rooms ``goal_rooms`` (n,), the share that left the start room among those whose goal lies
        outside it and among those whose goal lies in it (NaN where there is no such goal); ``{}`` for
        an env whose rooms cost a render. What the chain's reaching link reads (``grimgep chain``)."""
        if self._room_now is None:
            return {}
        left = (self._room_now[new_idx].reshape(-1, states_per_episode) != 0).any(1)  # (n,)
        goal_out = np.asarray(goal_rooms) != 0  # (n,)
        if goal_out.shape != left.shape:
            raise ValueError(f"{len(goal_out)} goal rooms for {len(left)} episodes")
        share = lambda m: float(left[m].mean()) if m.any() else float("nan")
        return {C.LEFT_GOAL_OUTSIDE.name(): share(goal_out), C.LEFT_GOAL_INSIDE.name(): share(~goal_out)}

    def rooms_now(self, flat_idx: np.ndarray) -> np.ndarray | None:
        """Room index (n,) of stored states, known at collection without rendering; None for an env
        whose rooms cost a render (then :meth:`rooms_of` renders them)."""
        return None if self._room_now is None else self._room_now[flat_idx].astype(np.int64)

    # -- queries -------------------------------------------------------------------------------
    def _fill(self, flat_idx: np.ndarray) -> None:
        missing = np.unique(flat_idx[~self._known[flat_idx]])
        if not len(missing):
            return
        c, labels, rooms = self.env.ground_truth(self._cats[missing], self._vectors[missing])
        self._cats[missing], self._labels[missing], self._rooms[missing] = c, labels, rooms
        self._known[missing] = True

    def categories_of(self, flat_idx: np.ndarray) -> np.ndarray:
        """Category index (n,) of stored states."""
        self._fill(flat_idx)
        return self._cats[flat_idx]

    def labels_of(self, flat_idx: np.ndarray) -> np.ndarray:
        """(n, len(label_names)) bool: every label each stored state's image shows."""
        self._fill(flat_idx)
        return self._labels[flat_idx]

    def rooms_of(self, flat_idx: np.ndarray) -> np.ndarray:
        """Room index (n,) (into :attr:`room_names`) of stored states."""
        self._fill(flat_idx)
        return self._rooms[flat_idx]

    def all_categories(self) -> np.ndarray:
        """Category index (n_states,) of every stored state (computed where still missing)."""
        idx = np.arange(self.n_states)
        return self.categories_of(idx)

    def cluster_record(self, sample: np.ndarray, clusters: np.ndarray, n_clusters: int) -> dict:
        """Ground-truth view of a clustering on the stored states ``sample`` (m,) with clusters
        (m,): each cluster's category composition and, for envs with rooms and a distractor label,
        the quality figures of :func:`cluster_quality`."""
        counts = composition(clusters, self.categories_of(sample), n_clusters, len(self.categories))
        out = {"composition": (counts / np.maximum(counts.sum(1, keepdims=True), 1)).round(4).tolist()}
        if self.room_names and self.distractor in self.label_names:
            q = cluster_quality(
                clusters,
                self.labels_of(sample)[:, self.label_names.index(self.distractor)],
                self.rooms_of(sample),
                n_clusters,
                len(self.room_names),
            )
            out["quality"] = {k: q[k] for k in ("tv_isolation", "tv_clusters", "tv_state_share", "room_purity")}
            out["tv_on_fraction"] = q["tv_on_fraction"].round(4).tolist()
            out["room_composition"] = q["room_composition"].round(4).tolist()
            out["rooms"] = list(self.room_names)
        return out

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """What was collected and what was rendered since: a resumed run renders no state twice."""
        n = self.n_states
        return {
            "categories": self._cats[:n],
            "vectors": self._vectors[:n],
            "n_states": n,
            "labels": self._labels[:n],
            "rooms": self._rooms[:n],
            "known": self._known[:n],
        }

    def load_state_dict(self, d: dict) -> None:
        n = int(d["n_states"])
        self._cats[:n], self._vectors[:n] = d["categories"], d["vectors"]
        self._labels[:n], self._rooms[:n], self._known[:n] = d["labels"], d["rooms"], d["known"]
        self._known[n:] = False
        self.n_states = n
        self._note_rooms(np.arange(n))


@dataclasses.dataclass
class StepRecord:
    """One batch's ground truth, step by step, as collected (before the buffer stores the episodes)."""

    categories: np.ndarray  # (n, T+1) int8 category index (-1: computed later, gt_dim > 0 envs)
    vectors: np.ndarray  # (n, T+1, gt_dim) float32 ground-truth vectors (gt_dim > 0 envs)
