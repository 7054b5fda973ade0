"""Seconds per epoch by phase at the paper's horizon: CountBased and GRIM-CountBased on Explore3D-v1
with the paper's 10,000-step warm-up, two runs sharing the two cores (one torch thread each).

    python benchmarks/bench_horizon_phases.py OUT [--updates 200 1000] [--epochs 13]

For each number of SAC updates per epoch, runs ``grimgep sweep horizon-pilot-U --methods
countbased-a1 grim-countbased-a1 --seeds 1 --jobs 2 --backend local`` for ``--epochs`` epochs into
``OUT/U`` (re-running resumes, a finished sweep is only read), then prints a Markdown table per
method from the runs' ``metrics.csv``: the mean seconds of each phase over the early epochs
(2-10: 100 VAE batches each; epoch 1 holds the first evaluation's goal rendering) and over the
steady epochs (11 on: 75 VAE batches every third epoch), evaluation per evaluation, and the
non-SAC phases' sum against SAC's. Reads only the logs; name the CPU beside the numbers.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys

import numpy as np

from grimgep.training import runs

PHASES = ("time_rollout", "time_vae", "time_refresh", "time_sac", "time_sampler", "time_log")
METHODS = ("countbased-a1", "grim-countbased-a1")


def phase_means(rows: list[dict], epochs: range) -> dict[str, float]:
    """Mean seconds of each phase over the rows of ``epochs`` (evaluation excluded: per evaluation)."""
    chosen = [r for r in rows if int(r["epoch"]) in epochs]
    out = {p: float(np.mean([float(r[p]) for r in chosen])) for p in PHASES}
    out["non_sac"] = sum(v for p, v in out.items() if p != "time_sac")
    return out


def table(rows_by_method: dict[str, list[dict]], updates: int, last: int) -> str:
    lines = [
        f"| {updates} updates | epochs | rollout | VAE | refresh | SAC | sampler | log | non-SAC | "
        "non-SAC / SAC | evaluation |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for method, rows in rows_by_method.items():
        evals = [float(r["time_eval"]) for r in rows if r.get("test_success") not in ("", None)]
        for label, span in (("2-10", range(2, 11)), (f"11-{last}", range(11, last + 1))):
            if not any(int(r["epoch"]) in span for r in rows):
                continue
            m = phase_means(rows, span)
            cells = " | ".join(f"{m[p]:.2f}" for p in PHASES)
            lines.append(
                f"| {method} | {label} | {cells} | {m['non_sac']:.2f} | {m['non_sac'] / m['time_sac']:.2f} | "
                f"{np.mean(evals):.2f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--updates", type=int, nargs="+", default=[200, 1000])
    ap.add_argument("--epochs", type=int, default=13)
    args = ap.parse_args()
    for u in args.updates:
        out = args.out / str(u)
        cmd = [sys.executable, "-m", "grimgep.cli", "sweep", f"horizon-pilot-{u}", "--out", str(out)]
        cmd += ["--methods", *METHODS, "--seeds", "1", "--epochs", str(args.epochs), "--jobs", "2"]
        cmd += ["--backend", "local"]
        print("$", " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True)
        rows = {m: runs.read_metrics(out / m / "seed0" / runs.METRICS) for m in METHODS}
        print(table(rows, u, args.epochs), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
