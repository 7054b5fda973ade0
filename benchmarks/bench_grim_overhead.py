"""Time GRIMGEP adds to an epoch, next to the rest of the epoch, at several buffer sizes.

Run: ``.venv/bin/python benchmarks/bench_grim_overhead.py`` (the `paper` config; one run).

For each buffer size N the buffer is filled with random-policy PlaygroundRGB episodes (N
states), GRIMGEP's history holds the pairs a run would have by then (10 per epoch after the
10,000-step warm-up), and one epoch is timed twice in the same process:

* the rest of the epoch: a plain `paper` Trainer epoch (rollout, reward-VAE training on the
  steady schedule of 200 batches with the latent refresh, 1000 SAC updates of batch 1024);
* GRIMGEP's additions: ``Grimgep.update`` (clustering-VAE training on 100 batches, embedding all states,
  GMM fit by AIC over k in {1, 3, ..., 19} on a capped subsample, prediction for all states,
  ALP recomputation with the reward VAE) plus the sampling an epoch does through GRIMGEP
  (10 exploration goals, 200 VAE batches of 128, 1000 HER batches of 512 buffer goals).
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
import time

import numpy as np

from grimgep.grim.wrapper import Grimgep
from grimgep.training import config as config_mod
from grimgep.training.loop import Trainer


def fill(tr: Trainer, n_states: int) -> None:
    n = tr.parts.collector.n
    while tr.parts.buffer.n_states < n_states:
        ep = tr.parts.collector.run(None, tr.phases.seeds(n), tr.phases.rng)
        tr.phases.store(ep, goal_images=ep.last_obs)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--sizes", type=int, nargs="+", default=[10_000, 50_000, 100_000])
    p.add_argument("--skip-rest", action="store_true", help="time GRIMGEP only")
    args = p.parse_args()
    rows = []
    for size in args.sizes:
        cfg = config_mod.paper()
        cfg.sampler.name = "grim-onlinerig"
        cfg.buffer_capacity = size + 51
        cfg.eval_every = 10**9
        with tempfile.TemporaryDirectory() as d:
            tr = Trainer(cfg, pathlib.Path(d))
            tr.progress = False
            fill(tr, size)
            tr.parts.buffer.refresh_latents(tr.phases.encode)
            rng = np.random.default_rng(0)
            epochs_so_far = max(1, (size - cfg.warmup_steps) // (cfg.goals_per_epoch * 51))
            imgs = tr.parts.buffer.flat_obs()
            grim: Grimgep = tr.parts.sampler
            for ep in range(epochs_so_far):  # the (goal, last state) history of a run at this size
                g = rng.integers(len(imgs), size=cfg.goals_per_epoch)
                grim.history.add(
                    imgs[g], imgs[rng.integers(len(imgs), size=cfg.goals_per_epoch)], ep, grim.embedder.goal_cache(g)
                )
            grim.update(imgs, tr.phases.encode, rng)  # warm-up call
            t0 = time.perf_counter()
            grim.update(imgs, tr.phases.encode, rng)
            t_update = time.perf_counter() - t0
            tr.phases.epoch = cfg.start_exploration + 1
            grim.begin_epoch(tr.phases.epoch)
            t0 = time.perf_counter()
            grim.sample_goals(cfg.goals_per_epoch, rng)
            for _ in range(200):
                grim.sample(cfg.vae.batch_size, rng)
            for _ in range(cfg.sac_updates_per_epoch):
                grim.sample(int(cfg.sac.batch_size * cfg.her.buffer), rng)
            t_sample = time.perf_counter() - t0
            rest = float("nan")
            if not args.skip_rest:
                tr.parts.sampler = grim.inner  # the plain epoch of the underlying explorer
                tr.phases.epoch = 10  # steady VAE schedule: 200 batches
                t0 = time.perf_counter()
                tr.run_epoch()
                rest = time.perf_counter() - t0
            rows.append((size, epochs_so_far * cfg.goals_per_epoch, t_update, t_sample, rest))
            print(
                f"N={size}: update {t_update:.2f} s, sampling {t_sample:.2f} s, rest of epoch {rest:.1f} s", flush=True
            )
    print(
        "\n| stored states | history pairs | GRIMGEP update (s) | GRIMGEP sampling (s) | rest of epoch (s) "
        "| GRIMGEP share |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for size, pairs, up, sa, rest in rows:
        print(f"| {size:,} | {pairs:,} | {up:.2f} | {sa:.2f} | {rest:.1f} | {(up + sa) / (up + sa + rest):.1%} |")


if __name__ == "__main__":
    main()
