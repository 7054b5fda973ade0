"""GRIMGEP's recompute of its history's latents: every pair re-encoded (the code before
``ChunkedLatents``) against whole chunks kept while the reward VAE is unchanged, side by side.

    .venv/bin/python benchmarks/bench_history_latents.py [--epochs 200 600 1000] [--rounds 3]

At epoch E of a `horizon-3d` run the history holds 10 E (goal, last state) pairs, and every epoch
GRIMGEP encodes the goals and the last states with the reward VAE (rlkit's encoder, 48 x 48, one
torch thread). The VAE changes only every third epoch after epoch 10 (`repro-3d`'s schedule), so
in two of three epochs the whole chunks are kept and only the last, partial chunk (and a one-image
probe) is encoded. Prints, per E, the median seconds of: the full re-encode; the cached call in an
epoch the VAE did not change; in one it did (everything again); the mean over a 3-epoch cycle and
its ratio to the full re-encode. Both give the same bits (checked here too).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from grimgep.grim.wrapper import ChunkedLatents
from grimgep.imgep.config import VAEConfig
from grimgep.imgep.vae import ConvVAE


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--epochs", type=int, nargs="+", default=[200, 600, 1000])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    vae = ConvVAE(VAEConfig()).eval()
    cpu = torch.device("cpu")
    encode = lambda x: vae.latent_means(x, cpu)  # noqa: E731
    rng = np.random.default_rng(0)
    print(
        "| epoch | pairs | full re-encode (s) | kept chunks, VAE unchanged (s) | VAE changed (s) "
        "| 3-epoch mean (s) | ratio |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for epoch in args.epochs:
        n = 10 * epoch
        goals = rng.integers(0, 255, (n, 48, 48, 3), dtype=np.uint8)
        lasts = rng.integers(0, 255, (n, 48, 48, 3), dtype=np.uint8)
        full, kept, changed = [], [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            want = (encode(goals), encode(lasts))
            full.append(time.perf_counter() - t0)
            cache = (ChunkedLatents(), ChunkedLatents())
            t0 = time.perf_counter()
            got = (cache[0](encode, goals, n), cache[1](encode, lasts, n))  # after a VAE change: all chunks
            changed.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            again = (cache[0](encode, goals, n), cache[1](encode, lasts, n))  # the next epoch, same VAE
            kept.append(time.perf_counter() - t0)
            assert all(np.array_equal(a, b) for a, b in zip(want + want, got + again, strict=True))
        f, k, c = (statistics.median(x) for x in (full, kept, changed))
        cycle = (2 * k + c) / 3
        print(f"| {epoch} | {n} | {f:.3f} | {k:.3f} | {c:.3f} | {cycle:.3f} | {cycle / f:.2f} |")


if __name__ == "__main__":
    main()
