"""What a SAC update costs inside the training loop against alone, side by side in one process.

    python benchmarks/bench_sac_in_loop.py RUN [--updates 200] [--rounds 4]

Loads the run folder's checkpoint into its Trainer (its envs start, then idle) with one torch
thread, and alternates, ``--rounds`` times, three timings of ``--updates`` updates each:
*alone*, a fresh SAC of the run's sizes on synthetic batches; *on HER batches*, the run's SAC on
batches drawn from its buffer beforehand (the draws timed apart, the goal sampler's share of
them too); *in the loop*, ``Trainer.train_sac`` (drawing and updating, as an epoch does). Prints
the median milliseconds per update of each and the ratios to *alone*. The run's SAC and
generator move on as training would; its folder is only read.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import torch

from grimgep.imgep.sac import SAC, SACBatch
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.loop import Trainer, sac_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=pathlib.Path)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = config_mod.load(args.run / runs.CONFIG)
    n, bs = args.updates, cfg.sac.batch_size
    times: dict[str, list[float]] = {"alone": [], "on HER batches": [], "in the loop": [], "HER draws": []}
    with tempfile.TemporaryDirectory() as tmp, Trainer(cfg, pathlib.Path(tmp)) as tr:
        tr.load_state_dict(runs.load_checkpoint(args.run))
        obs_dim, act_dim = tr.parts.sac.obs_dim, tr.parts.sac.act_dim
        fresh = SAC(obs_dim, act_dim, cfg.sac, torch.device("cpu"), seed=0)
        g = torch.Generator().manual_seed(0)

        def synthetic() -> SACBatch:
            return SACBatch(
                obs=torch.randn(bs, obs_dim, generator=g),
                actions=torch.rand(bs, act_dim, generator=g) * 2 - 1,
                rewards=-torch.rand(bs, generator=g),
                next_obs=torch.randn(bs, obs_dim, generator=g),
                dones=None,
            )

        for _ in range(args.rounds):
            batches = [synthetic() for _ in range(n)]
            t0 = time.perf_counter()
            fresh.update_many(iter(batches))
            times["alone"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            draw = tr.parts.sampler.sample
            her = [sac_batch(tr.parts.buffer.sample_her(bs, tr.phases.rng, cfg.her, draw)) for _ in range(n)]
            times["HER draws"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tr.parts.sac.update_many(iter(her))
            times["on HER batches"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tr.phases.train_sac(n)
            times["in the loop"].append(time.perf_counter() - t0)
    alone = statistics.median(times["alone"])
    print(f"{args.run}: batch {bs}, hidden {list(cfg.sac.hidden_sizes)}, {cfg.precision}, one thread, {n} updates")
    print("| timing | ms per update | vs alone |\n|---|---:|---:|")
    for k, v in times.items():
        med = statistics.median(v)
        print(f"| {k} | {1000 * med / n:.2f} | {med / alone:.2f} |")


if __name__ == "__main__":
    main()
