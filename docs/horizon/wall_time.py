"""The experiment's wall time, from the stretches `experiment-run.sh` logs (experiment-wall.log).

    .venv/bin/python docs/horizon/wall_time.py [docs/horizon/experiment-wall.log] [--now]

A stretch runs from a `start` line to the next line that ends it: `stretch ...` (ended with its
session, or stopped by hand) or `sweep exit`. A stretch still open at the end of the log is left
out, or counted up to now with `--now` (a stretch in progress). `end` lines (a run finished) end
no stretch: the other run goes on. Prints one line per stretch, then the total.

    .venv/bin/python docs/horizon/wall_time.py LOG --close EXP

prints the line that closes a stretch its session left open (`experiment-run.sh` appends it
before the next start): at its runs' last row when the machine lived on, else at the
repository's last commit.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import pathlib
import subprocess

LOG = pathlib.Path(__file__).with_name("experiment-wall.log")


@dataclasses.dataclass(frozen=True)
class Stretch:
    start: dt.datetime
    end: dt.datetime | None  # None: still open at the end of the log
    runs: str  # the `start` line's runs, e.g. "countbased-a1:3 grim-countbased-a1:2"

    def seconds(self, now: dt.datetime | None = None) -> float:
        end = self.end or now
        return 0.0 if end is None else (end - self.start).total_seconds()


def stamp(line: str) -> dt.datetime:
    return dt.datetime.strptime(line.split()[0], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.UTC)


def stretches(lines: list[str]) -> list[Stretch]:
    """Every stretch of the log, in order; a `start` inside an open stretch is an error (say where)."""
    out: list[Stretch] = []
    opened: tuple[dt.datetime, str] | None = None
    for n, line in enumerate(lines, 1):
        words = line.split()
        if len(words) < 2:
            continue
        if words[1] == "start":
            if opened is not None:
                raise ValueError(f"line {n}: a start inside the stretch of {opened[0]:%FT%TZ}; write its end first")
            opened = (stamp(line), " ".join(w for w in line.split("|")[0].split()[4:]))
        elif (words[1] == "stretch" or words[1:3] == ["sweep", "exit"]) and opened is not None:
            out.append(Stretch(opened[0], stamp(line), opened[1]))
            opened = None
    if opened is not None:
        out.append(Stretch(opened[0], None, opened[1]))
    return out


def closing_line(lines: list[str], last_write: dt.datetime | None, fallback: dt.datetime) -> str | None:
    """The line that closes a stretch its session left open, or None when the log's last stretch is closed.

    ``last_write``: when the stretch's runs last wrote a row (the newest ``metrics.csv`` of its sweep
    folders: the machine lived on, so the runs resume from their checkpoints); None when the folders
    are gone with the machine, and then ``fallback`` (the repository's last commit, about the
    session's end) stands in and the runs start again from epoch 0. A ``last_write`` before the
    stretch's start is no row of it: ``fallback`` too."""
    s = stretches(lines)
    if not s or s[-1].end is not None:
        return None
    if last_write is not None and last_write >= s[-1].start:
        return (
            f"{last_write:%FT%TZ} stretch ended with its session (closed by the next stretch from its runs' last "
            f"rows; the processes stopped, the disk and the sweep folders stayed): {s[-1].runs}; resumed from "
            "their checkpoints below"
        )
    return (
        f"{fallback:%FT%TZ} stretch ended with its session, and the machine did not outlive it (closed by the next "
        f"stretch: no row of its runs was left; the time is the repository's last commit, approximate): "
        f"{s[-1].runs} start again from epoch 0 below"
    )


def last_write(exp: pathlib.Path) -> dt.datetime | None:
    """When a run under the experiment folder ``exp`` last wrote a row (``sweep-*/*/seed*/metrics.csv``)."""
    times = [f.stat().st_mtime for f in exp.glob("sweep-*/*/seed*/metrics.csv")] if exp.is_dir() else []
    return dt.datetime.fromtimestamp(max(times), dt.UTC).replace(microsecond=0) if times else None


def last_commit(path: pathlib.Path) -> dt.datetime:
    """The commit time of the repository holding ``path``."""
    out = subprocess.run(
        ["git", "-C", str(path.parent), "log", "-1", "--format=%ct"], capture_output=True, text=True, check=True
    )
    return dt.datetime.fromtimestamp(int(out.stdout), dt.UTC)


def hours(seconds: float) -> str:
    m = round(seconds / 60)
    return f"{m // 60} h {m % 60:02d} min"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log", nargs="?", type=pathlib.Path, default=LOG)
    ap.add_argument("--now", action="store_true", help="count a stretch still open up to now")
    ap.add_argument(
        "--close",
        type=pathlib.Path,
        metavar="EXP",
        help="print the line that closes a stretch left open by its session (EXP: the experiment folder), if any",
    )
    a = ap.parse_args()
    if a.close is not None:
        if not a.log.exists():  # a new log: nothing open
            return
        line = closing_line(a.log.read_text().splitlines(), last_write(a.close), last_commit(a.log))
        if line:
            print(line)
        return
    now = dt.datetime.now(dt.UTC) if a.now else None
    total = 0.0
    for s in stretches(a.log.read_text().splitlines()):
        sec = s.seconds(now)
        total += sec
        end = f"{s.end:%FT%TZ}" if s.end else ("now (in progress)" if now else "open, not counted")
        print(f"{s.start:%FT%TZ} to {end}: {hours(sec)}  {s.runs}")
    print(f"total: {hours(total)} ({total / 3600:.2f} h)")


if __name__ == "__main__":
    main()
