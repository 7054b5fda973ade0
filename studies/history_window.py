"""The history window, two readings: the last l epochs *with attempts* of a cluster, or the last l
*calendar* epochs. What changes for the clusters that are seldom drawn? From one checkpoint.

Run: ``.venv/bin/python studies/history_window.py RUN [--window 50]`` (RUN: a GRIM run folder with
its checkpoint; read, never written). Nothing is trained.

The paper keeps "only the last l epochs" of each cluster's history (l = 50). GRIMGEP's code keeps,
per cluster, the last ``window`` epochs in which a goal of that cluster was attempted
(:func:`grimgep.grim.alp.cluster_histories`): for a cluster drawn once in ten epochs, its 50 entries
reach back 500 epochs. The calendar reading keeps only the pairs attempted in the last ``window``
epochs (``GrimConfig.history_epochs = window``), so such a cluster keeps 5 entries. This rebuilds
the run's ALP estimation at the checkpoint under both readings (its clustering, its reward VAE, its
history of (goal, last state) pairs) and prints, per cluster: its size and share of states outside
the start room, its history under each reading (entries, the oldest entry's age in epochs), its
ALP and its bandit probability under each; then the total-variation distance between the two
bandit distributions, and the same for the clusters whose history reaches back past the window.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import torch

from grimgep.grim import alp as alp_math
from grimgep.grim import bandit
from grimgep.grim.config import ClusterSampling
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.buffer import EpisodeBuffer
from grimgep.imgep.samplers import GoalSpace
from grimgep.imgep.vae import VAETrainer
from grimgep.suite.report import start_room_of
from grimgep.suite.rooms import rooms_of_checkpoint
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.parts import SamplerContext, build_sampler
from grimgep.training.snapshot import Snapshot


def newest_epochs(clusters: np.ndarray, epochs: np.ndarray, n_clusters: int, window: int) -> np.ndarray:
    """(K,) the oldest epoch among each cluster's last ``window`` epochs with attempts (0: no attempt).
    ``clusters`` (P,), ``epochs`` (P,): each attempted pair's cluster and epoch."""
    out = np.zeros(n_clusters, np.int64)
    for k in range(n_clusters):
        e = np.unique(epochs[clusters == k])  # sorted
        if len(e):
            out[k] = e[-window:][0]
    return out


