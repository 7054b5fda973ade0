"""The experiment's wall time, from the stretches `experiment-run.sh` logs (experiment-wall.log).

    .venv/bin/python docs/horizon/wall_time.py [docs/horizon/experiment-wall.log] [--now]

A stretch runs from a `start` line to the next line that ends it: `stretch ...` (ended with its
session, or stopped by hand) or `sweep exit`. A stretch still open at the end of the log is left
out, or counted up to now with `--now` (a stretch in progress). `end` lines (a run finished) end
no stretch: the other run goes on. Prints one line per stretch, then the total.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import pathlib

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


def hours(seconds: float) -> str:
    m = round(seconds / 60)
    return f"{m // 60} h {m % 60:02d} min"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log", nargs="?", type=pathlib.Path, default=LOG)
    ap.add_argument("--now", action="store_true", help="count a stretch still open up to now")
    a = ap.parse_args()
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
