"""End what a killed sweep driver leaves behind: its local Ray cluster's processes.

Run as a script (standard library only, no package import), started by the driver right after
``ray.init()``::

    python reaper.py DRIVER_PID

While the driver lives, it notes every descendant of the driver (Ray's gcs_server, raylet,
agents and workers) once a second. When the driver is gone it SIGKILLs those it noted that
still run (same pid and start time: a recycled pid is left alone), then exits. A driver that
ends normally has shut Ray down already, so nothing is left to kill.
"""

from __future__ import annotations

import os
import signal
import sys
import time


def stat_fields(text: str) -> list[str]:
    """The fields of one ``/proc/PID/stat`` line from the state (field 3) on.

    The command name (field 2) is in parentheses and may hold spaces and parentheses, so the
    fields are counted from its last ``)``: field ``k`` of proc(5) is ``stat_fields(text)[k - 3]``."""
    return text.rsplit(")", 1)[1].split()


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent pid, start time) of a process, None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = stat_fields(f.read())
    except OSError:
        return None
    return fields[0], int(fields[1]), int(fields[19])


def descendants(root: int) -> dict[int, int]:
    """``{pid: start time}`` of every live descendant of ``root``."""
    parents, starts = {}, {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None and st[0] != "Z":
                parents[int(name)], starts[int(name)] = st[1], st[2]
    out, todo = {}, [root]
    while todo:
        p = todo.pop()
        for child, parent in parents.items():
            if parent == p and child not in out:
                out[child] = starts[child]
                todo.append(child)
    return out


def reap(driver: int, period: float = 1.0) -> int:
    """Watch ``driver``; once it is gone, kill the descendants last seen. Returns how many."""
    seen: dict[int, int] = {}
    while (st := _stat(driver)) is not None and st[0] != "Z":
        seen.update(descendants(driver))
        seen.pop(os.getpid(), None)
        time.sleep(period)
    killed = 0
    for pid, start in seen.items():
        st = _stat(pid)
        if st is not None and st[2] == start and st[0] != "Z":
            try:
                os.kill(pid, signal.SIGKILL)
                killed += 1
            except OSError:
                pass
    return killed


if __name__ == "__main__":
    reap(int(sys.argv[1]))
