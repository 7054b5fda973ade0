"""Wall time of one training epoch of a preset, split by phase, on this machine.

Run: ``.venv/bin/python benchmarks/bench_epoch.py --preset paper --sampler onlinerig``
(``--preset`` also takes an experiment name, e.g. ``paper-3d``: that experiment's base config).

Builds the preset's Trainer, fills the buffer with its warm-up rollouts (the warm-up's VAE
training is cut to a few batches: it is a one-off cost, not part of an epoch), then times
epochs as if at ``--at-epoch`` (10 = Skew-Fit's steady schedule of 200 VAE batches, 0 = the
first 10 epochs' 1000 batches). Evaluation is excluded (it runs every ``eval_every`` epochs).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import tempfile
import time

from grimgep.perf import tune_malloc
from grimgep.suite import experiments
from grimgep.training import config as config_mod
from grimgep.training.loop import Trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--preset", default="paper", choices=sorted(config_mod.PRESETS) + sorted(experiments.EXPERIMENTS))
    p.add_argument("--sampler", default="onlinerig")
    p.add_argument("--alpha", type=float, default=None, help="sampler alpha (default -0.5; onlinerig -1)")
    p.add_argument("--at-epoch", type=int, default=10)
    p.add_argument("--epochs", type=int, default=1)
    p.add_argument("--device", default=None, help="override the preset's device (`cpu`, `cuda`, `auto`)")
    args = p.parse_args()
    tune_malloc()  # as the CLI does
    if args.preset in config_mod.PRESETS:
        cfg = config_mod.PRESETS[args.preset]()
    else:
        cfg = experiments.get(args.preset).base()
    alpha = args.alpha if args.alpha is not None else (-0.5 if args.sampler != "onlinerig" else -1.0)
    cfg.sampler = dataclasses.replace(cfg.sampler, name=args.sampler, alpha=alpha)
    cfg.vae_schedule.warmup = 5
    if args.device is not None:
        cfg.device = args.device
    cfg.eval_every = 10**9
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, pathlib.Path(d))
        tr.progress = False
        t0 = time.perf_counter()
        tr.warmup()
        print(
            f"warm-up rollouts ({cfg.warmup_steps} steps, {tr.buffer.n_states} states): "
            f"{time.perf_counter() - t0:.1f} s"
        )
        tr.epoch = args.at_epoch
        for _ in range(args.epochs):
            t0 = time.perf_counter()
            log = tr.run_epoch()
            row = log.row
            total = time.perf_counter() - t0
            work = total - row["time_log"]  # ground-truth logging is not part of the algorithm's epoch
            print(
                f"preset {args.preset}, sampler {args.sampler}, {tr.device}, epoch {row['epoch']}: {total:.1f} s "
                f"(rollout {row['time_rollout']:.1f}, VAE+refresh {row['time_vae']:.1f}, SAC {row['time_sac']:.1f}, "
                f"goal sampler {row['time_sampler']:.1f}, ground-truth logging {row['time_log']:.1f}); "
                f"the goal sampler's share of the epoch without logging: {row['time_sampler'] / work:.1%}"
            )
            if log.clusters is not None:  # GRIMGEP's clusters.jsonl line
                t = log.clusters["timings"]
                print("  GRIMGEP by phase (s): " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))


if __name__ == "__main__":
    main()
