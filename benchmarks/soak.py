"""Soak: the process's memory (RSS) and seconds per epoch over a long `tiny` run, per sampler.

Run: ``.venv/bin/python benchmarks/soak.py --out OUT`` (defaults: 2,000 epochs of Skew-Fit and
CountBased, each with and without GRIMGEP (clustering VAE), and both GRIM runs again with
``--grim.history-epochs 100`` (the pairs of the last 100 epochs kept, the others forgotten), on
PlaygroundRGB-v1, one torch thread each, one run at a time, or ``--jobs`` at once;
``OUT/soak.jsonl`` holds every measurement and ``OUT/soak.png`` plots RSS and seconds per epoch,
with each phase's share, against the epoch). ``--default-caches`` runs the same with the CPU
kernel caches at the libraries' default size (1024 entries each, what grimgep used before
:func:`grimgep.perf.bound_kernel_caches`).

``--cause`` measures the cause alone: the reward VAE encodes 2, 4, ..., 1,398 frames in turn,
with the caches capped and at their default size.

Each run is its own process (an in-process Trainer without evaluation or checkpoints, so the
epochs measure training alone), so caches and allocator state are its own. Printed: RSS and the
mean epoch time at every ``--every``-th epoch, then per run the RSS slope over the second half
of the run (least squares, MB per epoch) next to what the stored performance history explains:
GRIMGEP keeps every attempted goal's image and the episode's last image (2 x 48 x 48 x 3 bytes),
its epoch (8 bytes) and, for the pretrained embedder, its cached backbone features (1280 x 4
bytes), ``goals_per_epoch`` of them per epoch; the history arrays grow by doubling, so the
allocated bytes step up rather than rise smoothly. Time: the slope of seconds per epoch over the
second half, and of the part of it GRIMGEP's update spends recomputing every stored pair's
performance with the reward VAE (the paper's rule, each epoch: it grows with the history).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile

import numpy as np

WORKER = r"""
import json, os, pathlib, sys, tempfile, time
import grimgep
from grimgep.training import config as C
from grimgep.training.loop import Trainer

def rss_mb():
    with open(f"/proc/{os.getpid()}/status") as f:
        return next(int(l.split()[1]) / 1024 for l in f if l.startswith("VmRSS"))

sampler, embedder, epochs, every, history_epochs = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
cfg = C.tiny()
cfg.sampler.name = sampler
cfg.grim.history_epochs = history_epochs
cfg.torch_threads = 1
cfg.epochs = cfg.eval_every = cfg.checkpoint_every = 10**9
if embedder == "pretrained":
    cfg.grim.clustering.embedder = "pretrained"
    cfg.grim.clustering.n_clusters = 3
    cfg.grim.clustering.pca_dim = 5
tr = Trainer(cfg, pathlib.Path(tempfile.mkdtemp()))
tr.progress = False
tr.phases.warmup()
t0, last = time.perf_counter(), 0
phases = {}
for e in range(1, epochs + 1):
    log = tr.run_epoch()
    for k, v in log.row.items():
        if k.startswith("time_"):
            phases[k] = phases.get(k, 0.0) + v
    for k, v in ((log.clusters or {}).get("timings") or {}).items():  # GRIMGEP's update, phase by phase
        phases["grim_" + k] = phases.get("grim_" + k, 0.0) + v
    if e % every == 0 or e == 1:
        t = time.perf_counter()
        row = {"epoch": e, "rss_mb": rss_mb(), "seconds_per_epoch": (t - t0) / (e - last)}
        row.update({k: v / (e - last) for k, v in phases.items()})  # each phase's mean over the interval
        print(json.dumps(row), flush=True)
        t0, last, phases = t, e, {}
print(json.dumps({"goals_per_epoch": cfg.goals_per_epoch, "image_bytes": cfg.image_size**2 * 3}), flush=True)
"""

FEATURES = 1280  # EfficientNet-Lite0's pooled features, float32

#: The cause, alone: the reward VAE encodes 2, 4, ..., 1,398 frames in turn (a new batch shape each
#: call, as GRIMGEP's growing history gives); prints the process's growth in MB.
GROWING = r"""
import os
import grimgep
import numpy as np, torch
from grimgep.imgep.vae import ConvVAE, reward_vae_config
def rss_mb():
    with open(f"/proc/{os.getpid()}/status") as f:
        return next(int(l.split()[1]) / 1024 for l in f if l.startswith("VmRSS"))
