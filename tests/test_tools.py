"""`grimgep gallery` and `grimgep eval` on a tiny GRIMGEP run."""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from grimgep import config, gallery, runs
from grimgep.train import train

CLI = [sys.executable, "-m", "grimgep.cli"]


@pytest.fixture(scope="module")
def grim_run(tmp_path_factory) -> pathlib.Path:
    cfg = config.tiny()
    cfg = dataclasses.replace(cfg, epochs=3, sampler=dataclasses.replace(cfg.sampler, name="grim-countbased"))
    path = tmp_path_factory.mktemp("runs") / "grim"
    train(cfg, path, progress=False)
    return path


def test_gallery_rows_describe_the_checkpoint(grim_run: pathlib.Path) -> None:
    epoch, rows = gallery.cluster_rows(grim_run, per_cluster=4)
    ckpt = runs.load_checkpoint(grim_run)
    assert epoch == ckpt["epoch"] == 3
    images = ckpt["buffer"]["obs"].reshape(-1, *ckpt["buffer"]["obs"].shape[2:])
    labels = ckpt["grim"]["labels"][: len(images)]
    T1 = ckpt["buffer"]["obs"].shape[1]  # states per episode: the reset frame (step 0) is in no cluster
    assert np.all(labels[::T1] == -1)
    assert sum(r.size for r in rows) == len(images) - len(images) // T1 and len(rows) == len(ckpt["grim"]["sizes"])
    for r in rows:
        assert r.size == int(np.sum(labels == r.cluster))
        assert r.alp == pytest.approx(float(ckpt["grim"]["alp"][r.cluster]))
        # every shown member is a stored state of that cluster
        members = images[labels == r.cluster]
        for img in r.members:
            assert np.any(np.all(members == img, axis=(1, 2, 3)))
        if r.size:
            assert sum(r.composition.values()) == pytest.approx(1.0, abs=1e-3)


def test_gallery_cli_writes_png_and_never_overwrites(grim_run: pathlib.Path, tmp_path: pathlib.Path) -> None:
    out = tmp_path / "g.png"
    r = subprocess.run([*CLI, "gallery", str(grim_run), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert Image.open(out).size[0] > 200
    r = subprocess.run([*CLI, "gallery", str(grim_run), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode != 0 and "--overwrite" in r.stderr


def test_gallery_refuses_runs_without_clusters(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "plain"
    train(dataclasses.replace(config.tiny(), epochs=1), path, progress=False)
    with pytest.raises(ValueError, match="only grim-\\* runs"):
        gallery.cluster_rows(path)


def test_eval_matches_the_logged_test_metric(grim_run: pathlib.Path, tmp_path: pathlib.Path) -> None:
    r = subprocess.run([*CLI, "eval", str(grim_run), "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    last = runs.read_metrics(grim_run / runs.METRICS)[-1]
    for name in ("object", "start"):
        assert f"{name}: success {float(last['test_' + name]):.3f} over 25 goals (epoch 3)" in r.stdout
        img = Image.open(tmp_path / f"eval-epoch3-{name}.png")
        assert img.size[0] > 5 * 2 * 48  # 5 (goal | final) pairs per row
    bad = subprocess.run([*CLI, "eval", str(tmp_path / "nope")], capture_output=True, text=True)
    assert bad.returncode != 0 and "holds no config.json" in bad.stderr
