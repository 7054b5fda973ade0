"""CPU seconds per epoch by phase, from a py-spy profile of a training run's process and its env workers.

    py-spy record --pid PID --subprocesses --rate 25 --duration 400 --format raw -o prof.txt
    python benchmarks/pyspy_phases.py prof.txt --epochs 29.3

``PID`` is a run's process (``grimgep train``, or a sweep's worker); py-spy samples it from outside,
so the run is not slowed, and ``--subprocesses`` follows its vector env's workers. The phase table
of ``metrics.csv`` times each phase by the wall clock of the run's own process, so the env workers'
CPU, spread over the cores while the process waits for them, is not in it. This counts both: each
sample of a thread that was not idle is one 1/rate of a second of CPU, put into the first phase whose
functions are on its stack. ``--epochs``: how many epochs the profile spans (its duration over the
run's seconds an epoch in those minutes, from ``metrics.csv``'s ``wall_time``). py-spy does not see
native threads (Mesa's rasterizer threads, torch's intra-op pool), only Python threads.
"""

from __future__ import annotations

import argparse
import collections
import pathlib

#: (phase, substrings of a stack's function names), first match wins: the training process's phases,
#: under both the older ``Trainer`` method names and the ``EpochPhases`` / ``record`` ones.
MAIN_PHASES = (
    ("checkpoint", ("save_checkpoint", "torch/serialization.py")),
    ("evaluation", ("evaluate",)),
    ("log", ("log_clusters", "cluster_record", "composition_sample")),
    ("SAC", ("train_sac",)),
    ("refresh", ("refresh_latents", "refresh_sampler", ".refresh (")),
    ("VAE", ("train_vae",)),
    ("sampler", ("add_states", "end_sampler_epoch", "sample_goals")),
    ("rollout", ("collect", "Rollouts.run")),
)
#: An env worker's parts (its stacks hold gymnasium's ``_async_worker``).
WORKER_PARTS = (
    ("render", ("FrameBuffer.", "_render_world", "render_obs", "ObjMesh.render")),
    ("TV texture", ("upload_texture",)),
    ("pipe", ("Connection.", "_ConnectionBase.", "ForkingPickler")),
)
#: Leaf functions of a thread that waits (py-spy keeps some of them when it cannot tell).
IDLE_LEAVES = ("watch", "Condition.wait", "Event.wait", "select", "poll (", "_poll", "accept", "_recv", "wait (")


def classify(frames: list[str]) -> tuple[str, str] | None:
    """``(process, phase)`` of one stack (root first), or None for a waiting thread."""
    if any(k in frames[-1] for k in IDLE_LEAVES):
        return None
    worker = any("_async_worker" in f for f in frames)
    for phase, keys in WORKER_PARTS if worker else MAIN_PHASES:
        if any(k in f for f in frames for k in keys):
            return ("env workers" if worker else "training process", phase)
    return ("env workers" if worker else "training process", "other")


def aggregate(lines: list[str]) -> collections.Counter:
    """Samples per ``(process, phase)`` of py-spy's raw lines (``frame;frame;... count``)."""
    out: collections.Counter = collections.Counter()
    for line in lines:
        line = line.rstrip("\n")
        if not line:
            continue
        stack, count = line.rsplit(" ", 1)
        key = classify(stack.split(";"))
        if key is not None:
            out[key] += int(count)
    return out


def table(counts: collections.Counter, rate: float, epochs: float) -> str:
    """A Markdown table: samples and CPU seconds an epoch per (process, phase), with each process's sum."""
    rows = ["| process | phase | samples | CPU s an epoch |", "|---|---|---:|---:|"]
    for proc in ("training process", "env workers"):
        mine = sorted(((k[1], v) for k, v in counts.items() if k[0] == proc), key=lambda kv: -kv[1])
        for phase, n in mine:
            rows.append(f"| {proc} | {phase} | {n} | {n / rate / epochs:.2f} |")
        total = sum(n for _, n in mine)
        rows.append(f"| {proc} | **all** | {total} | {total / rate / epochs:.2f} |")
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("profile", type=pathlib.Path, help="py-spy record --format raw output")
    ap.add_argument("--epochs", type=float, required=True, help="epochs the profile spans")
    ap.add_argument("--rate", type=float, default=25.0, help="py-spy's --rate (samples a second)")
    args = ap.parse_args()
    if args.epochs <= 0 or args.rate <= 0:
        ap.error("--epochs and --rate must be > 0")
    print(table(aggregate(args.profile.read_text().splitlines()), args.rate, args.epochs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
