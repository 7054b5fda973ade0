"""Sweeps through the real entry point: Ray (local, 2 CPUs) and the process-pool backend."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from grimgep import experiments, runs, sweep

CLI = [sys.executable, "-m", "grimgep.cli", "sweep", "smoke-2d"]
RUN_DIRS = {f"{m}/seed{s}" for m in ("skewfit-a1", "grim-skewfit-a1") for s in (0, 1)}


def run_folders(out: pathlib.Path) -> set[str]:
    return {str(p.parent.relative_to(out)) for p in out.rglob(runs.CONFIG)}


def assert_complete(out: pathlib.Path, epochs: int, expected: set[str] = RUN_DIRS) -> None:
    assert run_folders(out) == expected  # none lost, none duplicated (no "seed0-2" folders)
    assert {p.name for p in out.iterdir() if p.is_dir()} == {d.split("/")[0] for d in expected}
    for d in expected:
        rows = runs.read_metrics(out / d / runs.METRICS)
        assert [int(r["epoch"]) for r in rows] == list(range(1, epochs + 1)), d  # every epoch exactly once
        assert (out / d / runs.DONE).exists()
    manifest = json.loads((out / "sweep.json").read_text())
    assert {k for k, v in manifest["runs"].items() if v["status"] == "done"} == expected


def test_ray_sweep_killed_then_rerun_completes_every_run(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "3", "--jobs", "1"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 240
    try:  # kill the whole sweep (driver and Ray) once one run is done and the next has started
        while time.time() < deadline and proc.poll() is None:
            done = [d for d in RUN_DIRS if (out / d / runs.DONE).exists()]
            started = [d for d in RUN_DIRS if (out / d / runs.CONFIG).exists() and d not in done]
            if done and started:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the sweep ended before it could be interrupted: " + proc.stderr.read().decode()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert 0 < len([d for d in RUN_DIRS if (out / d / runs.DONE).exists()]) < len(RUN_DIRS)
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "4/4 runs complete" in r.stdout
    assert_complete(out, 3)
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)  # nothing left to do
    assert again.returncode == 0 and "(4 were already)" in again.stdout


def test_local_backend_skips_done_runs_and_refuses_other_configs(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "2", "--backend", "local"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert_complete(out, 2)
    before = {d: (out / d / runs.METRICS).read_text() for d in RUN_DIRS}
    r = subprocess.run([*CLI, "--out", str(out), "--epochs", "3", "--backend", "local"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "holds a different config" in r.stderr
    assert {d: (out / d / runs.METRICS).read_text() for d in RUN_DIRS} == before  # nothing touched


def test_failing_run_is_retried_then_reported(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "2", "--seeds", "1", "--backend", "local", "--retries", "1"]
    expected = {"skewfit-a1/seed0", "grim-skewfit-a1/seed0"}
    assert subprocess.run(args, capture_output=True, text=True, timeout=300).returncode == 0
    bad = out / "skewfit-a1/seed0"
    (bad / runs.DONE).unlink()  # pretend it stopped mid-run, with a corrupt checkpoint
    (bad / runs.CHECKPOINT).write_bytes(b"not a checkpoint")
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1
    assert "failed: skewfit-a1/seed0" in r.stderr and "1/2 runs complete" in r.stdout
    entry = json.loads((out / "sweep.json").read_text())["runs"]["skewfit-a1/seed0"]
    assert entry["status"] == "failed" and entry["attempts"] == 2 and "Traceback" in entry["error"]
    (bad / runs.CHECKPOINT).unlink()  # fix the cause; the next call resumes that run only
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "(1 were already)" in r.stdout
    assert_complete(out, 2, expected)


def test_sweep_rejects_bad_options(tmp_path: pathlib.Path) -> None:
    r = subprocess.run([*CLI, "--out", str(tmp_path / "s"), "--seeds", "0"], capture_output=True, text=True)
    assert r.returncode != 0 and "--seeds must be > 0" in r.stderr
    r = subprocess.run([sys.executable, "-m", "grimgep.cli", "sweep", "nope"], capture_output=True, text=True)
    assert r.returncode != 0 and "quick-2d" in r.stderr


@pytest.mark.parametrize("cmd", ["train", "sweep", "plot", "table", "gallery", "eval", "rollout"])
def test_every_subcommand_has_help(cmd: str) -> None:
    r = subprocess.run([sys.executable, "-m", "grimgep.cli", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage" in r.stdout.lower()


def test_config_check_ignores_only_the_other_embedders_fields(tmp_path: pathlib.Path) -> None:
    """An older run's config.json lacks the pretrained embedder's newer fields: a run on the
    clustering VAE never reads them, so the sweep accepts it; a real difference is refused."""
    import json

    from grimgep import config as config_mod

    exp = experiments.get("smoke-2d")
    spec = sweep.plan(exp, tmp_path, None, None)[1]  # grim-skewfit, clustering VAE
    spec.path.mkdir(parents=True)
    d = config_mod.to_dict(spec.cfg)
    for k in ("backbone_runtime", "backbone_input"):
        del d["grim"]["clustering"][k]
    (spec.path / "config.json").write_text(json.dumps(d))
    sweep.check_config(spec)  # accepted
    d["grim"]["clustering"]["vae_batches_per_epoch"] += 1
    (spec.path / "config.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="different config"):
        sweep.check_config(spec)
    pre = dataclasses.replace(spec, cfg=dataclasses.replace(
        spec.cfg, grim=dataclasses.replace(spec.cfg.grim, clustering=dataclasses.replace(
            spec.cfg.grim.clustering, embedder="pretrained", backbone_input=96))))
    d = config_mod.to_dict(pre.cfg)
    d["grim"]["clustering"]["backbone_input"] = 0
    (spec.path / "config.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="different config"):
        sweep.check_config(pre)  # the pretrained embedder reads backbone_input
