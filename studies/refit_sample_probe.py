"""Do clusters of rare states survive GRIMGEP's refit? A refit alone, on a checkpoint's features.

Run: ``.venv/bin/python studies/refit_sample_probe.py RUN [--fit 2000 0] [--k 0] [--repeats 3] [--seed 0]``
(RUN: a GRIM run folder of a sweep, with its checkpoint; read, never written). Nothing is trained.

`horizon-3d`'s GRIM runs fit the PCA and the GMM each epoch on a random sample of
``fit_max_states`` (2,000) of up to 100,000 stored goal candidates, then label every candidate
with that fit; the paper fits both on all the encountered states. Their clusters of states
outside the start room last one epoch (``grimgep report``). This refits ``--repeats`` times from
the checkpoint's backbone features (each refit with a fresh sample: successive epochs' refits
without the training in between) for each ``--fit`` size (0: every candidate, the paper's words),
and each ``--k`` (GMM components; 0: the run's), with the run's own PCA dimension, GMM settings
and fit function, and reports per refit:

* the clusters most of whose states lie outside the start room, and their sizes;
* the share of the out-of-room states they hold, and the cluster with the highest share of them
  (its share and size), to say how far the fit is from such a cluster when it has none;
* between one refit and the next, the share of the out-of-room states held by such a cluster in
  the first that the second holds in one too (1: the clusters outside last; 0: they vanish).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import pathlib
import time

import numpy as np
import torch
from sklearn.decomposition import PCA

from grimgep.grim.clustering import blas_threads, fit_gmm
from grimgep.suite.report import start_room_of
from grimgep.suite.rooms import _array, rooms_of_checkpoint
from grimgep.training import config as config_mod
from grimgep.training import runs


@dataclasses.dataclass(frozen=True)
class Refit:
    """One refit's clusters outside the start room."""

    sizes: list[int]  # stored candidates in each cluster most of whose states lie outside the start room
    held: np.ndarray  # (Nc,) bool: the out-of-room candidates such a cluster holds
    held_share: float  # held.sum() / out-of-room candidates
    top_share: float  # the highest share of out-of-room states in any cluster
    top_size: int  # that cluster's size
    seconds: float  # wall time of the refit (PCA, GMM, labels)


def refit(
    features: np.ndarray,  # (Nc, F) backbone features of the goal candidates
    outside: np.ndarray,  # (Nc,) bool: the candidate lies outside the start room
    fit: int,  # states the PCA and the GMM are fitted on; 0: all
    clustering,  # the run's ClusteringConfig
    rng: np.random.Generator,
) -> Refit:
    """The run's clustering step (:meth:`PretrainedEmbedder.train` and ``Grimgep._refit``) on a sample of ``fit``."""
    t0 = time.perf_counter()
    n = len(features)

    def sample() -> np.ndarray:  # the PCA's and the GMM's, drawn apart as in the run
        return np.arange(n) if fit == 0 or fit >= n else np.sort(rng.choice(n, fit, replace=False))

    sub = sample()
    pca = PCA(min(clustering.pca_dim, len(sub), features.shape[1]), random_state=int(rng.integers(2**31)))
    with blas_threads():  # as many BLAS threads as torch has (--threads), as in the run
        pca.fit(features[sub])
        x = pca.transform(features)  # (Nc, d)
        gmm, _ = fit_gmm(x[sample()], clustering, rng)
        labels = gmm.predict(x)  # (Nc,)
    k = gmm.n_components
    size = np.bincount(labels, minlength=k)
    out_share = np.bincount(labels, weights=outside.astype(float), minlength=k) / np.maximum(size, 1)
    out_clusters = np.flatnonzero((size > 0) & (out_share > 0.5))
    held = outside & np.isin(labels, out_clusters)
    top = int(np.argmax(out_share))
    return Refit(
        sizes=[int(size[c]) for c in out_clusters],
        held=held,
        held_share=float(held.sum() / max(outside.sum(), 1)),
        top_share=float(out_share[top]),
        top_size=int(size[top]),
        seconds=time.perf_counter() - t0,
    )


def kept_share(before: Refit, after: Refit) -> float:
    """Of the out-of-room states ``before``'s clusters outside held, the share ``after``'s hold too (nan: none held)."""
    return float((before.held & after.held).sum() / before.held.sum()) if before.held.any() else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=pathlib.Path, help="a GRIM run folder of a sweep (with checkpoint.pt)")
    ap.add_argument("--fit", type=int, nargs="+", default=[2000, 0], help="fit sample sizes; 0: every candidate")
    ap.add_argument("--repeats", type=int, default=3, help="refits per fit size")
    ap.add_argument("--k", type=int, nargs="+", default=[0], help="GMM components; 0: the run's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch (and so BLAS) threads")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = config_mod.load(a.run / runs.CONFIG, validate=False)
    ckpt = runs.load_checkpoint(a.run)
    if "labels" not in ckpt.get("sampler", {}) or cfg.grim.clustering.embedder != "pretrained":
        raise SystemExit(f"{a.run} is not a GRIM run with the pretrained embedder: nothing to refit")
    rooms, names = rooms_of_checkpoint(ckpt, cfg.env_id, f"{a.run}'s checkpoint")
    start = start_room_of(cfg.env_id)
    labels = _array(ckpt["sampler"]["labels"])[: len(rooms)]
    cand = np.flatnonzero(labels >= 0)  # the goal candidates: every one is labelled once GRIMGEP has fitted
    features = _array(ckpt["sampler"]["embedder"]["features"])[cand]
    outside = rooms[cand] != names.index(start)
    print(
        f"{a.run}: epoch {ckpt['epoch']}, {len(cand)} goal candidates, {int(outside.sum())} outside `{start}` "
        f"({outside.mean():.4f}); the run fits on {cfg.grim.clustering.fit_max_states}; k = "
        f"{cfg.grim.clustering.n_clusters}, PCA {cfg.grim.clustering.pca_dim}, {cfg.grim.clustering.gmm_covariance}"
    )
    where = ", ".join(f"{names[r]} {int(np.sum(rooms[cand] == r))}" for r in np.unique(rooms[cand][outside]))
    print(f"the out-of-room candidates by room: {where or '-'}")
    print(
        "\n| k | fit on | refit | clusters outside | their sizes | out-of-room states they hold "
        "| kept by the next refit | most out-of-room cluster: share outside (size) |"
    )
    print("|---:|---|---:|---:|---|---:|---:|---:|")
    rng = np.random.default_rng(a.seed)
    seconds = []  # printed below the table
    for k, fit in itertools.product(a.k, a.fit):
        clustering = dataclasses.replace(cfg.grim.clustering, n_clusters=k or cfg.grim.clustering.n_clusters)
        fits = [refit(features, outside, fit, clustering, rng) for _ in range(a.repeats)]
        for i, f in enumerate(fits):
            kept = kept_share(f, fits[i + 1]) if i + 1 < len(fits) else float("nan")  # nan: none held, or no next
            kept = "-" if np.isnan(kept) else f"{kept:.3f}"
            print(
                f"| {clustering.n_clusters} | {fit or 'all'} | {i + 1} | {len(f.sizes)} "
                f"| {', '.join(map(str, f.sizes)) or '-'} "
                f"| {f.held_share:.3f} | {kept} | {f.top_share:.3f} ({f.top_size}) |"
            )
        seconds.append(f"k {clustering.n_clusters}, fit on {fit or 'all'}: {np.mean([f.seconds for f in fits]):.1f} s")
    print(f"\nseconds a refit: {'; '.join(seconds)}")


if __name__ == "__main__":
    main()
