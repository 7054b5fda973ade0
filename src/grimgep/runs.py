"""Run folders: config, per-epoch metrics CSV, atomic checkpoints, no silent overwrite."""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import shutil
from typing import Any

import numpy as np
import torch

CONFIG = "config.json"
METRICS = "metrics.csv"
CHECKPOINT = "checkpoint.pt"
CLUSTERS = "clusters.jsonl"
DONE = "DONE"


class RunExistsError(FileExistsError):
    pass


def prepare_run_dir(path: pathlib.Path, *, resume: bool, overwrite: bool) -> bool:
    """Create or reuse a run folder. Returns True when a checkpoint is to be resumed.

    An existing non-empty folder is never replaced unless ``overwrite``; with ``resume`` it is
    continued from its checkpoint (or started afresh if it has none yet).
    """
    if resume and overwrite:
        raise ValueError("choose either --resume or --overwrite, not both")
    if path.exists() and any(path.iterdir()):
        if resume:
            if not (path / CONFIG).exists():
                raise RunExistsError(f"{path} exists but holds no {CONFIG}: it is not a grimgep run; pick another --run-dir")
            return (path / CHECKPOINT).exists()
        if not overwrite:
            raise RunExistsError(
                f"run folder {path} already exists; pass --resume to continue it, --overwrite to replace it, "
                "or choose another --run-dir"
            )
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    return False


def refuse_existing(paths: list[pathlib.Path], overwrite: bool) -> None:
    """Raise ``FileExistsError`` for the first of ``paths`` that exists, unless ``overwrite``."""
    clash = [p for p in paths if p.exists()]
    if clash and not overwrite:
        raise FileExistsError(f"{clash[0]} exists; pass --overwrite to replace it, or choose another --out")


class MetricsWriter:
    """Appends one CSV row per epoch; columns fixed by the first row written."""

    def __init__(self, path: pathlib.Path):
        self.path = path
        self.columns: list[str] | None = None
        if path.exists():
            with path.open() as f:
                header = f.readline().strip()
            self.columns = header.split(",") if header else None

    def truncate_after(self, epoch: int) -> None:
        """Drop rows of epochs > ``epoch`` (work after the last checkpoint, lost in a crash)."""
        if not self.path.exists():
            return
        rows = read_metrics(self.path)
        kept = [r for r in rows if int(float(r["epoch"])) <= epoch]
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            if self.columns:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(kept)
        os.replace(tmp, self.path)

    def write(self, row: dict[str, Any]) -> None:
        new = self.columns is None
        if new:
            self.columns = list(row)
        extra = [k for k in row if k not in self.columns]
        if extra:  # a run written by an earlier version, resumed: widen the header, old rows blank
            rows = read_metrics(self.path)
            self.columns += extra
            tmp = self.path.with_suffix(".tmp")
            with tmp.open("w", newline="") as f:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(rows)
            os.replace(tmp, self.path)
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            if new:
                w.writeheader()
            w.writerow({k: _fmt(row.get(k, "")) for k in self.columns})


class JsonLog:
    """One JSON object per line and epoch (GRIMGEP's per-cluster statistics)."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def write(self, record: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")

    def truncate_after(self, epoch: int) -> None:
        if not self.path.exists():
            return
        kept = [line for line in self.path.read_text().splitlines() if json.loads(line)["epoch"] <= epoch]
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text("".join(line + "\n" for line in kept))
        os.replace(tmp, self.path)


def read_jsonl(path: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line]


def _fmt(v: Any) -> Any:
    if isinstance(v, np.generic):  # numpy scalars are written as plain numbers, not "np.float64(...)"
        v = v.item()
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v


def read_metrics(path: pathlib.Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def save_checkpoint(run_dir: pathlib.Path, state: dict) -> None:
    """Write atomically: a crash mid-write leaves the previous checkpoint intact."""
    tmp = run_dir / (CHECKPOINT + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, run_dir / CHECKPOINT)


def load_checkpoint(run_dir: pathlib.Path, device: torch.device | str = "cpu") -> dict:
    return torch.load(run_dir / CHECKPOINT, map_location=device, weights_only=False)
