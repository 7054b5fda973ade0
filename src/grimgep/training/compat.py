"""Run folders of earlier grimgep versions, read as the current ones: the one module that knows them.

Everything a newer version added to a ``config.json`` or a ``checkpoint.pt`` gets its meaning for
an older file here, so the rest of the code reads only the current layout:

* :data:`LEGACY_DEFAULTS`: config fields added after runs were stored; a ``config.json`` without
  one was written by code that behaved as the value here says (read by
  :func:`grimgep.training.config.from_dict`).
* :func:`upgrade_checkpoint`: a loaded checkpoint dict in the current layout (read by
  :meth:`grimgep.training.snapshot.Snapshot.from_dict`, so by every resume, ``grimgep eval`` and
  ``grimgep gallery``). Checkpoints of grimgep before 0.2 (pickled objects) are not loaded at all:
  ``grimgep upgrade`` rewrites them (:mod:`grimgep.training.upgrade`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from grimgep.perf import Precision

#: Config fields added after runs were already stored, by dataclass name: a ``config.json`` without
#: them was written by code that behaved as these values say, so a resumed or re-evaluated old run
#: keeps its meaning.
LEGACY_DEFAULTS: dict[str, dict[str, Any]] = {
    "TrainConfig": {"precision": Precision.fp32},
    "VAEConfig": {"recon_reduction": "sum", "min_variance": 0.0, "clamp_output": False},
    "SamplerConfig": {"skew_decoder_logvar": 0.0},
    "ClusteringConfig": {"backbone_runtime": "torch", "backbone_input": 0},
    "GrimConfig": {"history_reading": "attempts"},
}


def upgrade_checkpoint(d: dict) -> dict:
    """A loaded ``checkpoint.pt`` (a dict of the run's modules' states) in the current layout; the
    input is not modified. What changed, by version:

    * before 0.3 the buffer held the stored states' ground truth (``categories``, ``gt``): moved to
      ``truth``, as :class:`grimgep.training.ground_truth.StoredGroundTruth` keeps it;
    * GRIMGEP's state (a sampler state with ``labels`` and ``inner``): before 0.4 it kept every drawn
      cluster (``sampled``), now their counts (``sampled_counts``); a checkpoint rewritten by
      ``grimgep upgrade`` from before 0.2 has no ``n_stored`` (the clustered states' count); before
      0.5 there were no ``history_lengths`` (the fair start's view of the clusters: each counted as
      estimable, so it owes nothing until the next update refits them);
    * before 0.5 the stored ground truth kept no rendered labels and rooms (``known``): every state's
      are rendered again when first asked.
    """
    d = dict(d)
    buffer = dict(d.get("buffer", {}))
    if "categories" in buffer:  # before 0.3
        cats = np.asarray(buffer.pop("categories"))  # (E, T+1)
        gt = np.asarray(buffer.pop("gt"))  # (E, T+1, gt_dim)
        d.setdefault(
            "truth", {"categories": cats.reshape(-1), "vectors": gt.reshape(cats.size, -1), "n_states": cats.size}
        )
        d["buffer"] = buffer
    truth = d.get("truth")
    if isinstance(truth, dict) and "known" not in truth:  # before 0.5: nothing rendered was kept
        n = int(truth["n_states"])
        labels = np.zeros((n, 1), bool)  # broadcast to the env's labels on load: unknown, so never read
        d["truth"] = {**truth, "labels": labels, "rooms": np.zeros(n, np.int64), "known": np.zeros(n, bool)}
    sampler = d.get("sampler")
    if isinstance(sampler, dict) and "labels" in sampler and "inner" in sampler:
        d["sampler"] = _upgrade_grimgep(sampler)
    return d


def _upgrade_grimgep(s: dict) -> dict:
    s = dict(s)
    if "sampled_counts" not in s:  # before 0.4
        s["sampled_counts"] = np.bincount(np.asarray(s.pop("sampled"), np.int64), minlength=0)
    s.setdefault("n_stored", int(np.asarray(s["sizes"]).sum()))  # upgraded from before 0.2
    s.setdefault("history_lengths", np.full(len(s["sizes"]), 2, np.int64))  # before 0.5
    s.setdefault("gmm_warm", {})
    return s
