"""The layout of a run's ``checkpoint.pt``, typed: what the loop saves and what the tools read.

:class:`Snapshot` is the checkpoint as fields (the loop writes it with :meth:`Snapshot.to_dict`
and reads it with :meth:`Snapshot.from_dict`); the gallery and ``grimgep eval`` read stored
images and GRIMGEP's clusters through its properties instead of indexing the dict. Checkpoints
of earlier versions (ground truth inside the buffer, no episode lengths) are read as well.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from grimgep.grim.records import ClusterState
from grimgep.training import compat


@dataclasses.dataclass
class Snapshot:
    """One checkpoint: counters, generators and the state of every module of the run."""

    epoch: int
    """Epochs completed."""
    env_steps: int
    """Training env steps (evaluation not counted)."""
    wall_time: float
    """Seconds the run has trained, over all its sessions."""
    rng: dict
    """The run's numpy generator state."""
    vae: dict
    sac: dict
    buffer: dict
    sampler: dict
    sampler_gen: Any
    """The torch generator of the sampler's density estimates."""
    truth: dict | None = None
    """The stored states' ground truth (:class:`grimgep.training.ground_truth.StoredGroundTruth`); None: not logged."""
    eval_steps: int = 0
    """Env steps of evaluation rollouts."""

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # shallow: no array copies
        if d["truth"] is None:
            del d["truth"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Snapshot:
        """A loaded ``checkpoint.pt``; ``KeyError`` naming a missing entry. An older version's
        checkpoint is read in the current layout (:func:`grimgep.training.compat.upgrade_checkpoint`)."""
        missing = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING and f.name not in d]
        if missing:
            raise KeyError(f"the checkpoint lacks {', '.join(missing)}")
        d = compat.upgrade_checkpoint(d)  # an older version's layout, read as the current one
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})

    # -- what the tools read ---------------------------------------------------------------
    @property
    def stored_images(self) -> np.ndarray:
        """(N, H, W, 3) uint8: every stored state, flat index order (padding included)."""
        obs = np.asarray(self.buffer["obs"])  # (E, T+1, H, W, 3)
        return obs.reshape(-1, *obs.shape[2:])

    @property
    def clusters(self) -> ClusterState | None:
        """GRIMGEP's clustering, or None for a run without GRIMGEP."""
        from grimgep.grim.wrapper import Grimgep

        return Grimgep.cluster_state_of(self.sampler)
