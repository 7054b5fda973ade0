"""Wall time of one training epoch of a preset, split by phase, on this machine.

Run: ``.venv/bin/python benchmarks/bench_epoch.py --preset paper --sampler onlinerig``
(``--preset`` also takes an experiment name, e.g. ``paper-3d``: that experiment's base config).

Builds the preset's Trainer, fills the buffer with its warm-up rollouts (the warm-up's VAE
training is cut to a few batches: it is a one-off cost, not part of an epoch), then times
epochs as if at ``--at-epoch`` (10 = Skew-Fit's steady schedule of 200 VAE batches, 0 = the
first 10 epochs' 1000 batches). Evaluation is excluded (it runs every ``eval_every`` epochs).

``--precision fp32 bf16`` builds one Trainer per precision (same seed, same warm-up) and
alternates their epochs, then prints a Markdown table of the median epoch and phase times of
each and the ratio to the first.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import pathlib
import statistics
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
    p.add_argument("--precision", nargs="+", default=None, help="precisions to compare (default: the preset's)")
    p.add_argument("--torch-threads", type=int, default=None, help="override the preset's torch threads")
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
    if args.torch_threads is not None:
        cfg.torch_threads = args.torch_threads
    cfg.eval_every = 10**9
    cfg.eval_parallel = 1  # evaluation is not timed: one eval env (a MiniWorld env is a process of ~300 MB)
    precisions = args.precision or [str(cfg.precision)]
    phases = ("time_rollout", "time_vae", "time_refresh", "time_sac", "time_sampler", "time_log")
    times: dict[str, list[dict[str, float]]] = {pr: [] for pr in precisions}
    with contextlib.ExitStack() as stack:
        trainers = {}
        for pr in precisions:
            d = stack.enter_context(tempfile.TemporaryDirectory())
            tr = Trainer(dataclasses.replace(cfg, precision=pr), pathlib.Path(d))
            tr.progress = False
            t0 = time.perf_counter()
            tr.phases.warmup()
            print(
                f"{pr} ({tr.cfg.precision}): warm-up rollouts ({cfg.warmup_steps} steps, "
                f"{tr.parts.buffer.n_states} states): "
                f"{time.perf_counter() - t0:.1f} s",
                flush=True,
            )
            tr.phases.epoch = args.at_epoch
            trainers[pr] = tr
        for _ in range(args.epochs):
            for pr, tr in trainers.items():
                t0 = time.perf_counter()
                log = tr.run_epoch()
                row = log.row
                total = time.perf_counter() - t0
                work = total - row["time_log"]  # ground-truth logging is not part of the algorithm's epoch
                times[pr].append({"epoch": total, **{k: row[k] for k in phases}})
                print(
                    f"preset {args.preset}, sampler {args.sampler}, {tr.resolved.device}, {tr.cfg.precision}, "
                    f"epoch {row['epoch']}: "
                    f"{total:.1f} s (rollout {row['time_rollout']:.1f}, VAE {row['time_vae']:.1f}, refresh "
                    f"{row['time_refresh']:.1f}, SAC "
                    f"{row['time_sac']:.1f}, goal sampler {row['time_sampler']:.1f}, ground-truth logging "
                    f"{row['time_log']:.1f}); the goal sampler's share of the epoch without logging: "
                    f"{row['time_sampler'] / work:.1%}",
                    flush=True,
                )
                if log.clusters is not None:  # GRIMGEP's clusters.jsonl line
                    t = log.clusters["timings"]
                    print("  GRIMGEP by phase (s): " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))
    if len(precisions) > 1:
        med = {pr: {k: statistics.median(r[k] for r in rows) for k in rows[0]} for pr, rows in times.items()}
        first = precisions[0]
        print()
        print(f"{args.preset}, {args.sampler}, epochs from {args.at_epoch + 1}, median of {args.epochs} each:")
        print(
            "| precision | epoch (s) | speed-up | rollout | VAE + refresh | SAC | SAC speed-up "
            "| goal sampler | logging |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for pr, m in med.items():
            print(
                f"| {pr} | {m['epoch']:.1f} | {med[first]['epoch'] / m['epoch']:.2f} | {m['time_rollout']:.1f} "
                f"| {m['time_vae']:.1f} | {m['time_sac']:.1f} | {med[first]['time_sac'] / m['time_sac']:.2f} "
                f"| {m['time_sampler']:.1f} | {m['time_log']:.1f} |"
            )


if __name__ == "__main__":
    main()
