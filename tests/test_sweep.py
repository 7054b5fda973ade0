"""Sweeps through the real entry point: Ray (local, 2 CPUs) and the process-pool backend."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest
from procs import wait_until_gone

from grimgep.suite import experiments, sweep
from grimgep.training import runs

pytestmark = pytest.mark.integration  # trainings, subprocesses, MiniWorld or sweeps

CLI = [sys.executable, "-m", "grimgep.cli", "sweep", "smoke-2d"]
ONE_SEED = {"skewfit-a1/seed0", "grim-skewfit-a1/seed0"}  # what `--seeds 1` runs: the tests' smallest sweep


def run_folders(out: pathlib.Path) -> set[str]:
    return {str(p.parent.relative_to(out)) for p in out.rglob(runs.CONFIG)}


def assert_complete(out: pathlib.Path, epochs: int, expected: set[str]) -> None:
    assert run_folders(out) == expected  # none lost, none duplicated (no "seed0-2" folders)
    assert {p.name for p in out.iterdir() if p.is_dir()} == {d.split("/")[0] for d in expected}
    for d in expected:
        rows = runs.read_metrics(out / d / runs.METRICS)
        assert [int(r["epoch"]) for r in rows] == list(range(1, epochs + 1)), d  # every epoch exactly once
        assert (out / d / runs.DONE).exists()
    manifest = json.loads((out / "sweep.json").read_text())
    assert {k for k, v in manifest["runs"].items() if v["status"] == "done"} == expected


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_sweep_driver_killed_then_rerun_at_once_has_each_epoch_once(tmp_path: pathlib.Path, backend: str) -> None:
    """SIGKILL the sweep's driver alone, mid-run: its workers end on their own; the sweep re-run at
    once completes, and no run folder ever had two writers (each epoch logged exactly once)."""
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "4", "--seeds", "1", "--jobs", "1", "--backend", backend]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 240
    try:  # kill the driver once one run is done and the next has logged an epoch
        while time.time() < deadline and proc.poll() is None:
            done = [d for d in ONE_SEED if (out / d / runs.DONE).exists()]
            started = [
                d
                for d in ONE_SEED
                if d not in done and (out / d / runs.METRICS).exists() and runs.read_metrics(out / d / runs.METRICS)
            ]
            if done and started:
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the sweep ended before it could be interrupted: " + proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers must notice
        proc.wait()
        r = subprocess.run(args, capture_output=True, text=True, timeout=300)  # at once
        assert r.returncode == 0, r.stderr
        assert "2/2 runs complete" in r.stdout
        assert_complete(out, 4, ONE_SEED)
        assert wait_until_gone(proc.pid) == []  # pool workers, Ray tasks and Ray's daemons ended with it
        again = subprocess.run(args, capture_output=True, text=True, timeout=300)  # nothing left to do
        assert again.returncode == 0 and "(2 were already)" in again.stdout
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of the killed sweep
        except ProcessLookupError:
            pass


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_worker_killed_mid_run_is_retried_from_its_checkpoint(tmp_path: pathlib.Path, backend: str) -> None:
    """SIGKILL the worker process of one run while the driver lives: the driver books a lost
    worker, retries that run from its checkpoint, and every run completes once with each epoch
    logged once; the retry is in sweep.log and in the run's attempts."""
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "5", "--seeds", "1", "--jobs", "1", "--backend", backend]
    expected = ONE_SEED
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    victim, pid = None, None
    deadline = time.time() + 240
    try:  # kill the worker of the first run to have checkpointed 2 epochs
        while time.time() < deadline and proc.poll() is None and victim is None:
            for d in sorted(expected):
                m = out / d / runs.METRICS
                if not (out / d / runs.DONE).exists() and m.exists() and len(runs.read_metrics(m)) >= 2:
                    victim, pid = d, int((out / d / "run.lock").read_text())
                    break
            time.sleep(0.1)
        assert victim is not None, "no run reached epoch 2 while the sweep ran"
        os.kill(pid, signal.SIGKILL)  # the worker only; the driver goes on
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stderr
    assert "2/2 runs complete" in stdout
    assert_complete(out, 5, expected)
    manifest = json.loads((out / "sweep.json").read_text())["runs"]
    assert manifest[victim]["attempts"] == 2 and all(v["attempts"] == 1 for k, v in manifest.items() if k != victim)
    log = (out / sweep.SWEEP_LOG).read_text()
    assert f"run {victim} failed (attempt 1): " in log and "retrying from its checkpoint" in log
    if backend == "local":
        assert f"WorkerLost: the worker process (pid {pid}) ended without a result (killed by SIGKILL)" in log
    assert log.count(f"run {victim} done (attempt 2, 5 epochs)") == 1


