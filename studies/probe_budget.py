"""The learnability probe against the budget: what the agent learns when goal choice is perfect.

    python studies/probe_budget.py run OUT [--seeds 2 | --seed K ...] [--jobs 2] [--only NAME ...]
    python studies/probe_budget.py report OUT [--docs docs/probe]

Every point is a `repro-2d` or `repro-3d` base config with ``probe=True`` (exploration goals
drawn by the env's ground truth over the test sets' regions, ``grimgep.training.probe``) and
OnlineRIG for HER and the reward VAE, changed only in the SAC budget: updates per epoch, batch
size, hidden widths, epochs (:data:`POINTS`). Each run evaluates every ``eval_every`` epochs, so
one run gives test success along its whole length: a point's curve is success against the
CPU-seconds spent so far (its ``wall_time`` column: one torch thread per run, two runs at a time
as in a sweep).

``run`` trains seed 0 of every point, then seed 1, ... (``--jobs`` at a time, one process per
run), each into ``OUT/<point>/seed<k>``. Re-running the same command skips finished runs and
resumes the others from their checkpoints; each invocation appends its wall time to
``OUT/wall.jsonl``.

``report`` reads the run folders only. It writes ``probe.png`` (success against CPU-hours per
point, mean and standard error over seeds, the targets drawn) and ``table.md`` into ``--docs``.
The targets (issue 20): 2D Object-room success of at least 0.2; 3D F1 at least 1.5 times
CountBased's at `repro-3d` (0.167 at epoch 100, ``docs/repro-3d``), i.e. 0.25.

Sizing (one process alone, one thread, this 2-core machine, steady epochs without VAE training):
the SAC phase of a 2D epoch took 1.9 s at 200 updates of batch 256 ([400, 300]), 13.5 s at 1000
of 256, 10.9 s at 500 of 1024 and 10.5 s at 1000 of 256 with [256, 256]; two runs at once each
go at a little over half that speed. The epochs below give every 2D point a similar cost.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing
import os
import pathlib
import socket
import sys
import time

import numpy as np


@dataclasses.dataclass(frozen=True)
class Point:
    """One budget: a base experiment and the SAC budget that replaces its own."""

    env: str  # "2d" (repro-2d's base), "2dv2" (the same on PlaygroundRGB-v2) or "3d" (repro-3d's)
    updates: int  # SAC updates per epoch
    batch: int  # SAC batch size
    widths: tuple[int, ...]  # hidden sizes of every SAC network
    epochs: int
    eval_every: int = 10

    @property
    def name(self) -> str:
        return f"{self.env}-u{self.updates}-b{self.batch}-w{'x'.join(map(str, self.widths))}-e{self.epochs}"

    def config(self, seed: int):
        from grimgep.suite import experiments

        base = experiments.get("repro-3d" if self.env == "3d" else "repro-2d").base()
        cfg = dataclasses.replace(
            base,
            env_id=ENV_IDS[self.env],
            probe=True,
            seed=seed,
            epochs=self.epochs,
            eval_every=self.eval_every,
            sac_updates_per_epoch=self.updates,
            torch_threads=1,
            buffer_capacity=PROBE_BUFFER[self.env],
            sampler=dataclasses.replace(base.sampler, name="onlinerig"),
            sac=dataclasses.replace(base.sac, batch_size=self.batch, hidden_sizes=self.widths),
        )
        cfg.validate()
        return cfg


#: Buffer of every probe run: long runs keep more of their history than `repro-2d`'s 10,000 states
#: (50,000 states: the last 100 epochs of 10 episodes of 51 frames; 345 MB of images).
PROBE_BUFFER = {"2d": 50_000, "2dv2": 50_000, "3d": 50_000}
ENV_IDS = {"2d": "grimgep/PlaygroundRGB-v1", "2dv2": "grimgep/PlaygroundRGB-v2", "3d": "grimgep/Explore3D-v1"}

POINTS: tuple[Point, ...] = (
    Point("2d", 200, 256, (400, 300), 600),  # repro-2d's budget per epoch, 600 epochs
    Point("2d", 1000, 256, (400, 300), 150),  # the paper's updates per epoch
    Point("2d", 500, 1024, (400, 300), 150),  # the paper's batch
    Point("2d", 1000, 256, (256, 256), 200),  # smaller networks
    Point("3d", 200, 256, (400, 300), 300),
    Point("3d", 1000, 256, (400, 300), 100),
    # PlaygroundRGB-v2 (the Object room's floor far from the Start room's, docs/probe): the paper's
    # updates per epoch, as long as 3D's point at the same budget
    Point("2dv2", 1000, 256, (400, 300), 100),
)

#: Targets of the probe (issue 20): 2D Object-room success; 3D F1, 1.5 x CountBased's 0.167 at repro-3d.
TARGETS = {"test_object": 0.2, "test_objects": 1.5 * 0.167}


def _train(cfg_dict: dict, run_dir: str, driver: tuple[str, int]) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from grimgep.suite.sweep import train_one

    return train_one(cfg_dict, run_dir, driver)  # the worker ends with the driver, as in `grimgep sweep`


def run(args: argparse.Namespace) -> None:
    from grimgep.training import config as config_mod
    from grimgep.training import runs

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = [p for p in POINTS if not args.only or p.name in args.only]
    if args.only and len(points) != len(args.only):
        raise SystemExit(f"--only: unknown points; choose from {[p.name for p in POINTS]}")
    jobs = []
    for seed in args.seed or range(args.seeds):  # seed-major: a stopped sweep holds the same seeds of every point
        for p in points:
            d = out / p.name / f"seed{seed}"
            if (d / runs.DONE).exists():
                continue
            jobs.append((p.name, seed, config_mod.to_dict(p.config(seed)), str(d)))
    t0 = time.time()
    print(f"{len(jobs)} runs to train or resume, {args.jobs} at a time", flush=True)
    failed = []
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(args.jobs, mp_context=ctx, max_tasks_per_child=1) as pool:
        driver = (socket.gethostname(), os.getpid())
        futures = {pool.submit(_train, cfg, d, driver): (name, seed) for name, seed, cfg, d in jobs}
        for fut in cf.as_completed(futures):
            name, seed = futures[fut]
            try:
                res = fut.result()
                print(f"{name}/seed{seed}: {res}", flush=True)
            except Exception as e:  # reported; re-running resumes it
                print(f"{name}/seed{seed}: FAILED {e!r}", flush=True)
                failed.append(f"{name}/seed{seed}")
    with open(out / "wall.jsonl", "a") as f:
        f.write(json.dumps({"start": t0, "seconds": time.time() - t0, "argv": sys.argv[1:]}) + "\n")
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)}; re-run the same command to resume them")


def curves(run_dirs: list[pathlib.Path], col: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluation rows of every run: epochs (E,), CPU-hours (S, E) and values (S, E), over the
    epochs every run has reached."""
    from grimgep.training import runs

    per = []
    for d in run_dirs:
        rows = [r for r in runs.read_metrics(d / runs.METRICS) if r.get(col, "") not in ("", "nan")]
        per.append({int(r["epoch"]): (float(r["wall_time"]) / 3600, float(r[col])) for r in rows})
    common = sorted(set.intersection(*(set(p) for p in per))) if per else []
    hours = np.array([[p[e][0] for e in common] for p in per])
    vals = np.array([[p[e][1] for e in common] for p in per])
    return np.array(common), hours, vals


