"""Reduced-config epoch time of every goal sampler, side by side, as ratios to OnlineRIG.

Run: ``.venv/bin/python benchmarks/bench_sampler_epochs.py [--preset repro-2d] [--rounds 3]``

One Trainer per sampler (the preset's base config, one torch thread as in a sweep) is warmed
up, moved to a steady epoch (past ``start_exploration`` and ``start_skew_epoch``), and then
the samplers take turns: each round runs one epoch of every sampler, so all of them see the
same machine state. Evaluation is excluded (it runs every ``eval_every`` epochs, the same for
all). Prints per-sampler mean epoch time, its phases, and the ratio to OnlineRIG's.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import tempfile
import time

import numpy as np

from grimgep.perf import tune_malloc
from grimgep.suite import experiments
from grimgep.training.loop import Trainer

PHASES = ("time_rollout", "time_vae", "time_sac", "time_sampler")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="repro-2d", choices=sorted(experiments.EXPERIMENTS))
    p.add_argument(
        "--samplers", nargs="+", default=["onlinerig", "skewfit", "countbased", "grim-skewfit", "grim-countbased"]
    )
    p.add_argument("--rounds", type=int, default=3, help="epochs timed per sampler")
    p.add_argument("--at-epoch", type=int, default=None, help="epoch to time from (default: steady phase)")
    args = p.parse_args()
    tune_malloc()
    base = experiments.get(args.preset).base()
    at = args.at_epoch if args.at_epoch is not None else max(base.start_exploration, base.sampler.start_skew_epoch) + 1
    with tempfile.TemporaryDirectory() as d:
        trainers = {}
        for name in args.samplers:
            cfg = dataclasses.replace(
                base, sampler=dataclasses.replace(base.sampler, name=name), eval_every=10**9, epochs=10**9
            )
            tr = Trainer(cfg, pathlib.Path(d) / name)
            tr.progress = False
            tr.phases.warmup()
            tr.phases.epoch = at
            tr.run_epoch()  # first epoch: GRIMGEP's first fit, caches
            trainers[name] = tr
        times = {n: [] for n in trainers}
        phases = {n: {k: [] for k in PHASES} for n in trainers}
        for _ in range(args.rounds):
            for name, tr in trainers.items():
                t0 = time.perf_counter()
                row = tr.run_epoch().row
                times[name].append(time.perf_counter() - t0)
                for k in PHASES:
                    phases[name][k].append(row[k])
    ref = np.mean(times.get("onlinerig", times[args.samplers[0]]))
    first = at + 2  # metrics.csv numbering: the untimed epoch is at + 1
    print(
        f"preset {args.preset} (torch threads {base.torch_threads}), epochs {first} to {first + args.rounds - 1} "
        "of each sampler (metrics.csv numbering)"
    )
    print("| sampler | epoch (s) | ratio to OnlineRIG | rollout | VAE + refresh | SAC | GRIMGEP |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name in trainers:
        ph = [np.mean(phases[name][k]) for k in PHASES]
        print(
            f"| {name} | {np.mean(times[name]):.2f} | {np.mean(times[name]) / ref:.2f} | "
            + " | ".join(f"{x:.2f}" for x in ph)
            + " |"
        )


if __name__ == "__main__":
    main()
