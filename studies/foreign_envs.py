"""The table of docs/extending/environment.md: runs on envs this project did not write, from their folders.

    grimgep train tiny --env-id MiniWorld-FourRooms-v0 --max-episode-steps 50 \\
        --sampler.name grim-countbased --epochs 30 --run-dir runs/fourrooms
    grimgep train tiny --env-id CarRacing-v3 --max-episode-steps 50 \\
        --sampler.name grim-countbased --epochs 30 --run-dir runs/carracing
    python studies/foreign_envs.py runs/fourrooms runs/carracing

For each run folder: the env, the adapters its log names, epochs done, wall time, env steps,
the share of stored episodes that ended early (and how many of those terminated), and GRIMGEP's
last clustering (clusters, the bandit's largest probability, whether goals came by cluster).
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.snapshot import Snapshot


def summary(run_dir: pathlib.Path) -> dict:
    cfg = config_mod.load(run_dir / runs.CONFIG)
    rows = runs.read_metrics(run_dir / runs.METRICS)
    snap = Snapshot.from_dict(runs.load_checkpoint(run_dir))
    lengths = np.asarray(snap.buffer["lengths"])
    terminated = np.asarray(snap.buffer["terminated"])
    T = cfg.max_episode_steps
    last_clusters = runs.read_jsonl(run_dir / runs.CLUSTERS)[-1]
    return {
        "env": cfg.env_id,
        "done": (run_dir / runs.DONE).exists(),
        "epochs": int(rows[-1]["epoch"]),
        "wall_s": float(rows[-1]["wall_time"]),
        "env_steps": int(rows[-1]["env_steps"]),
        "episodes": len(lengths),
        "ended_early": float(np.mean(lengths < T)),
        "terminated": int(terminated.sum()),
        "mean_length": float(lengths.mean()),
        "clusters": int(last_clusters["n_clusters"]),
        "max_prob": float(max(last_clusters["probs"])),
        "active_epochs": sum(int(r["grim_active"]) for r in rows),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dirs", nargs="+", type=pathlib.Path)
    a = ap.parse_args()
    print(
        "| env | finished | epochs | wall (s) | env steps | episodes stored | ended early | terminated "
        "| mean length | clusters (last) | largest bandit p | epochs with goals by cluster |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for d in a.run_dirs:
        s = summary(d)
        print(
            f"| `{s['env']}` | {'yes' if s['done'] else 'no'} | {s['epochs']} | {s['wall_s']:.0f} | {s['env_steps']} "
            f"| {s['episodes']} | {100 * s['ended_early']:.0f}% | {s['terminated']} | {s['mean_length']:.1f} "
            f"| {s['clusters']} | {s['max_prob']:.2f} | {s['active_epochs']} |"
        )


if __name__ == "__main__":
    main()