def report(args: argparse.Namespace) -> None:
    from grimgep.suite.plots import _pyplot
    from grimgep.training import runs

    out, docs = pathlib.Path(args.out), pathlib.Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    panels = (("2d", "test_object", "2D Object-room success"), ("2d", "test_start", "2D Start-room success"))
    panels += (("3d", "test_objects", "3D test F1"),)
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.6))
    lines = [
        "| point | env | SAC updates x batch | widths | epochs | seeds | CPU-h per run (mean) | measure | "
        "last evaluation (mean ± std) | best evaluation of the seed mean | first CPU-h at the target |",
        "|---|---|---|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for ax, (env, col, title) in zip(axes, panels, strict=True):
        for p in (p for p in POINTS if p.env.startswith(env)):
            dirs = sorted(d for d in (out / p.name).glob("seed*") if (d / "metrics.csv").exists())
            if not dirs:
                continue
            epochs, hours, vals = curves(dirs, col)
            if not len(epochs):
                continue
            m = vals.mean(0)
            se = vals.std(0, ddof=1) / np.sqrt(len(vals)) if len(vals) > 1 else np.zeros_like(m)
            h = hours.mean(0)
            version = ENV_IDS[p.env].rsplit("-", 1)[1] + ", " if env == "2d" else ""
            ax.plot(h, m, label=f"{version}{p.updates}x{p.batch}, {'-'.join(map(str, p.widths))} ({len(vals)} seeds)")
            ax.fill_between(h, m - se, m + se, alpha=0.2)
            target = TARGETS.get(col)
            hit = np.flatnonzero(m >= target) if target is not None else []
            first = f"{h[hit[0]]:.2f} (epoch {epochs[hit[0]]})" if len(hit) else "not reached"
            done = [len(runs.read_metrics(d / runs.METRICS)) for d in dirs]
            lines.append(
                f"| {p.name} | {ENV_IDS[p.env].split('/')[1]} | {p.updates} x {p.batch} | "
                f"{'-'.join(map(str, p.widths))} | "
                f"{min(done)}/{p.epochs} | {len(vals)} | {h[-1]:.2f} | {col} | {vals[:, -1].mean():.3f} ± "
                f"{vals[:, -1].std(ddof=1) if len(vals) > 1 else 0:.3f} | {m.max():.3f} | "
                f"{first if target is not None else '-'} |"
            )
        if col in TARGETS:
            ax.axhline(TARGETS[col], color="k", ls="--", lw=0.8, label="target")
        ax.set_xlabel("CPU-hours per run (one thread)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Learnability probe: test success against budget (mean ± s.e. over seeds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(docs / "probe.png", dpi=110)
    wall = out / "wall.jsonl"
    if wall.exists():
        secs = [json.loads(line)["seconds"] for line in wall.read_text().splitlines() if line.strip()]
        lines += [
            "",
            f"Driver time: {sum(secs):.0f} s over {len(secs)} invocation(s) of `run` (drivers that ran side by "
            "side add up: this is not the sweep's wall time).",
        ]
    (docs / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--seeds", type=int, default=2, help="seeds 0 .. N-1")
    r.add_argument("--seed", type=int, action="append", default=[], help="these seeds instead (repeatable)")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--only", nargs="*", default=[], help="point names (default: all)")
    rep = sub.add_parser("report")
    rep.add_argument("out")
    rep.add_argument("--docs", default="docs/probe")
    args = p.parse_args()
    run(args) if args.cmd == "run" else report(args)


if __name__ == "__main__":
    main()