def test_second_driver_on_a_sweep_folder_is_refused(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    out.mkdir()
    (out / sweep.MANIFEST).write_text(json.dumps({"experiment": "smoke-2d", "runs": {}}))
    with runs.RunLock(out, name=sweep.SWEEP_LOCK):  # a driver at work
        r = subprocess.run([*CLI, "--out", str(out), "--backend", "local"], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and f"is in use by process {os.getpid()}" in r.stderr
    assert "Traceback" not in r.stderr


def test_sweep_worker_skips_a_run_another_process_trains(tmp_path: pathlib.Path, monkeypatch) -> None:
    exp = experiments.get("smoke-2d")
    spec = sweep.plan(exp, tmp_path, seeds=1, epochs=1)[0]
    spec.path.mkdir(parents=True)
    monkeypatch.setattr(sweep, "LOCK_WAIT", 0.5)
    with runs.RunLock(spec.path):
        res = sweep.train_one(dataclasses.asdict(spec.cfg), str(spec.path))
    assert "is in use by process" in res.locked and res.error is None
    assert sorted(p.name for p in spec.path.iterdir()) == [runs.LOCK]  # nothing written


def test_local_backend_skips_done_runs_and_refuses_other_configs(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "2", "--seeds", "1", "--backend", "local"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert_complete(out, 2, ONE_SEED)
    before = {d: (out / d / runs.METRICS).read_text() for d in ONE_SEED}
    r = subprocess.run(
        [*CLI, "--out", str(out), "--epochs", "3", "--seeds", "1", "--backend", "local"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode != 0 and "holds a different config" in r.stderr
    assert {d: (out / d / runs.METRICS).read_text() for d in ONE_SEED} == before  # nothing touched


def test_failing_run_is_retried_then_reported(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "sweep"
    args = [*CLI, "--out", str(out), "--epochs", "2", "--seeds", "1", "--backend", "local", "--retries", "1"]
    expected = ONE_SEED
    assert subprocess.run(args, capture_output=True, text=True, timeout=300).returncode == 0
    bad = out / "skewfit-a1/seed0"
    (bad / runs.DONE).unlink()  # pretend it stopped mid-run, with a corrupt checkpoint
    (bad / runs.CHECKPOINT).write_bytes(b"not a checkpoint")
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1
    assert "failed: skewfit-a1/seed0" in r.stderr and "1/2 runs complete" in r.stdout
    entry = json.loads((out / "sweep.json").read_text())["runs"]["skewfit-a1/seed0"]
    assert entry["status"] == "failed" and entry["attempts"] == 2 and "Traceback" in entry["error"]
    assert "checkpoint.prev.pt, epoch 1) is whole" in r.stderr
    os.replace(bad / runs.PREV_CHECKPOINT, bad / runs.CHECKPOINT)  # the fix the message gives; resumes that run only
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "(1 were already)" in r.stdout
    assert_complete(out, 2, expected)


def test_sweep_rejects_bad_options(tmp_path: pathlib.Path) -> None:
    r = subprocess.run([*CLI, "--out", str(tmp_path / "s"), "--seeds", "0"], capture_output=True, text=True)
    assert r.returncode != 0 and "--seeds must be > 0" in r.stderr
    r = subprocess.run([sys.executable, "-m", "grimgep.cli", "sweep", "nope"], capture_output=True, text=True)
    assert r.returncode != 0 and "quick-2d" in r.stderr


@pytest.mark.parametrize("cmd", sorted(__import__("grimgep.cli", fromlist=["subcommands"]).subcommands()))
def test_every_subcommand_has_help(cmd: str) -> None:
    r = subprocess.run([sys.executable, "-m", "grimgep.cli", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage" in r.stdout.lower()


def test_the_cli_reference_page_has_every_subcommand() -> None:
    """docs/reference/cli.md: a generated --help section per subcommand, and none of a removed one."""
    page = (pathlib.Path(__file__).parents[1] / "docs" / "reference" / "cli.md").read_text()
    marked = set(re.findall(r"<!-- grimgep-help:\s*([a-z-]+)\s*-->", page))
    assert marked == set(__import__("grimgep.cli", fromlist=["subcommands"]).subcommands())


def test_config_check_ignores_only_the_other_embedders_fields(tmp_path: pathlib.Path) -> None:
    """An older run's config.json lacks the pretrained embedder's newer fields: a run on the
    clustering VAE never reads them, so the sweep accepts it; a real difference is refused."""
    import json

    from grimgep.training import config as config_mod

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
    pre = dataclasses.replace(
        spec,
        cfg=dataclasses.replace(
            spec.cfg,
            grim=dataclasses.replace(
                spec.cfg.grim,
                clustering=dataclasses.replace(spec.cfg.grim.clustering, embedder="pretrained", backbone_input=96),
            ),
        ),
    )
    d = config_mod.to_dict(pre.cfg)
    d["grim"]["clustering"]["backbone_input"] = 0
    (spec.path / "config.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="different config"):
        sweep.check_config(pre)  # the pretrained embedder reads backbone_input


def test_tensorboard_passes_through_a_sweep_and_may_change_on_resume(tmp_path: pathlib.Path) -> None:
    """--tensorboard reaches every run's config; a sweep started without it may be resumed with it
    (logging only), while any other difference is still refused."""
    exp = experiments.get("smoke-2d")
    specs = sweep.plan(exp, tmp_path, seeds=1, tensorboard=True, tb_videos=3)
    assert specs and all(s.cfg.tensorboard and s.cfg.tb_videos == 3 for s in specs)
    with pytest.raises(ValueError, match="add --tensorboard"):
        sweep.plan(exp, tmp_path, seeds=1, tb_videos=3)
    plain = sweep.plan(exp, tmp_path, seeds=1)[0]
    assert not plain.cfg.tensorboard
    plain.path.mkdir(parents=True)
    from grimgep.training import config as config_mod

    config_mod.save(plain.cfg, plain.path / runs.CONFIG)
    sweep.check_config(specs[0])  # the same run, now with TensorBoard and its videos: accepted
    longer = dataclasses.replace(specs[0], cfg=dataclasses.replace(specs[0].cfg, epochs=9))
    with pytest.raises(ValueError, match="holds a different config"):
        sweep.check_config(longer)


def test_sweep_bar_starts_over_when_resumed_runs_drop_rows() -> None:
    """A resumed run drops the rows past its checkpoint: the count falls, and the bar must not show
    a negative rate (tqdm's reset() drew ``0/1500 [00:00<-00:00, -14135696.89ep/s]`` once)."""
    import io
    import re

    out = io.StringIO()
    bar = sweep.SweepBar("perf epochs", 1500, 792, 15, 7, True, file=out)
    bar.show(790, 7, 0)  # two rows dropped on resume
    bar.show(795, 8, 1)
    bar.show(795, 8, 1)  # nothing changed: nothing drawn
    bar.close()
    frames = [f for f in re.split(r"[\r\n]", out.getvalue()) if f.strip()]
    assert not [f for f in frames if re.search(r"-\d", f)], frames  # no negative rate or time
    assert " 0/1500" not in out.getvalue()  # never drawn from zero
    assert "795/1500" in frames[-1] and "runs=8/15 done, 1 failed" in frames[-1]
    assert sum("795/1500" in f for f in frames) == 2  # drawn once by show(), once by close()
