"""Does upscaling Explore3D's frames before the backbone give GRIMGEP better clusters? Measured.

Run: ``.venv/bin/python studies/embedder_input_probe.py`` (CPU, about 5 minutes).

Draws ``--states`` Explore3D-v1 poses uniformly over the three rooms (position at least 0.4 m
from the walls, any heading) with the TV on with probability ``--tv-prob`` (a fresh TV image
each), renders them at 48x48, and labels them with the env's ground truth (TV on *and*
visible, room). For each backbone input side the pretrained embedder's pipeline then runs as
in training: EfficientNet-Lite0 features (ONNX Runtime, one thread) at that side, PCA to 25
dimensions, a full-covariance GMM with k = 25 (the paper's 3D setting), refit with
``--gmm-seeds`` seeds. Reported per side: images/s of the features, and the cluster quality
of :mod:`grimgep.training.ground_truth` (mean and range over GMM seeds): the share of TV-on states in
clusters at least 80% TV-on (and, looser, 50%), the largest TV-on share of any cluster, and the
room purity.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from sklearn.decomposition import PCA
from sklearn.mixture import GaussianMixture

import grimgep  # noqa: F401  (registers the envs)
from grimgep.envs.explore3d import LABELS
from grimgep.grim.clustering import backbone_features, load_backbone
from grimgep.training.ground_truth import cluster_quality


def states(n: int, tv_prob: float, seed: int):
    env = gym.make("grimgep/Explore3D-v1").unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rooms = env.room_objs
    imgs = np.empty((n, 48, 48, 3), np.uint8)
    vectors = np.empty((n, 4), np.float32)
    for i in range(n):
        room = rooms[rng.integers(len(rooms))]
        x = rng.uniform(room.min_x + 0.4, room.max_x - 0.4)
        z = rng.uniform(room.min_z + 0.4, room.max_z - 0.4)
        d = rng.uniform(0, 2 * np.pi)
        on = bool(rng.random() < tv_prob)
        img = env.tv_source.sample(rng) if on else None
        imgs[i] = env.render_state({"pos": np.array([x, 0.0, z]), "dir": d, "tv_on": on, "tv_image": img})
        vectors[i] = (x, z, d, on)
    _, labels = env.ground_truth_of_vectors(vectors)
    tv_on = labels[:, LABELS.index("tv_on")]
    room_idx = env.rooms_of_vectors(vectors)
    n_rooms = len(env.room_names)
    env.close()
    return imgs, tv_on, room_idx, n_rooms


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--states", type=int, default=3000)
    p.add_argument("--tv-prob", type=float, default=0.5)
    p.add_argument("--sizes", type=int, nargs="+", default=[48, 96, 224])
    p.add_argument("--gmm-seeds", type=int, default=3)
    p.add_argument("--k", type=int, default=25)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    imgs, tv_on, rooms, n_rooms = states(args.states, args.tv_prob, args.seed)
    print(
        f"{args.states} states rendered and labelled in {time.perf_counter() - t0:.0f} s: "
        f"{tv_on.mean():.1%} show the active TV; rooms {np.bincount(rooms, minlength=n_rooms).tolist()}"
    )
    cpu = torch.device("cpu")
    backbone = load_backbone("efficientnet-lite0", cpu, "onnx")
    print(
        "| backbone input | features images/s | TV-on states in clusters >= 80% TV-on | same, >= 50% "
        "| largest TV-on share of a cluster | room purity |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for size in args.sizes:
        t0 = time.perf_counter()
        f = backbone_features(backbone, imgs, cpu, 0 if size == 48 else size)
        speed = len(imgs) / (time.perf_counter() - t0)
        x = PCA(25, random_state=0).fit_transform(f)
        iso, iso50, top, pur = [], [], [], []
        for s in range(args.gmm_seeds):
            labels = GaussianMixture(args.k, covariance_type="full", reg_covar=1e-4, random_state=s).fit(x).predict(x)
            q = cluster_quality(labels, tv_on, rooms, args.k, n_rooms)
            iso.append(q["tv_isolation"]), pur.append(q["room_purity"]), top.append(q["tv_on_fraction"].max())
            iso50.append(cluster_quality(labels, tv_on, rooms, args.k, n_rooms, threshold=0.5)["tv_isolation"])

        def cell(v):
            return f"{np.mean(v):.3f} ({min(v):.3f}-{max(v):.3f})"

        print(f"| {size}x{size} | {speed:.0f} | {cell(iso)} | {cell(iso50)} | {cell(top)} | {cell(pur)} |")


if __name__ == "__main__":
    main()
