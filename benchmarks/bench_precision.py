"""fp32 next to bf16 for the convolutional parts: the reward VAE and the pretrained embedder.

Run: ``.venv/bin/python benchmarks/bench_precision.py`` (CPU, one torch thread as in sweeps;
``--threads 2`` for one run alone). SAC's precision has its own benchmark (``bench_sac.py``).

Each row is one way to run the same work; the ways alternate for ``--rounds`` rounds in one
process after one untimed call each, and the best round of each is kept:

* reward VAE training step (``VAETrainer.train_batches``, the reward VAE's architecture, batch
  128 of 48x48 frames): float32; ``torch.autocast("cpu", bfloat16)`` around the step;
  the same with the model and the inputs in ``channels_last``;
* reward VAE inference: latent means of 2,048 frames (the refresh after each VAE training)
  under autocast, and Skew-Fit's ``log p(x)`` with K = 4 samples of 512 frames with its
  decoder under autocast (``decode_dtype``, what ``--precision bf16`` runs);
* the embedder backbone (EfficientNet-Lite0 features of 510 frames upscaled to 96x96, the
  ``paper`` epoch's new states): PyTorch float32, PyTorch under bf16 autocast in
  ``channels_last``, and ONNX Runtime float32 (the CPU default).

Printed: a Markdown table of milliseconds (or images/s) per way and the ratio to float32, and
for the bf16 ways the largest relative difference of their outputs from float32.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable

import numpy as np
import torch

from grimgep.imgep.config import VAEConfig
from grimgep.imgep.vae import VAETrainer, to_float
from grimgep.perf import tune_malloc


def best_seconds(fns: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    for fn in fns.values():
        fn()
    best = {k: float("inf") for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def autocast(on: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16) if on else contextlib.nullcontext()


def vae_rows(rounds: int, steps: int) -> list[tuple[str, float, float, str]]:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (steps, 128, 48, 48, 3), dtype=np.uint8)
    cpu = torch.device("cpu")
    trainers = {}
    for name, bf16, cl in (
        ("fp32", False, False),
        ("bf16 autocast", True, False),
        ("bf16 autocast, channels_last", True, True),
    ):
        tr = VAETrainer(VAEConfig(), (48, 48, 3), cpu, seed=0)
        if cl:
            tr.model.to(memory_format=torch.channels_last)

        def step(tr=tr, bf16=bf16):
            with autocast(bf16):
                tr.train_batches(iter(frames))

        trainers[name] = step
    best = best_seconds(trainers, rounds)
    rows = [
        (f"reward VAE training step, batch 128: {k}", v / steps * 1e3, best["fp32"] / v, "") for k, v in best.items()
    ]

    model = VAETrainer(VAEConfig(), (48, 48, 3), cpu, seed=0).model
    imgs = rng.integers(0, 256, (2048, 48, 48, 3), dtype=np.uint8)
    gen = torch.Generator().manual_seed(0)
    outs: dict[str, np.ndarray] = {}

    @torch.no_grad()
    def means(bf16: bool, key: str):  # ConvVAE.latent_means, with the means cast back to float32
        with autocast(bf16):
            outs[key] = model.encode(to_float(imgs, cpu))[0].float().numpy()

    def logpx(bf16: bool, key: str):  # the decoder under autocast (decode_dtype), as --precision bf16 runs it
        gen.manual_seed(0)
        outs[key] = model.log_px(
            imgs[:512], cpu, gen, num_samples=4, decode_dtype=torch.bfloat16 if bf16 else torch.float32
        )

    for label, fn in (("latent means of 2,048 frames", means), ("Skew-Fit log p(x), K = 4, 512 frames", logpx)):
        best = best_seconds({"fp32": lambda fn=fn: fn(False, "a"), "bf16": lambda fn=fn: fn(True, "b")}, rounds)
        err = np.abs(outs["b"] - outs["a"]).max() / max(np.abs(outs["a"]).max(), 1e-12)
        for k, v in best.items():
            note = f"max relative difference {err:.1e}" if k == "bf16" else ""
            rows.append((f"reward VAE {label}: {k}", v * 1e3, best["fp32"] / v, note))
    return rows


def embedder_rows(rounds: int) -> list[tuple[str, float, float, str]]:
    from grimgep.grim.clustering import backbone_features, efficientnet_lite0, load_backbone

    cpu = torch.device("cpu")
    net = efficientnet_lite0().eval().to(memory_format=torch.channels_last)

    @torch.no_grad()
    def bf16_backbone(x: torch.Tensor) -> torch.Tensor:
        with autocast(True):
            return net(x.contiguous(memory_format=torch.channels_last)).float()

    paths = {
        "PyTorch fp32": load_backbone("efficientnet-lite0", cpu, "torch"),
        "PyTorch bf16 autocast, channels_last": bf16_backbone,
        "ONNX Runtime fp32 (the CPU default)": load_backbone("efficientnet-lite0", cpu, "onnx"),
    }
    imgs = np.random.default_rng(1).integers(0, 256, (510, 48, 48, 3), dtype=np.uint8)
    feats: dict[str, np.ndarray] = {}

    def run(name):
        feats[name] = backbone_features(paths[name], imgs, cpu, 96)

    best = best_seconds({k: lambda k=k: run(k) for k in paths}, rounds)
    ref = feats["PyTorch fp32"]
    rows = []
    for k, v in best.items():
        err = np.abs(feats[k] - ref).max() / np.abs(ref).max()
        rows.append(
            (
                f"embedder, 510 frames at 96x96: {k}",
                len(imgs) / v,
                best["PyTorch fp32"] / v,
                f"max relative difference {err:.1e}",
            )
        )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--vae-steps", type=int, default=10, help="VAE training steps per timed round")
    p.add_argument("--no-embedder", action="store_true", help="skip the embedder (needs the `pretrained` extra)")
    args = p.parse_args()
    tune_malloc()
    torch.set_num_threads(args.threads)
    rows = vae_rows(args.rounds, args.vae_steps)
    if not args.no_embedder:
        rows += embedder_rows(args.rounds)
    print(
        f"\n{args.threads} torch thread(s), best of {args.rounds} rounds; "
        "VAE rows in ms per call, embedder rows in images/s"
    )
    print()
    print("| work: way | ms per call (VAE) or images/s (embedder) | speed-up over fp32 | note |")
    print("|---|---:|---:|---|")
    for name, value, ratio, note in rows:
        print(f"| {name} | {value:.1f} | {ratio:.2f} | {note} |")


if __name__ == "__main__":
    main()
