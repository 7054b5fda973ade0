"""benchmarks/pyspy_phases.py: py-spy stacks put into phases, hand-built."""

from __future__ import annotations

import bench_modules

pp = bench_modules.load("pyspy_phases")

ROOT = 'process 1:"python -m grimgep.cli train"'
WORKER = 'process 2:"python -c spawn_main"'
STEP = (WORKER, "_async_worker (v.py:1)", "Explore3DEnv.step (e.py:2)")  # an env worker's step
RECV = "Connection._recv (multiprocessing/connection.py:395)"  # waiting on a pipe


def raw(*frames: str, count: int = 1) -> str:
    return ";".join(frames) + f" {count}"


def test_stacks_go_to_the_first_matching_phase_and_waits_are_dropped():
    lines = [
        # SAC's update, older and newer driver names alike
        raw(ROOT, "Trainer.run_epoch (loop.py:1)", "Trainer.train_sac (loop.py:2)", "SAC._step (sac.py:3)", count=7),
        raw(ROOT, "EpochPhases.train_sac (epoch.py:1)", "SAC._losses (sac.py:2)", count=3),
        # GRIMGEP's new states are embedded inside the rollout: the sampler's, not the rollout's
        raw(ROOT, "Trainer.collect (loop.py:1)", "Trainer.store (loop.py:2)", "Grimgep.add_states (w.py:3)", count=4),
        raw(ROOT, "Trainer.collect (loop.py:1)", "Rollouts.run (collect.py:2)", "policy (p.py:3)", count=2),
        # an evaluation runs Rollouts.run too: evaluation first
        raw(ROOT, "Trainer.evaluate (loop.py:1)", "Rollouts.run (collect.py:2)", count=5),
        raw(ROOT, "Trainer.refresh (loop.py:1)", "EpisodeBuffer.refresh_latents (buffer.py:2)", count=6),
        raw(ROOT, "Trainer.train_vae (loop.py:1)", "VAETrainer.train_batches (vae.py:2)", count=8),
        raw(ROOT, "runs.save_checkpoint (runs.py:1)", "_save (torch/serialization.py:1312)", count=1),
        # a waiting thread: nothing
        raw(ROOT, "Thread.run (threading.py:1)", "watch (envs/__init__.py:100)", count=50),
        raw(ROOT, "AsyncVectorEnv.step_wait (v.py:1)", RECV, count=40),
        # env workers
        raw(ROOT, *STEP, "FrameBuffer.resolve (o.py:3)", count=9),
        raw(ROOT, *STEP, "upload_texture (e.py:4)", count=2),
        raw(ROOT, *STEP, "intersect (m.py:5)", count=3),
        raw(ROOT, WORKER, "_async_worker (v.py:1)", RECV, count=30),
        "",
    ]
    got = pp.aggregate(lines)
    T, E = "training process", "env workers"
    assert got == {
        (T, "SAC"): 10,
        (T, "sampler"): 4,
        (T, "rollout"): 2,
        (T, "evaluation"): 5,
        (T, "refresh"): 6,
        (T, "VAE"): 8,
        (T, "checkpoint"): 1,
        (E, "render"): 9,
        (E, "TV texture"): 2,
        (E, "other"): 3,
    }
    # 10 samples at 25 a second over 2 epochs: 0.2 s an epoch; each process's sum
    text = pp.table(got, rate=25.0, epochs=2.0)
    assert "| training process | SAC | 10 | 0.20 |" in text
    assert "| training process | **all** | 36 | 0.72 |" in text
    assert "| env workers | **all** | 14 | 0.28 |" in text
