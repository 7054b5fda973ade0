"""A full disk (ENOSPC) while a run writes its checkpoint, a metrics row or a clusters.jsonl line:
the run stops with a message naming the folder and what to free, nothing is left half written,
the last checkpoint loads, and once there is space the resumed run equals an uninterrupted one.

The error is injected at the file level (a write that stores part of its data, then fails with
ENOSPC, as a full disk does); ``dev/disk_full.py`` does the same on a real, small tmpfs."""

from __future__ import annotations

import errno
import io
import pathlib

import pytest

from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train


class FullDisk:
    """From the ``nth`` time a file named ``name`` is opened for writing on (while armed), its first
    write stores half its bytes and every write raises ENOSPC, as on a disk that just filled up."""

    def __init__(self, monkeypatch, name: str, nth: int):
        self.name, self.nth, self.opened, self.armed = name, nth, 0, True
        original = pathlib.Path.open
        fault = self

        class Full(io.BufferedWriter):
            def write(self, b):
                data = bytes(b)
                super().write(data[: len(data) // 2])
                super().flush()
                raise OSError(errno.ENOSPC, "No space left on device")

        def open_(path, mode="r", *args, **kwargs):
            if path.name == fault.name and "b" in mode and ("w" in mode or "a" in mode):
                fault.opened += 1
                if fault.armed and fault.opened >= fault.nth:
                    return Full(io.FileIO(str(path), mode.replace("b", "")))
            return original(path, mode, *args, **kwargs)

        monkeypatch.setattr(pathlib.Path, "open", open_)


def cfg():
    c = config_mod.tiny()
    c.epochs, c.precision = 3, "fp32"
    c.sampler.name = "grim-countbased"  # writes clusters.jsonl too
    return c


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_time" and not k.startswith("time_")} for r in rows]


@pytest.mark.integration
@pytest.mark.parametrize("target", [runs.CHECKPOINT + ".tmp", runs.METRICS, runs.CLUSTERS])
def test_a_full_disk_stops_the_run_cleanly_and_it_resumes_the_same(tmp_path, monkeypatch, target):
    train(cfg(), tmp_path / "ref", progress=False)
    reference = runs.read_metrics(tmp_path / "ref" / runs.METRICS)
    run = tmp_path / "run"
    fault = FullDisk(monkeypatch, target, nth=2)  # the second write of that file: epoch 2's
    with pytest.raises(runs.DiskFullError) as info:
        train(cfg(), run, progress=False)
    msg = str(info.value)
    assert str(run) in msg and f"writing {target}" in msg and "no space left" in msg
    assert "--resume" in msg and "checkpoint.prev.pt" in msg and "MB free" in msg
    assert not list(run.glob("*.tmp")), "a partial file was left"
    ckpt = runs.load_checkpoint(run)  # the last good checkpoint loads
    assert ckpt["epoch"] == 1
    lines = (run / runs.METRICS).read_text().splitlines()
    assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines)  # no partial row
    if (run / runs.CLUSTERS).exists():
        runs.read_jsonl(run / runs.CLUSTERS)  # every line whole
    fault.armed = False  # space is back
    train(cfg(), run, resume=True, progress=False)
    resumed = runs.read_metrics(run / runs.METRICS)
    assert [int(r["epoch"]) for r in resumed] == [1, 2, 3]
    assert strip(resumed) == strip(reference)
    assert len(runs.read_jsonl(run / runs.CLUSTERS)) == len(runs.read_jsonl(tmp_path / "ref" / runs.CLUSTERS))


def test_an_append_that_fails_part_way_is_cut_back(tmp_path, monkeypatch):
    path = tmp_path / "log.jsonl"
    path.write_text('{"epoch": 1}\n')
    FullDisk(monkeypatch, "log.jsonl", nth=1)
    with pytest.raises(runs.DiskFullError, match="writing log.jsonl"):
        runs.JsonLog(path).write({"epoch": 2, "x": "y" * 100})
    assert path.read_text() == '{"epoch": 1}\n'
