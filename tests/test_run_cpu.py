"""benchmarks/run_cpu.py: /proc stat lines and per-epoch CPU, against hand values."""

from __future__ import annotations

import bench_modules
import pytest

rc = bench_modules.load("run_cpu")


def stat_line(pid: int, name: str, ppid: int, utime: int, stime: int) -> str:
    # fields 1-2, state, ppid, then fields 5-13 (9 of them), utime (14), stime (15), the rest
    return f"{pid} ({name}) R {ppid} " + " ".join(["0"] * 9) + f" {utime} {stime} 0 0 20 0 1 0"


def test_a_stat_line_gives_the_parent_and_user_plus_system_seconds():
    # a command name with spaces and parentheses: the fields are counted from its last ')'
    assert rc.parse_stat(stat_line(7, "python -c (x) y", 3, 250, 50), 100) == (3, 3.0)
    assert rc.parse_stat(stat_line(7, "a", 1, 1, 0), 100) == (1, 0.01)


def test_children_are_summed_from_a_proc_folder(tmp_path):
    for pid, ppid, u, s in [(10, 1, 500, 100), (11, 10, 30, 10), (12, 10, 60, 0), (13, 11, 999, 0)]:
        (tmp_path / str(pid)).mkdir()
        (tmp_path / str(pid) / "stat").write_text(stat_line(pid, "p", ppid, u, s))
    (tmp_path / "self").mkdir()  # not a process folder
    ticks = rc.os.sysconf("SC_CLK_TCK")
    own, kids, n = rc.cpu_seconds(10, tmp_path)
    assert (own, n) == (600 / ticks, 2)  # 13 is a grandchild, not counted
    assert kids == pytest.approx(100 / ticks)


def test_per_epoch_divides_by_the_epochs_between_readings():
    r = rc.per_epoch((10.0, 4.0, 20), (40.0, 10.0, 20), epochs=3, seconds=36.0)
    assert r == {"process": 10.0, "workers": 2.0, "wall": 12.0}
    with pytest.raises(ValueError, match="measure for longer"):
        rc.per_epoch((0.0, 0.0, 0), (1.0, 1.0, 0), epochs=0, seconds=5.0)


def test_the_reapers_fields_are_counted_from_the_last_parenthesis():
    from grimgep.suite import reaper

    f = reaper.stat_fields(stat_line(7, "x) (y", 3, 250, 50) + " 4242 0")  # fields 22 (start time), 23
    # proc(5) field k is f[k - 3]: state (3), parent (4), utime (14), stime (15), start time (22)
    assert (f[0], f[1], f[11], f[12], f[19]) == ("R", "3", "250", "50", "4242")
