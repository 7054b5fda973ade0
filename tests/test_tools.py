"""`grimgep gallery` and `grimgep eval` on a tiny GRIMGEP run."""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from grimgep.suite import evaluation, gallery
from grimgep.training import config, runs
from grimgep.training.epoch import EpochPhases
from grimgep.training.lifecycle import train

pytestmark = pytest.mark.integration  # trainings, subprocesses, MiniWorld or sweeps

CLI = [sys.executable, "-m", "grimgep.cli"]


#: What training's own evaluation gave per test set at the last epoch: (scores, final frames).
TRAINING_EVAL: dict[str, tuple[np.ndarray, np.ndarray]] = {}


@pytest.fixture(scope="module")
def grim_run(tmp_path_factory) -> pathlib.Path:
    cfg = config.tiny()
    cfg = dataclasses.replace(cfg, epochs=3, sampler=dataclasses.replace(cfg.sampler, name="grim-countbased"))
    path = tmp_path_factory.mktemp("runs") / "grim"
    original = EpochPhases.evaluate_set

    def recording(self, name, goals):
        out = original(self, name, goals)
        if self.epoch == cfg.epochs:
            TRAINING_EVAL[name] = (out.success, out.final_images)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(EpochPhases, "evaluate_set", recording)
        train(cfg, path, progress=False)
    return path


def test_gallery_rows_describe_the_checkpoint(grim_run: pathlib.Path) -> None:
    epoch, rows = gallery.cluster_rows(grim_run, per_cluster=4)
    ckpt = runs.load_checkpoint(grim_run)
    assert epoch == ckpt["epoch"] == 3
    images = ckpt["buffer"]["obs"].reshape(-1, *ckpt["buffer"]["obs"].shape[2:])
    labels = ckpt["sampler"]["labels"][: len(images)]
    T1 = ckpt["buffer"]["obs"].shape[1]  # states per episode: the reset frame (step 0) is in no cluster
    assert np.all(labels[::T1] == -1)
    assert sum(r.size for r in rows) == len(images) - len(images) // T1 and len(rows) == len(ckpt["sampler"]["sizes"])
    for r in rows:
        assert r.size == int(np.sum(labels == r.cluster))
        assert r.alp == pytest.approx(float(ckpt["sampler"]["alp"][r.cluster]))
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
    """``grimgep eval`` on the last checkpoint repeats training's evaluation exactly (the same
    final frame for every test goal, so the same successes and logged means), and it evaluates
    the checkpoint's policy: another policy in the checkpoint gives other final frames."""
    last = runs.read_metrics(grim_run / runs.METRICS)[-1]
    logged = {name: float(last["test_" + name]) for name in ("object", "start")}
    assert sum(logged.values()) > 0, f"the fixture run reaches no test goal ({logged}): the comparison would be 0 = 0"
    epoch, results = evaluation.evaluate_checkpoint(grim_run, progress=False)
    assert epoch == 3
    for res in results:
        assert res.success.mean() == logged[res.name]  # the logged value is repr(mean): exact
        scores, finals = TRAINING_EVAL[res.name]
        np.testing.assert_array_equal(res.success, scores)
        np.testing.assert_array_equal(res.final_images, finals)  # pixel for pixel: the same policy and seeds
    # the same run with a different policy (weights scaled: saturated actions) moves elsewhere
    other = tmp_path / "other"
    shutil.copytree(grim_run, other, ignore=shutil.ignore_patterns(runs.LOCK))
    ckpt = runs.load_checkpoint(other)
    ckpt["sac"]["policy"] = {k: v * 25 for k, v in ckpt["sac"]["policy"].items()}
    runs.save_checkpoint(other, ckpt)
    _, moved = evaluation.evaluate_checkpoint(other, progress=False)
    assert any((a.final_images != b.final_images).any() for a, b in zip(results, moved))
    r = subprocess.run([*CLI, "eval", str(grim_run), "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("object", "start"):
        assert f"{name}: success {logged[name]:.3f} over 25 goals (epoch 3)" in r.stdout
        img = Image.open(tmp_path / f"eval-epoch3-{name}.png")
        assert img.size[0] > 5 * 2 * 48  # 5 (goal | final) pairs per row
    bad = subprocess.run([*CLI, "eval", str(tmp_path / "nope")], capture_output=True, text=True)
    assert bad.returncode != 0 and "nope does not exist" in bad.stderr
    (tmp_path / "empty").mkdir()
    bad = subprocess.run([*CLI, "eval", str(tmp_path / "empty")], capture_output=True, text=True)
    assert bad.returncode != 0 and "holds no config.json" in bad.stderr


def test_version_is_the_distributions() -> None:
    import tomllib

    import grimgep

    root = pathlib.Path(__file__).resolve().parents[1]
    assert grimgep.__version__ == tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]


def test_figure_titles_name_runs_without_machine_paths(tmp_path) -> None:
    from grimgep.suite.plots import run_label

    run = tmp_path / "sweeps" / "repro-2d" / "grim-countbased-a1" / "seed0"
    assert run_label(run) == "repro-2d/grim-countbased-a1/seed0"
    assert not run_label(run).startswith("/") and str(tmp_path) not in run_label(run)
    assert run_label("run") == "/".join(pathlib.Path("run").resolve().parts[-3:])


def test_rooms_reads_where_the_agent_went_from_the_checkpoint(grim_run: pathlib.Path, tmp_path: pathlib.Path) -> None:
    """``grimgep rooms``: a run's row is :func:`summary` of its stored states' rooms, the rooms one
    per stored state of the checkpoint; --out is never overwritten; an archive (no checkpoint) is refused."""
    from grimgep.suite import rooms

    ckpt = runs.load_checkpoint(grim_run)
    state_rooms, n_episodes, names = rooms.rooms_of_run(grim_run)
    assert len(state_rooms) == int(ckpt["truth"]["n_states"]) and n_episodes == int(ckpt["buffer"]["n_episodes"])
    assert set(np.unique(state_rooms)) <= set(range(len(names)))
    s = rooms.summary(state_rooms, n_episodes, names, ("object",))
    out = tmp_path / "rooms.md"
    r = subprocess.run(
        [*CLI, "rooms", str(grim_run.parent), "--room", "object", "--out", str(out)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    (row,) = [line for line in r.stdout.splitlines() if line.startswith(f"| {grim_run.parent.name}/grim |")]
    assert f"| 3 | {s.states} | {s.episodes} | " in row
    assert " | ".join(f"{s.share[n]:.4f}" for n in names) + f" | {s.reaching['object']:.3f} |" in row
    assert row.endswith(f"| {s.episodes_leaving:.3f} (start: {s.start_room}) |")
    assert out.read_text() == r.stdout.split("wrote ")[0]
    again = subprocess.run([*CLI, "rooms", str(grim_run), "--out", str(out)], capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr
    archive = tmp_path / "archive" / "grim"
    shutil.copytree(grim_run, archive, ignore=shutil.ignore_patterns("checkpoint*", runs.LOCK))
    none = subprocess.run([*CLI, "rooms", str(archive.parent)], capture_output=True, text=True)
    assert none.returncode != 0 and "archives keep no checkpoint" in none.stderr