torch.set_num_threads(1)
vae = ConvVAE(reward_vae_config()).eval()
imgs = np.random.default_rng(0).integers(0, 255, (1400, 48, 48, 3), dtype=np.uint8)
start = rss_mb()
for n in range(2, 1400, 2):
    vae.latent_means(imgs[:n], torch.device("cpu"))
print(rss_mb() - start)
"""


def growing_batches(caps: str | None) -> float:
    env = dict(os.environ)
    for var in ("ONEDNN_PRIMITIVE_CACHE_CAPACITY", "LRU_CACHE_CAPACITY"):
        env.pop(var, None)
        if caps is not None:
            env[var] = caps
    out = subprocess.run([sys.executable, "-c", GROWING], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip())


def parse_spec(spec: str) -> tuple[str, str, int]:
    """``SAMPLER:EMBEDDER[:HISTORY_EPOCHS]`` -> (sampler, embedder, history_epochs; 0 = every pair kept)."""
    parts = spec.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and not parts[2].isdigit()):
        raise SystemExit(f"--runs: {spec!r} is not SAMPLER:EMBEDDER or SAMPLER:EMBEDDER:HISTORY_EPOCHS")
    return parts[0], parts[1], int(parts[2]) if len(parts) == 3 else 0


def run_name(sampler: str, embedder: str, history_epochs: int) -> str:
    if not sampler.startswith("grim-"):
        return sampler
    cap = f", history of the last {history_epochs} epochs" if history_epochs else ""
    return f"{sampler} ({embedder} embedder{cap})"


def run(
    sampler: str,
    embedder: str,
    history_epochs: int,
    epochs: int,
    every: int,
    default_caches: bool,
    out: pathlib.Path | None = None,
) -> tuple[list[dict], dict]:
    """One run in its own process. Each measurement is printed as it comes (and, with ``out``,
    appended to ``out/partial/<run>.jsonl``, so a run stopped before its end keeps what it measured)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if default_caches:
        env.update(ONEDNN_PRIMITIVE_CACHE_CAPACITY="1024", LRU_CACHE_CAPACITY="1024")
    name = run_name(sampler, embedder, history_epochs)
    partial = None
    if out is not None:
        (out / "partial").mkdir(parents=True, exist_ok=True)
        slug = re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-")
        partial = (out / "partial" / f"{slug}.jsonl").open("w")
    cmd = [sys.executable, "-c", WORKER, sampler, embedder, str(epochs), str(every), str(history_epochs)]
    lines = []
    # stderr into a file, not a pipe: a pipe nobody reads until stdout ends would block a chatty worker
    with tempfile.TemporaryFile("w+") as stderr:
        with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, env=env) as proc:
            for line in proc.stdout:
                if not line.startswith("{"):
                    continue
                r = json.loads(line)
                lines.append(r)
                if "epoch" in r:
                    rss, sec = r["rss_mb"], r["seconds_per_epoch"]
                    print(f"  {name}: epoch {r['epoch']}, RSS {rss:.0f} MB, {sec:.3f} s/epoch")
                if partial is not None:
                    partial.write(line)
                    partial.flush()
        stderr.seek(0)
        err = stderr.read()
    if partial is not None:
        partial.close()
    if proc.returncode:
        raise SystemExit(f"{sampler} ({embedder}) failed:\n{err[-3000:]}")
    return lines[:-1], lines[-1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--epochs", type=int, default=2000)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--out", type=pathlib.Path, help="write soak.jsonl and soak.png here")
    p.add_argument(
        "--runs",
        nargs="+",
        default=[
            "skewfit:vae",
            "grim-skewfit:vae",
            "countbased:vae",
            "grim-countbased:vae",
            "grim-skewfit:vae:100",
            "grim-countbased:vae:100",
        ],
        help="SAMPLER:EMBEDDER[:HISTORY_EPOCHS] (the embedder and --grim.history-epochs matter for grim-* samplers "
        "only; 0 or none keeps every pair, the paper's rule)",
    )
    p.add_argument("--jobs", type=int, default=1, help="runs at once, each its own process with one torch thread")
    p.add_argument("--default-caches", action="store_true", help="the kernel caches at 1024 entries each")
    p.add_argument("--cause", action="store_true", help="only the growing-batch-size measurement, capped and not")
    args = p.parse_args()
    if args.cause:
        print("reward VAE latent means of 2, 4, ..., 1398 frames in turn (699 batch shapes), one process each:")
        print("\n| kernel caches | process growth (MB) |\n|---|---:|")
        for label, caps in (("capped by grimgep (64 entries each)", None), ("libraries' default (1024 each)", "1024")):
            print(f"| {label} | {growing_batches(caps):.0f} |")
        return
    caches = "default kernel caches (1024 entries each)" if args.default_caches else "kernel caches capped (grimgep)"
    print(f"`tiny` on PlaygroundRGB-v1, {args.epochs} epochs, one torch thread, {caches}")
    if args.jobs > 1:
        print(f"{args.jobs} runs at once: each run's seconds are measured beside the others'")
    specs = [parse_spec(s) for s in args.runs]
    with concurrent.futures.ThreadPoolExecutor(max(args.jobs, 1)) as pool:  # each run is a subprocess
        results = list(pool.map(lambda s: run(*s, args.epochs, args.every, args.default_caches, args.out), specs))
    summary, times, measured = [], [], {}
    for (sampler, embedder, history_epochs), (rows, meta) in zip(specs, results, strict=True):
        name = run_name(sampler, embedder, history_epochs)
        measured[name] = rows
        print(
            f"\n{name}\n\n| epoch | RSS (MB) | seconds per epoch | of which GRIMGEP / sampler |\n|---:|---:|---:|---:|"
        )
        for r in rows:
            print(
                f"| {r['epoch']} | {r['rss_mb']:.0f} | {r['seconds_per_epoch']:.3f} | {r.get('time_sampler', 0):.3f} |"
            )
        half = [r for r in rows if r["epoch"] >= args.epochs // 2]
        slope = np.polyfit([r["epoch"] for r in half], [r["rss_mb"] for r in half], 1)[0] if len(half) > 1 else 0.0
        t_slope = (
            np.polyfit([r["epoch"] for r in half], [r["seconds_per_epoch"] for r in half], 1)[0]
            if len(half) > 1
            else 0.0
        )
        h_part = [r.get("grim_alp", 0.0) for r in half]
        h_slope = np.polyfit([r["epoch"] for r in half], h_part, 1)[0] if len(half) > 1 else 0.0
        times.append((t_slope, h_slope))
        per_goal = 2 * meta["image_bytes"] + 8 + (4 * FEATURES if embedder == "pretrained" else 0)
        history = (
            meta["goals_per_epoch"] * per_goal / 2**20 if sampler.startswith("grim-") and not history_epochs else 0.0
        )
        summary.append((name, rows[0]["rss_mb"], rows[-1]["rss_mb"], slope, history, per_goal))
    print(
        "\n| run | RSS epoch 1 (MB) | RSS last (MB) | RSS slope, 2nd half (MB/epoch) | history (MB/epoch) "
        "| bytes per goal | time slope, 2nd half (ms/epoch per 100 epochs) | of which the history's recompute |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for (name, first, last, slope, history, per_goal), (t_slope, h_slope) in zip(summary, times, strict=True):
        print(
            f"| {name} | {first:.0f} | {last:.0f} | {slope:.3f} | {history:.3f} | {per_goal if history else '-'} "
            f"| {1e5 * t_slope:.2f} | {1e5 * h_slope:.2f} |"
        )
    if args.out is not None:
        write_outputs(args.out, measured, caches)


def write_outputs(out: pathlib.Path, measured: dict[str, list[dict]], caches: str) -> None:
    """``soak.jsonl`` (one line per measurement, with its run) and ``soak.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    with (out / "soak.jsonl").open("w") as f:
        for name, rows in measured.items():
            for r in rows:
                f.write(json.dumps({"run": name, **r}) + "\n")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for name, rows in measured.items():
        ep = [r["epoch"] for r in rows]
        axes[0].plot(ep, [r["rss_mb"] for r in rows], label=name)
        axes[1].plot(ep, [r["seconds_per_epoch"] for r in rows], label=name)
        line = axes[2].plot(ep, [r.get("time_sampler", 0.0) for r in rows], label=name)[0]
        if any("grim_alp" in r for r in rows):  # the history's recompute (reward VAE on every pair), dashed
            axes[2].plot(ep, [r.get("grim_alp", 0.0) for r in rows], "--", color=line.get_color())
    titles = ("RSS (MB)", "seconds per epoch", "of which the sampler (GRIMGEP's update; dashed: history recompute)")
    for ax, t in zip(axes, titles, strict=True):
        ax.set_title(t, fontsize=9)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"soak: `tiny` runs, one process each, one torch thread, {caches}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "soak.png", dpi=120)
    print(f"wrote {out / 'soak.jsonl'}, {out / 'soak.png'}")


if __name__ == "__main__":
    main()
