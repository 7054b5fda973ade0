"""A run on a real, small disk that fills up: a tmpfs too small for the run's third checkpoint.

    sudo .venv/bin/python dev/disk_full.py      # needs root (mount -t tmpfs)

Trains a `tiny` GRIM-CountBased run of 4 epochs into a tmpfs of ``--size`` MB (default 8: the
checkpoints grow with the buffer, about 2.5, 3.3 and 4 MB, and a new one is written beside the
last two), prints how it stops, checks that no partial file is left and the last checkpoint
loads, then enlarges the tmpfs (``mount -o remount``), resumes the run, and compares every
logged value but wall times with the same run trained uninterrupted on the ordinary disk.
``tests/test_disk_full.py`` injects the same error in every kind of write, without root.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "src"))

from grimgep.training import config as config_mod  # noqa: E402
from grimgep.training import runs  # noqa: E402
from grimgep.training.lifecycle import train  # noqa: E402


def cfg() -> config_mod.TrainConfig:
    c = config_mod.tiny()
    c.epochs, c.precision = 4, "fp32"
    c.sampler.name = "grim-countbased"
    return c


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_time" and not k.startswith("time_")} for r in rows]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=8, help="tmpfs size in MB while the run fills it")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        train(cfg(), tmp / "ref", progress=False)
        reference = runs.read_metrics(tmp / "ref" / runs.METRICS)
        disk = tmp / "disk"
        disk.mkdir()
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={args.size}m", "tmpfs", str(disk)], check=True)
        try:
            run = disk / "run"
            try:
                train(cfg(), run, progress=False)
                print(f"the run finished in {args.size} MB: give a smaller --size")
                return 1
            except runs.DiskFullError as e:
                print(f"stopped: {e}")
            left = sorted(p.name for p in run.iterdir())
            partial = [n for n in left if n.endswith(".tmp")]
            epoch = runs.load_checkpoint(run)["epoch"]
            rows = runs.read_metrics(run / runs.METRICS)
            print(f"files left: {left}; partial files: {partial or 'none'}")
            print(f"last checkpoint loads: epoch {epoch}; metrics rows: {[int(r['epoch']) for r in rows]}")
            subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
            train(cfg(), run, resume=True, progress=False)
            resumed = runs.read_metrics(run / runs.METRICS)
            same = strip(resumed) == strip(reference)
            n = sum(len(r) for r in strip(reference))
            print(
                f"resumed with space back: epochs {[int(r['epoch']) for r in resumed]}; "
                f"{'equal to' if same else 'DIFFERENT from'} the uninterrupted run ({n} values compared)"
            )
            return 0 if same and not partial else 1
        finally:
            subprocess.run(["umount", str(disk)], check=False)


if __name__ == "__main__":
    sys.exit(main())
