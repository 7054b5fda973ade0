"""How much the reward VAE's latents say about the state, per loss reading and beta.

Trains the reward VAE (or the clustering VAE) on random-action PlaygroundRGB-v1 frames from
episodes started at the reset or in a random room (``--rooms``), and reports the KL per image, the R^2 of a linear probe
from latent means to the gripper position and the accuracy of a linear classifier of the
category (start, object, tv_off, tv_on), both on held-out frames. A collapsed posterior gives KL ~ 0 and
R^2 ~ 0: its latent
reward then carries no information about where the gripper is.

    python studies/vae_beta_probe.py --rooms start --batches 400 1400 [--settings mean:20 sum:2 ...]
"""

from __future__ import annotations

import argparse
import dataclasses

import gymnasium as gym
import numpy as np
import torch

import grimgep  # noqa: F401
from grimgep.envs import playground as pg
from grimgep.imgep.vae import VAEConfig, VAETrainer, clustering_vae_config


def frames(n_steps: int, seed: int, random_room: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random-action frames (N, 48, 48, 3), gripper positions (N, 2), category indices (N,).

    Episodes start at the reset (the Start room, as the warm-up does) or, with ``random_room``,
    in a random room (set_state) so that all four categories occur."""
    env = gym.make("grimgep/PlaygroundRGB-v1").unwrapped
    rng = np.random.default_rng(seed)
    obs, grip, cat = [], [], []
    for t in range(n_steps):
        if t % 50 == 0:
            env.reset(seed=seed + t)
            if random_room:
                env.set_state(pg.PlaygroundState(room=int(rng.integers(3))))
        o, _, _, _, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        obs.append(o)
        grip.append(info["gripper"])
        cat.append(pg.CATEGORIES.index(info["category"]))
    return np.stack(obs), np.stack(grip), np.array(cat)


def probe_accuracy(z_tr, c_tr, z_te, c_te) -> float:
    """Held-out accuracy of a linear least-squares classifier of the category from latents."""
    A = np.column_stack([z_tr, np.ones(len(z_tr))])
    w, *_ = np.linalg.lstsq(A, np.eye(len(pg.CATEGORIES))[c_tr], rcond=None)
    pred = np.argmax(np.column_stack([z_te, np.ones(len(z_te))]) @ w, 1)
    return float(np.mean(pred == c_te))


def probe_r2(z_tr, y_tr, z_te, y_te) -> float:
    A = np.column_stack([z_tr, np.ones(len(z_tr))])
    w, *_ = np.linalg.lstsq(A, y_tr, rcond=None)
    pred = np.column_stack([z_te, np.ones(len(z_te))]) @ w
    return float(1 - ((pred - y_te) ** 2).sum() / ((y_te - y_te.mean(0)) ** 2).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[400, 1400])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument(
        "--settings",
        nargs="+",
        default=["mean:20", "mean:1", "mean:0.1", "mean:0.01", "mean:0.00029", "sum:20", "sum:2"],
        help="recon_reduction:beta pairs",
    )
    ap.add_argument(
        "--vae",
        choices=["reward", "clustering"],
        default="reward",
        help="the reward VAE (latent 16) or GRIMGEP's clustering VAE (latent 3)",
    )
    ap.add_argument(
        "--rooms",
        choices=["start", "random"],
        default="random",
        help="episodes start at the reset (Start room) or in a random room",
    )
    args = ap.parse_args()
    torch.set_num_threads(2)
    x_tr, y_tr, c_tr = frames(args.steps, 0, args.rooms == "random")
    x_te, y_te, c_te = frames(1000, 10_000, args.rooms == "random")
    arch = VAEConfig() if args.vae == "reward" else clustering_vae_config()
    settings = [(r, float(b)) for r, b in (s.split(":") for s in args.settings)]
    dev = torch.device("cpu")
    print(f"{args.vae} VAE; probes on held-out frames: R2 of the gripper position, accuracy of the category")
    print(f"{'recon':>5} {'beta':>8} {'batches':>7} {'KL/image':>9} {'mse/pixel':>9} {'grip R2':>8} {'cat acc':>8}")
    for red, beta in settings:
        cfg = dataclasses.replace(arch, beta=beta, recon_reduction=red)
        tr = VAETrainer(cfg, (48, 48, 3), dev, seed=0)
        rng = np.random.default_rng(0)
        done = 0
        for target in sorted(args.batches):
            st = tr.train_batches(x_tr[np.sort(rng.integers(len(x_tr), size=128))] for _ in range(target - done))
            done = target
            z_tr = tr.model.latent_means(x_tr, dev)
            z_te = tr.model.latent_means(x_te, dev)
            mse = st["recon"] / (6912 if red == "sum" else 1)
            print(
                f"{red:>5} {beta:>8g} {done:>7} {st['kl']:>9.4f} {mse:>9.5f} {probe_r2(z_tr, y_tr, z_te, y_te):>8.3f} "
                f"{probe_accuracy(z_tr, c_tr, z_te, c_te):>8.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
