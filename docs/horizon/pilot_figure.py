"""The horizon pilot's figure and table, from its archived run folders and CPU log only.

    .venv/bin/python docs/horizon/pilot_figure.py docs/horizon/pilot [--out docs/horizon]

``PILOT`` holds ``pilot-200/`` and ``pilot-1000/`` (archived sweeps of `horizon-pilot-200` and
`horizon-pilot-1000`, CountBased seed 0) and ``cpu.log`` (``cpu-monitor.sh``: every minute, each
run's epochs logged and the CPU seconds of its process tree). Each epoch is placed at the CPU
time the run had used when that epoch's row was logged (linear between the monitor's samples),
so the two runs are compared at equal CPU, whatever else shared the cores. Writes
``pilot.png`` (test F1 against the floors; F1 by goal room; test episodes ending in the goal's
room; stored states and episodes outside the TV room; the TV share of goals; q_mean) and prints
a Markdown table at the CPU times both runs reached.
"""

from __future__ import annotations

import argparse
import csv
import pathlib

import numpy as np

from grimgep.envs.explore3d_floors import load_floors

RUNS = {200: "pilot-200/countbased-a1/seed0", 1000: "pilot-1000/countbased-a1/seed0"}
ROOMS = ("tv_room", "gallery", "office")


def metrics(path: pathlib.Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(open(path / "metrics.csv")))
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}


