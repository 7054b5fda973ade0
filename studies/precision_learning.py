"""Equal learning in fp32 and bf16: fixed-seed `quick` runs of OnlineRIG on PlaygroundRGB, compared.

    python studies/precision_learning.py run OUT [--seeds 4] [--epochs 100] [--jobs 2]
    python studies/precision_learning.py report OUT [--docs docs/precision]

``run`` trains ``grimgep train quick --sampler.name onlinerig --precision P --seed S`` for P in
fp32, bf16 and S in 0..seeds-1, each into ``OUT/P-seedS``, ``--jobs`` at a time with one torch
thread each (the sweeps' setting). Re-running the same command skips finished runs and resumes
the others from their checkpoints; each invocation appends its wall time to ``OUT/wall.jsonl``.

``report`` reads the run folders only: per epoch the Start-room and Object-room success and the
reward VAE's loss (epochs where it trained), mean and standard error over seeds for each
precision; at the last epoch and averaged over the last 5 evaluations, Welch's t-test between
fp32 and bf16; the median epoch time of each. It writes ``learning.png`` and ``table.md`` into
``--docs``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

PRECISIONS = ("fp32", "bf16")


def run_one(out: pathlib.Path, precision: str, seed: int, epochs: int) -> tuple[str, int]:
    run_dir = out / f"{precision}-seed{seed}"
    if (run_dir / "DONE").exists():
        return run_dir.name, 0
    cmd = [
        sys.executable,
        "-m",
        "grimgep.cli",
        "train",
        "quick",
        "--sampler.name",
        "onlinerig",
        "--precision",
        precision,
        "--seed",
        str(seed),
        "--epochs",
        str(epochs),
        "--torch-threads",
        "1",
        "--run-dir",
        str(run_dir),
    ]
    if run_dir.exists() and any(run_dir.iterdir()):
        cmd.append("--resume")
    with open(out / f"{run_dir.name}.log", "a") as log:
        res = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, OMP_NUM_THREADS="1"))
    return run_dir.name, res.returncode


def run(args: argparse.Namespace) -> None:
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    jobs = [(p, s) for s in range(args.seeds) for p in PRECISIONS]
    failed = []
    with cf.ThreadPoolExecutor(args.jobs) as pool:
        for name, rc in pool.map(lambda j: run_one(out, j[0], j[1], args.epochs), jobs):
            print(f"{name}: {'ok' if rc == 0 else f'exit {rc}'}", flush=True)
            if rc:
                failed.append(name)
    with open(out / "wall.jsonl", "a") as f:
        f.write(json.dumps({"start": t0, "seconds": time.time() - t0, "argv": sys.argv[1:]}) + "\n")
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)} (see their .log files); re-run the same command to resume")


def read_rows(run_dir: pathlib.Path) -> list[dict]:
    import csv

    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def series(rows: list[dict], col: str) -> tuple[np.ndarray, np.ndarray]:
    ep, val = [], []
    for r in rows:
        v = r.get(col, "")
        if v not in ("", "nan"):
            ep.append(int(r["epoch"]))
            val.append(float(v))
    return np.array(ep), np.array(val)


def report(args: argparse.Namespace) -> None:
    from scipy import stats

    from grimgep.suite.plots import _pyplot

    out, docs = pathlib.Path(args.out), pathlib.Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    runs = {p: sorted(out.glob(f"{p}-seed*")) for p in PRECISIONS}
    runs = {p: [r for r in rs if (r / "DONE").exists()] for p, rs in runs.items()}
    if not all(runs.values()):
        raise SystemExit(f"no finished runs of {[p for p, r in runs.items() if not r]} in {out}")
    cols = {"test_start": "Start-room success", "test_object": "Object-room success", "vae_loss": "reward VAE loss"}
    data = {p: [read_rows(r) for r in rs] for p, rs in runs.items()}
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(cols), figsize=(4.2 * len(cols), 3.3))
    lines = [
        f"Runs: {', '.join(f'{p}: {len(rs)} seeds' for p, rs in runs.items())}; `quick` OnlineRIG on "
        "PlaygroundRGB-v1, one torch thread each.",
        "",
        "| measure | fp32 (mean ± std) | bf16 (mean ± std) | Welch p |",
        "|---|---:|---:|---:|",
    ]
    for ax, (col, label) in zip(axes, cols.items(), strict=True):
        last, tail, whole = {}, {}, {}
        for p, color in zip(PRECISIONS, ("tab:blue", "tab:orange"), strict=True):
            per_seed = [series(rows, col) for rows in data[p]]
            epochs = per_seed[0][0]
            vals = np.stack([v for e, v in per_seed if len(v) == len(epochs)])  # (seeds, points)
            m, se = vals.mean(0), vals.std(0, ddof=1) / np.sqrt(len(vals)) if len(vals) > 1 else 0 * vals[0]
            ax.plot(epochs, m, color=color, label=f"{p} ({len(vals)} seeds)")
            ax.fill_between(epochs, m - se, m + se, color=color, alpha=0.25)
            last[p] = vals[:, -1]
            tail[p] = vals[:, -5:].mean(1)
            whole[p] = vals.mean(1)
        ax.set_xlabel("epoch")
        ax.set_title(label)
        if col == "vae_loss":
            ax.set_yscale("log")
        ax.legend(fontsize=8)
        for name, d in (
            (f"{label}, last epoch", last),
            (f"{label}, mean of the last 5 points", tail),
            (f"{label}, mean over the whole run", whole),
        ):
            same = np.all(d["fp32"] == d["fp32"][0]) and np.all(d["bf16"] == d["fp32"][0])
            p_val = float("nan") if same else stats.ttest_ind(d["fp32"], d["bf16"], equal_var=False).pvalue
            lines.append(
                f"| {name} | {d['fp32'].mean():.4g} ± {d['fp32'].std(ddof=1):.2g} "
                f"| {d['bf16'].mean():.4g} ± {d['bf16'].std(ddof=1):.2g} "
                f"| {'- (all values equal)' if same else f'{p_val:.3g}'} |"
            )
    fig.suptitle("fp32 vs bf16 (mean ± standard error over seeds)")
    fig.tight_layout()
    fig.savefig(docs / "learning.png", dpi=110)
    times = {p: np.median([float(r["time_sac"]) for rows in data[p] for r in rows]) for p in PRECISIONS}
    epoch_t = {
        p: np.median(np.concatenate([np.diff([float(r["wall_time"]) for r in rows]) for rows in data[p]]))
        for p in PRECISIONS
    }
    lines += [
        "",
        "| precision | median SAC phase per epoch (s) | median epoch, evaluation included (s) |",
        "|---|---:|---:|",
        *(f"| {p} | {times[p]:.2f} | {epoch_t[p]:.2f} |" for p in PRECISIONS),
    ]
    wall = out / "wall.jsonl"
    if wall.exists():
        secs = [json.loads(line)["seconds"] for line in wall.read_text().splitlines() if line.strip()]
        lines += ["", f"Wall time: {sum(secs):.0f} s in {len(secs)} stretch(es)."]
    (docs / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--seeds", type=int, default=4)
    r.add_argument("--epochs", type=int, default=100)
    r.add_argument("--jobs", type=int, default=2)
    rep = sub.add_parser("report")
    rep.add_argument("out")
    rep.add_argument("--docs", default="docs/precision")
    args = p.parse_args()
    run(args) if args.cmd == "run" else report(args)


if __name__ == "__main__":
    main()
