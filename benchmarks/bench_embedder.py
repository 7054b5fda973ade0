"""Images per second of the pretrained embedder's backbone: PyTorch next to ONNX Runtime, one run.

Run: ``.venv/bin/python benchmarks/bench_embedder.py`` (CPU; ``--threads 1`` as in sweeps).

EfficientNet-Lite0 with global average pooling on random uint8 frames, scaled as the embedder
scales them, at each ``--sizes`` input side (48: the frames as they are; larger: bilinear
upscaling first, :attr:`ClusteringConfig.backbone_input`). The two paths alternate for
``--rounds`` rounds and the best round of each is kept; the table gives images/s, the ONNX /
PyTorch ratio, and the largest absolute difference between their features.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from grimgep.grim.clustering import backbone_features, load_backbone


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--sizes", type=int, nargs="+", default=[48, 96, 224])
    p.add_argument("--images", type=int, default=510, help="images per round (a paper epoch stores 510 states)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cpu = torch.device("cpu")
    paths = {
        "torch": load_backbone("efficientnet-lite0", cpu, "torch"),
        "onnx": load_backbone("efficientnet-lite0", cpu, "onnx"),
    }
    imgs = np.random.default_rng(0).integers(0, 256, (args.images, 48, 48, 3), dtype=np.uint8)
    print(
        f"EfficientNet-Lite0 features of {args.images} frames (48x48 stored), {args.threads} thread(s), "
        f"best of {args.rounds} rounds"
    )
    print("| backbone input | PyTorch images/s | ONNX Runtime images/s | ONNX / PyTorch | max abs difference |")
    print("|---|---:|---:|---:|---:|")
    for size in args.sizes:
        best = {k: 0.0 for k in paths}
        feats = {}
        for _ in range(args.rounds):
            for name, fn in paths.items():
                t0 = time.perf_counter()
                feats[name] = backbone_features(fn, imgs, cpu, 0 if size == 48 else size)
                best[name] = max(best[name], args.images / (time.perf_counter() - t0))
        diff = float(np.abs(feats["onnx"] - feats["torch"]).max())
        print(
            f"| {size}x{size} | {best['torch']:.0f} | {best['onnx']:.0f} | {best['onnx'] / best['torch']:.2f} "
            f"| {diff:.1e} |"
        )


if __name__ == "__main__":
    main()
