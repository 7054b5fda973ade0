"""`grimgep archive`: a sweep's finished runs without checkpoints, and back."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from grimgep.suite import archive
from grimgep.training import runs


def fake_sweep(root: pathlib.Path) -> pathlib.Path:
    """sweep.json; a/seed0 finished (with checkpoints and a lock), a/seed1 unfinished."""
    root.mkdir()
    (root / "sweep.json").write_text('{"experiment": "x"}\n')
    (root / "sweep.lock").write_text("123\n")
    for seed, done in ((0, True), (1, False)):
        d = root / "a" / f"seed{seed}"
        d.mkdir(parents=True)
        (d / runs.CONFIG).write_text(f'{{"seed": {seed}}}\n')
        (d / runs.METRICS).write_text("epoch,x\n1,0.5\n")
        (d / runs.CLUSTERS).write_text('{"epoch": 1}\n')
        (d / runs.CHECKPOINT).write_bytes(b"big" * 100)
        (d / runs.PREV_CHECKPOINT).write_bytes(b"big" * 100)
        (d / runs.LOCK).write_text("1\n")
        (d / "eval").mkdir()
        (d / "eval" / "e.png").write_bytes(b"png")
        if done:
            (d / runs.DONE).write_text("")
    return root


def files(root: pathlib.Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_archive_keeps_finished_runs_without_checkpoints(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    rep = archive.archive(sweep, dest)
    assert rep.copied_runs == ["a/seed0"] and rep.unfinished == ["a/seed1"] and rep.top_files == ["sweep.json"]
    run = {f"a/seed0/{f}" for f in (runs.CONFIG, runs.METRICS, runs.CLUSTERS, runs.DONE, "eval/e.png")}
    assert files(dest) == run | {"sweep.json"}
    assert rep.bytes == sum((sweep / f).stat().st_size for f in files(dest))
    again = archive.archive(sweep, dest)  # nothing new: nothing copied
    assert again.copied_runs == [] and again.already_there == ["a/seed0"] and again.top_files == []
    (sweep / "sweep.json").write_text('{"experiment": "x", "more": 1}\n')  # rewritten by every sweep call
    assert archive.archive(sweep, dest).top_files == ["sweep.json"]
    assert "more" in (dest / "sweep.json").read_text()


def test_archive_refuses_a_differing_run_file_and_writes_nothing_for_it(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    archive.archive(sweep, dest)
    (dest / "a/seed0" / runs.METRICS).write_text("epoch,x\n1,0.9\n")  # another run's numbers
    (dest / "a/seed0" / runs.CLUSTERS).unlink()
    with pytest.raises(runs.RunExistsError, match="metrics.csv exists and differs"):
        archive.archive(sweep, dest)
    assert (dest / "a/seed0" / runs.METRICS).read_text() == "epoch,x\n1,0.9\n"
    assert not (dest / "a/seed0" / runs.CLUSTERS).exists()  # checked before anything was written


def test_restore_brings_finished_runs_back_and_refuses_over_an_unfinished_one(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    archive.archive(sweep, dest)
    fresh = tmp_path / "fresh"
    rep = archive.restore(dest, fresh)
    assert rep.copied_runs == ["a/seed0"] and rep.top_files == ["sweep.json"]
    assert files(fresh) == files(dest)
    live = tmp_path / "live"
    (live / "a/seed0").mkdir(parents=True)
    (live / "a/seed0" / runs.CONFIG).write_text('{"seed": 0}\n')
    (live / "a/seed0" / runs.CHECKPOINT).write_bytes(b"partial")
    with pytest.raises(runs.RunExistsError, match="holds an unfinished run"):
        archive.restore(dest, live)


def test_archive_errors_say_what_to_give(tmp_path):
    with pytest.raises(runs.RunNotFoundError, match="does not exist"):
        archive.archive(tmp_path / "nope", tmp_path / "kept")
    (tmp_path / "empty").mkdir()
    with pytest.raises(runs.RunNotFoundError, match="holds no run folder"):
        archive.archive(tmp_path / "empty", tmp_path / "kept")
    with pytest.raises(runs.RunNotFoundError, match="no finished run"):
        archive.restore(tmp_path / "empty", tmp_path / "s")


@pytest.mark.integration
def test_a_restored_sweep_skips_its_archived_runs(tmp_path):
    cli = [sys.executable, "-m", "grimgep.cli"]
    out, kept = tmp_path / "sweep", tmp_path / "kept"
    args = [*cli, "sweep", "smoke-2d", "--out", str(out), "--epochs", "2", "--seeds", "1", "--backend", "local"]
    assert subprocess.run(args, capture_output=True, text=True, timeout=300).returncode == 0
    r = subprocess.run([*cli, "archive", str(out), str(kept)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "2 finished run(s) copied" in r.stdout, r.stderr
    assert not list(kept.rglob(runs.CHECKPOINT))
    fresh = tmp_path / "fresh"  # a new machine: only the archive survived
    r = subprocess.run([*cli, "archive", str(kept), str(fresh), "--restore"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    before = {p: p.read_text() for p in fresh.rglob(runs.METRICS)}
    r = subprocess.run([*args[:6], str(fresh), *args[7:]], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "(2 were already)" in r.stdout, r.stdout + r.stderr
    assert {p: p.read_text() for p in fresh.rglob(runs.METRICS)} == before  # skipped, not retrained
