"""The record of one GRIMGEP epoch, one line of a run's ``clusters.jsonl``, as a type.

GRIMGEP's update (:meth:`grimgep.grim.wrapper.Grimgep.update`) fills the clustering, ALP and
bandit fields; the training loop adds the epoch, the env's category names and, when the env
gives ground truth, the composition of each cluster (logging only: the algorithm never sees
it). Plots, the gallery, the ALP-noise analysis and ``grimgep report`` read lines through
:meth:`ClusterRecord.from_json`, never by key. Lists are per cluster (``K = n_clusters``)
unless said otherwise; lines of older runs lack some fields, which read as ``None``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

#: Prefix of the embedder's own statistics in a line (``embedder_pca_explained``).
EMBEDDER_PREFIX = "embedder_"


@dataclasses.dataclass(frozen=True, kw_only=True)
class ClusterRecord:
    """One epoch of GRIMGEP, as ``clusters.jsonl`` holds it (JSON: :meth:`to_json`, :meth:`from_json`;
    the fields in the order the file writes them)."""

    epoch: int
    """The epoch (1-based) at whose end the clustering was fitted."""
    categories: list[str] | None = None
    """The env's ground-truth category names (the columns of ``composition``)."""
    n_clusters: int
    """K, the GMM's components."""
    alp: list[float]
    """The ALP the bandit used (the paper's, or the noise-aware one)."""
    probs: list[float]
    """The bandit's probability of each cluster for the next epoch."""
    sizes: list[int]
    """Stored goal candidates in each cluster."""
    history_lengths: list[int] | None = None
    """Epochs in each cluster's performance history (ALP needs two)."""
    alp_paper: list[float] | None = None
    """The paper's ALP, ``|mean(first half) - mean(second half)|``."""
    alp_noise: list[float] | None = None
    """The ALP the history's noise alone would give."""
    alp_shuffled: list[float] | None = None
    """The mean ALP of the history with its epochs shuffled."""
    histories: list[list[float]] | None = None
    """Each cluster's history of per-epoch mean performance, oldest first."""
    sampled_all: list[int] | None = None
    """Draws of each cluster since the previous update, every use (exploration, HER, VAE)."""
    aic: dict[str, float] | None = None
    """The AIC of each candidate k (k as a string); one entry when k is fixed."""
    embedder: dict[str, float] = dataclasses.field(default_factory=dict)
    """The embedder's statistics (``embedder_*`` keys in the file, the prefix dropped here)."""
    timings: dict[str, float] | None = None
    """Seconds of each phase of the update."""
    exploration_clusters: list[int] | None = None
    """The cluster of each of the epoch's exploration goals (empty before GRIMGEP is active)."""
    inner: dict[str, Any] | None = None
    """The wrapped sampler's own record, if it keeps one."""
    composition: list[list[float]] | None = None
    """Ground truth: each cluster's share of each category among a sample of stored states (K, categories)."""
    quality: dict[str, float] | None = None
    """Ground truth: ``tv_isolation``, ``tv_clusters``, ``tv_state_share``, ``room_purity``."""
    tv_on_fraction: list[float] | None = None
    """Ground truth: each cluster's share of states showing the active TV."""
    room_composition: list[list[float]] | None = None
    """Ground truth: each cluster's share of states in each room (K, rooms)."""
    rooms: list[str] | None = None
    """Ground truth: the room names (the columns of ``room_composition``)."""
    lean: list[float] | None = None
    """Diagnostic (``--oracle-lean``): ``[cluster, share]``, the share of the next epoch's draws given to
    that cluster besides the bandit's ``probs``."""
    room_counts: list[list[int]] | None = None
    """Ground truth: every stored goal candidate of each cluster counted by room (K, rooms), for envs
    that know a state's room without rendering (Explore3D); exact where ``room_composition`` is a sample's."""

    def to_json(self) -> dict[str, Any]:
        """The line as the file holds it: fields in order, ``None`` ones left out, the embedder's flattened."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "embedder":
                out.update({EMBEDDER_PREFIX + k: x for k, x in v.items()})
            elif v is not None:
                out[f.name] = v
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ClusterRecord:
        """A line read back (missing fields of older runs: ``None``); an unknown key is an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        embedder = {k[len(EMBEDDER_PREFIX) :]: v for k, v in d.items() if k.startswith(EMBEDDER_PREFIX)}
        rest = {k: v for k, v in d.items() if not k.startswith(EMBEDDER_PREFIX)}
        unknown = sorted(set(rest) - names)
        if unknown:
            raise ValueError(f"a clusters.jsonl line has keys no ClusterRecord field holds: {unknown}")
        missing = [n for n in ("epoch", "alp", "probs", "sizes") if n not in rest]
        if missing:
            raise ValueError(f"a clusters.jsonl line lacks {missing}: it is not a GRIMGEP epoch's record")
        rest.setdefault("n_clusters", len(rest["alp"]))  # every line since 0.1 has it; K is len(alp)
        return cls(**rest, embedder=embedder)

    def with_ground_truth(self, categories: list[str], truth: dict[str, Any]) -> ClusterRecord:
        """This record with the ground truth of its clusters (``StoredGroundTruth.cluster_record``'s keys)."""
        return dataclasses.replace(self, categories=list(categories), **truth)


@dataclasses.dataclass
class ClusterState:
    """GRIMGEP's clustering as a checkpoint holds it (:meth:`grimgep.grim.wrapper.Grimgep.cluster_state_of`)."""

    fitted: bool
    labels: np.ndarray  # (capacity,) cluster of each stored state, -1: none
    sizes: np.ndarray  # (K,) stored states per cluster
    alp: np.ndarray | None  # (K,)
    probs: np.ndarray | None  # (K,) the bandit's probabilities