def trailing_mean(x: np.ndarray, k: int) -> np.ndarray:
    """Mean of the last ``k`` values at each point (fewer at the start) (n,)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - k, 0)
    return (c[i] - c[lo]) / (i - lo)


def cpu_hours(log: pathlib.Path, updates: int, epochs: np.ndarray) -> np.ndarray:
    """CPU hours at the end of each epoch (n,), interpolated from the monitor's (epochs, cpu) samples,
    summed over the stretches (the counter restarts with each resumed process)."""
    pts, offset, last = [(0, 0.0)], 0.0, 0.0
    for line in open(log):
        _, u, n, cpu = line.split()
        if int(u) != updates:
            continue
        cpu = float(cpu)
        if cpu < last:  # a new stretch: its process counts from 0 again
            offset += last
        last = cpu
        pts.append((int(n), offset + cpu))
    e, c = np.array(pts, float).T
    e, idx = np.unique(e, return_index=True)  # the first sample at each count of logged epochs
    return np.interp(epochs, e, c[idx]) / 3600


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pilot", type=pathlib.Path)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/horizon"))
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    floors = load_floors()
    data = {u: metrics(args.pilot / p) for u, p in RUNS.items()}
    hours = {u: cpu_hours(args.pilot / "cpu.log", u, d["epoch"]) for u, d in data.items()}
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    colors = {200: "tab:blue", 1000: "tab:red"}
    for u, d in data.items():
        h, ev = hours[u], ~np.isnan(d["test_objects"])
        kw = dict(color=colors[u], label=f"{u} SAC updates / epoch")
        axes[0, 0].plot(h[ev], d["test_objects"][ev], **kw)
        for room, ls in zip(ROOMS, ("-", "--", ":")):
            col = f"eval_objects_room_{room}"
            axes[0, 1].plot(h[ev], d[col][ev], color=colors[u], ls=ls, label=f"{u}: goals in {room}")
        axes[0, 2].plot(h[ev], d["eval_objects_in_goal_room"][ev], **kw)
        axes[1, 0].plot(h, 100 * d["stored_outside_start"], **kw)
        axes[1, 0].plot(h, 100 * d["stored_episodes_left_start"], color=colors[u], ls="--")
        axes[1, 1].plot(h, trailing_mean(d["goal_share_tv_on"], 20), **kw)
        axes[1, 2].plot(h, d["q_mean"], **kw)
    for name, label in (("start", "start pose"), ("best_single_pose", "best single pose")):
        axes[0, 0].axhline(floors.floor(name), color="0.4", ls=":", lw=0.8)
        axes[0, 0].annotate(
            label, (1.0, floors.floor(name)), xycoords=("axes fraction", "data"), ha="right", fontsize=7
        )
    axes[0, 2].axhline(6 / 20, color="0.4", ls=":", lw=0.8)
    axes[0, 2].annotate(
        "never leaving the TV room", (1.0, 0.3), xycoords=("axes fraction", "data"), ha="right", fontsize=7
    )
    titles = (
        ("test F1 (20 goals)", "F1"),
        ("test F1 by goal room", "F1"),
        ("test episodes ending in the goal's room", "share"),
        ("stored states (solid) / episodes (dashed) outside the TV room", "%"),
        ("goals showing the active TV (20-epoch mean)", "share"),
        ("q_mean", "Q"),
    )
    for ax, (t, y) in zip(axes.flat, titles):
        ax.set_title(t, fontsize=9)
        ax.set_xlabel("CPU hours")
        ax.set_ylabel(y)
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=6, ncol=2)
    fig.savefig(args.out / "pilot.png", dpi=110)
    print(f"wrote {args.out / 'pilot.png'}")
    print("\n".join(phase_table(data)))
    print()
    # the table at common CPU times
    top = min(h[-1] for h in hours.values())
    print(
        "| CPU hours | updates | epoch | F1 | TV room goals | Gallery goals | Office goals | in goal room | "
        "states outside TV room | episodes left it (stored) | TV share (20 ep.) | q_mean |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for t in [x for x in (0.5, 1.0, 1.5, 2.0) if x <= top] + [top]:
        for u, d in data.items():
            h = hours[u]
            ev = np.flatnonzero(~np.isnan(d["test_objects"]) & (h <= t + 1e-9))
            i, j = ev[-1], np.flatnonzero(h <= t + 1e-9)[-1]
            tv = np.mean(d["goal_share_tv_on"][max(0, j - 19) : j + 1])
            print(
                f"| {t:.2f} | {u} | {int(d['epoch'][j])} | {d['test_objects'][i]:.3f} | "
                + " | ".join(f"{d[f'eval_objects_room_{r}'][i]:.3f}" for r in ROOMS)
                + f" | {d['eval_objects_in_goal_room'][i]:.2f} | {100 * d['stored_outside_start'][j]:.1f}% | "
                f"{100 * d['stored_episodes_left_start'][j]:.1f}% | {tv:.3f} | {d['q_mean'][j]:.1f} |"
            )


PHASES = ("rollout", "vae", "refresh", "sac", "sampler", "log", "eval")


def phase_table(data: dict[int, dict[str, np.ndarray]]) -> list[str]:
    """Mean seconds per epoch of each phase (``time_*``) over stretches of epochs, per run; evaluation
    (every 10 epochs) spread over the epochs, as in the experiment's budget."""
    lines = [
        "| updates | epochs | " + " | ".join(PHASES) + " | non-SAC | non-SAC / SAC | wall per epoch |",
        "|---:|---|" + "---:|" * (len(PHASES) + 3),
    ]
    for u, d in data.items():
        top = int(d["epoch"].max())
        for lo, hi in ((11, 100), (101, 300), (301, top)):
            keep = (d["epoch"] >= lo) & (d["epoch"] <= hi)
            if hi < lo or not keep.any():
                continue
            t = {k: float(np.nansum(d[f"time_{k}"][keep]) / keep.sum()) for k in PHASES}
            non_sac = sum(v for k, v in t.items() if k != "sac")
            wall = np.diff(np.concatenate([[d["wall_time"][np.flatnonzero(keep)[0] - 1]], d["wall_time"][keep]]))
            lines.append(
                f"| {u} | {lo}-{min(hi, top)} | "
                + " | ".join(f"{t[k]:.2f}" for k in PHASES)
                + f" | {non_sac:.2f} | {non_sac / t['sac']:.2f} | {wall.mean():.2f} |"
            )
    return lines


if __name__ == "__main__":
    main()