def load(run: pathlib.Path) -> tuple[config_mod.TrainConfig, dict, Snapshot, Grimgep, VAETrainer]:
    """The run's config, checkpoint (as loaded, and as a Snapshot), GRIMGEP sampler and reward VAE as
    the checkpoint left them (CPU)."""
    cfg = config_mod.load(run / runs.CONFIG, validate=False)
    ckpt = runs.load_checkpoint(run)
    snap = Snapshot.from_dict(ckpt)
    shape = (cfg.image_size, cfg.image_size, 3)
    T = int(np.asarray(snap.buffer["obs"]).shape[1]) - 1  # states per stored episode, less one
    buffer = EpisodeBuffer(
        cfg.buffer_capacity, T, shape, int(np.asarray(snap.buffer["actions"]).shape[-1]), cfg.vae.latent_dim
    )
    buffer.load_state_dict(snap.buffer)
    space = GoalSpace(buffer.capacity, buffer.goal_candidates, cfg.start_exploration, buffer.valid)
    sampler = build_sampler(SamplerContext(cfg, space, shape, torch.device("cpu"), cfg.seed))
    if not isinstance(sampler, Grimgep):
        raise SystemExit(f"{run} is not a GRIM run: it has no clusters")
    sampler.load_state_dict(snap.sampler)
    vae = VAETrainer(cfg.vae, shape, torch.device("cpu"), seed=cfg.seed)
    vae.load_state_dict(snap.vae)
    return cfg, ckpt, snap, sampler, vae


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=pathlib.Path, help="a GRIM run folder with checkpoint.pt")
    ap.add_argument("--window", type=int, default=0, help="l (0: the run's GrimConfig.window)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    cfg, ckpt, snap, g, vae = load(a.run)
    window = a.window or cfg.grim.window
    h = g.history
    now = snap.epoch
    K = g.gmm.n_components
    goal_x = g.embedder.embed_goals(h.goals[: h.n], None if h.goal_cache is None else h.goal_cache[: h.n])
    clusters = g.gmm.predict(goal_x)  # (P,) each attempted goal's cluster under the checkpoint's clustering
    encode = lambda x: vae.model.latent_means(x, torch.device("cpu"))  # noqa: E731
    perf = -np.linalg.norm(encode(h.lasts[: h.n]) - encode(h.goals[: h.n]), axis=1)  # (P,)
    epochs = h.epochs[: h.n]
    recent = epochs > now - window  # (P,) the calendar reading's pairs
    readings = {
        "attempts": alp_math.cluster_histories(perf, clusters, epochs, K, window),
        "calendar": alp_math.cluster_histories(perf[recent], clusters[recent], epochs[recent], K, window),
    }
    alp = {k: alp_math.alp_from_histories(*v) for k, v in readings.items()}
    alive = g.sizes > 0
    mode = g.mode
    probs = {
        k: bandit.cluster_probabilities(v, alive, cfg.grim.temperature, cfg.grim.uniform_share, mode)
        for k, v in alp.items()
    }
    oldest = newest_epochs(clusters, epochs, K, window)
    rooms, names = rooms_of_checkpoint(ckpt, cfg.env_id, str(a.run))
    start = names.index(start_room_of(cfg.env_id) or names[0])
    n = min(len(rooms), g.n_stored)
    lab = g.labels[:n]
    out_share = np.array([np.mean(rooms[:n][lab == k] != start) if (lab == k).any() else np.nan for k in range(K)])
    print(
        f"{a.run}: epoch {now}, {h.n} attempted pairs (epochs {int(epochs.min())}-{int(epochs.max())}), K = {K}, "
        f"l = {window}, bandit {ClusterSampling(mode).value} (T = {cfg.grim.temperature})"
    )
    print(
        "\n| cluster | states | outside start room | attempts | entries (attempts) | oldest entry's age "
        "| entries (calendar) | ALP (attempts) | ALP (calendar) | P (attempts) | P (calendar) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for k in np.argsort(-(now - np.where(oldest > 0, oldest, now))):  # oldest history first
        age = now - oldest[k] + 1 if oldest[k] else 0
        print(
            f"| {k} | {g.sizes[k]} | {out_share[k]:.3f} | {int(np.sum(clusters == k))} | "
            f"{readings['attempts'][1][k]} | {age} | {readings['calendar'][1][k]} | {alp['attempts'][k]:.3f} | "
            f"{alp['calendar'][k]:.3f} | {probs['attempts'][k]:.3f} | {probs['calendar'][k]:.3f} |"
        )
    logged = next((r for r in runs.read_cluster_records(a.run / runs.CLUSTERS)[0] if r.epoch == now), None)
    if logged is not None and logged.alp_paper is not None and a.window in (0, cfg.grim.window):
        diff = np.abs(np.asarray(logged.alp_paper) - alp["attempts"]).max()
        print(f"\nthe attempts reading against the run's own alp_paper of epoch {now}: largest difference {diff:.2e}")
    old = (oldest > 0) & (now - oldest + 1 > window)  # histories reaching back past the window
    tv = 0.5 * np.abs(probs["attempts"] - probs["calendar"]).sum()
    print(
        f"\ntotal-variation distance between the two bandits: {tv:.3f}; {int(old.sum())} of {K} clusters' "
        f"histories reach back past {window} epochs (their bandit mass: {probs['attempts'][old].sum():.3f} "
        f"with attempts, {probs['calendar'][old].sum():.3f} by the calendar)"
    )


if __name__ == "__main__":
    main()
