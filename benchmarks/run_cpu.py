"""CPU seconds an epoch of a running training run: its own process and its env workers, apart.

    python benchmarks/run_cpu.py PID RUN_DIR [--seconds 240]

``PID``: the run's process (``grimgep train``, or a sweep's worker); ``RUN_DIR``: its run folder.
Reads the CPU time (user + system) of the process and of its child processes (the vector envs'
workers) from ``/proc`` twice, ``--seconds`` apart, and the run's epochs from its ``metrics.csv``,
and prints both per epoch, beside the wall clock. It only reads files, so the run is not slowed.

``metrics.csv`` times each phase by the wall clock of the run's own process; the env workers are
other processes, busy while the run waits for them in the rollout and the evaluation, so their
CPU shows there only as waiting, and with two runs sharing the cores it is taken from the other
run. Linux only.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import time

from grimgep.suite import reaper
from grimgep.training import runs


def parse_stat(text: str, ticks: int) -> tuple[int, float]:
    """``(parent pid, user + system CPU seconds)`` of one ``/proc/PID/stat`` line (``ticks`` a second):
    fields 4, 14 and 15 of proc(5)."""
    rest = reaper.stat_fields(text)
    return int(rest[1]), (int(rest[11]) + int(rest[12])) / ticks


def cpu_seconds(pid: int, proc: pathlib.Path = pathlib.Path("/proc")) -> tuple[float, float, int]:
    """``(the process's CPU seconds, its children's, how many children)`` of a live process."""
    ticks = os.sysconf("SC_CLK_TCK")
    own = parse_stat((proc / str(pid) / "stat").read_text(), ticks)[1]
    kids, n = 0.0, 0
    for p in proc.iterdir():
        if not p.name.isdigit():
            continue
        try:
            ppid, sec = parse_stat((p / "stat").read_text(), ticks)
        except (OSError, IndexError, ValueError):  # gone, or not a process line
            continue
        if ppid == pid:
            kids, n = kids + sec, n + 1
    return own, kids, n


def per_epoch(before: tuple, after: tuple, epochs: int, seconds: float) -> dict[str, float]:
    """CPU seconds an epoch of the process and its children, and wall seconds an epoch, between
    two ``(own, children, n)`` readings ``seconds`` apart over ``epochs`` epochs."""
    if epochs <= 0:
        raise ValueError("no epoch finished between the two readings: measure for longer (--seconds)")
    return {
        "process": (after[0] - before[0]) / epochs,
        "workers": (after[1] - before[1]) / epochs,
        "wall": seconds / epochs,
    }


def last_epoch(run_dir: pathlib.Path) -> int:
    rows = runs.read_metrics(run_dir / runs.METRICS)
    return int(rows[-1]["epoch"]) if rows else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pid", type=int, help="the run's process")
    ap.add_argument("run_dir", type=pathlib.Path, help="its run folder (metrics.csv)")
    ap.add_argument("--seconds", type=float, default=240.0, help="time between the two readings")
    args = ap.parse_args()
    if not (pathlib.Path("/proc") / str(args.pid)).exists():
        ap.error(f"no process {args.pid} (give the run's own process: ps aux | grep grimgep)")
    if not (args.run_dir / runs.METRICS).exists():
        ap.error(f"{args.run_dir} has no {runs.METRICS}: give the run folder of process {args.pid}")
    e0, a, t0 = last_epoch(args.run_dir), cpu_seconds(args.pid), time.perf_counter()
    time.sleep(args.seconds)
    e1, b, t = last_epoch(args.run_dir), cpu_seconds(args.pid), time.perf_counter() - t0
    r = per_epoch(a, b, e1 - e0, t)
    print(f"epochs {e0}-{e1} ({e1 - e0}) in {t:.0f} s, {b[2]} child processes")
    print("| process CPU s an epoch | env workers' CPU s an epoch | wall s an epoch |")
    print("|---:|---:|---:|")
    print(f"| {r['process']:.2f} | {r['workers']:.2f} | {r['wall']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
