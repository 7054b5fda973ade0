"""Seconds per epoch by phase of a long run's steady state, for one or more package sources: a
finished run resumed from its checkpoint for a few more epochs.

    python benchmarks/bench_resume_phases.py RUN_DIR OUT [--epochs 31] [--src NAME=DIR ...]

For each source in turn (``NAME=DIR``: ``DIR`` holds the ``grimgep`` package, e.g. a ``git
worktree``'s ``src``; default ``head=`` this checkout's), copies RUN_DIR's ``config.json``,
``metrics.csv``, ``clusters.jsonl`` and ``checkpoint.pt`` (not its ``DONE``) into ``OUT/NAME``,
resumes it ``--epochs`` epochs further with ``grimgep train --resume`` (``PYTHONPATH=DIR``), and
prints the mean seconds of each phase over the resumed epochs but the first (a checkpoint of an
older version renders its logged states' ground truth again then), the evaluation counted per epoch,
and the other phases' sum against SAC's. Sources run one after another, so each has the same
company; name the CPU and what ran beside it with the numbers. Reads only the resumed runs' logs.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np

from grimgep.training import runs

PHASES = ("time_rollout", "time_vae", "time_refresh", "time_sac", "time_sampler", "time_log", "time_eval")
COPIED = (runs.CONFIG, runs.METRICS, "clusters.jsonl", runs.CHECKPOINT)
ROOT = pathlib.Path(__file__).resolve().parents[1]


def resume(run_dir: pathlib.Path, out: pathlib.Path, src: pathlib.Path, epochs: int) -> list[dict]:
    """The rows of ``run_dir`` resumed ``epochs`` epochs further in ``out`` with the package in ``src``."""
    done = int(runs.read_metrics(run_dir / runs.METRICS)[-1]["epoch"])
    if not out.exists():
        out.mkdir(parents=True)
        for name in COPIED:
            if (run_dir / name).exists():
                shutil.copy2(run_dir / name, out / name)
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, "-m", "grimgep.cli", "train", "--run-dir", str(out), "--resume"]
    subprocess.run([*cmd, "--epochs", str(done + epochs)], check=True, env=env)
    return [r for r in runs.read_metrics(out / runs.METRICS) if int(r["epoch"]) > done + 1]


def line(name: str, rows: list[dict]) -> str:
    mean = {p: float(np.mean([float(r[p] or 0.0) for r in rows])) for p in PHASES}
    non_sac = sum(v for p, v in mean.items() if p != "time_sac")
    epochs = f"{rows[0]['epoch']}-{rows[-1]['epoch']}"
    cells = " | ".join(f"{mean[p]:.2f}" for p in PHASES)
    return f"| {name} | {epochs} | {cells} | {non_sac:.2f} | {non_sac / mean['time_sac']:.2f} |"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=pathlib.Path, help="a finished or resumable run folder with its checkpoint.pt")
    ap.add_argument("out", type=pathlib.Path, help="a folder for the resumed copies (OUT/NAME each)")
    ap.add_argument("--epochs", type=int, default=31, help="epochs resumed; the first is left out of the means")
    ap.add_argument("--src", nargs="+", default=[f"head={ROOT / 'src'}"], help="NAME=DIR of each package source")
    a = ap.parse_args()
    if not (a.run_dir / runs.CHECKPOINT).exists():
        ap.error(f"{a.run_dir} has no {runs.CHECKPOINT}: give a sweep's run folder, not an archived one")
    if a.epochs < 2:
        ap.error(f"--epochs must be at least 2 (the first is left out), got {a.epochs}")
    sources = [s.split("=", 1) for s in a.src]
    if any(len(s) != 2 for s in sources):
        ap.error(f"--src takes NAME=DIR, got {a.src}")
    table = [
        "| source | epochs | rollout | VAE | refresh | SAC | sampler | log | evaluation | non-SAC | non-SAC / SAC |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, src in sources:
        table.append(line(name, resume(a.run_dir, a.out / name, pathlib.Path(src), a.epochs)))
        print("\n".join(table), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
