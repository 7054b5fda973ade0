"""Gradient steps per second of ``grimgep.imgep.sac.SAC`` next to Stable-Baselines3's ``SAC.train()``.

Run: ``.venv/bin/python benchmarks/bench_sac.py`` (CPU; batch 256 and 1024, 1 and 2 threads).
Needs the benchmark-only dependency ``.venv/bin/pip install "stable-baselines3>=2.3,<3"``.

Every side uses the same sizes: hidden [400, 300] for the policy and each of
the twin critics, obs dim 32 (16-d state latent + 16-d goal latent), act dim 3, lr 1e-3,
automatic entropy tuning, a soft target update after every gradient step.

* SB3: ``SAC("MlpPolicy")`` on a dummy gymnasium env with ``Box`` obs ``(32,)`` and
  ``Box`` action ``(3,)``, ``learning_starts=0``; its replay buffer is filled with
  random transitions and ``model.train(gradient_steps=N, batch_size=1024)`` is timed
  (this includes SB3's own buffer sampling and its per-step ``.item()`` logging).
* ours: ``SAC.update_many`` over ``N`` batches drawn from a preallocated buffer of random
  tensors (same capacity) by ``torch.randint`` + tensor indexing inside the timed loop,
  so the data-preparation cost is comparable to SB3's buffer sampling.

Ours runs twice: ``compute_dtype=torch.float32`` (``--precision fp32``) and
``torch.bfloat16`` (``--precision bf16``, mixed precision). For each batch size and thread
count (``--batch-size 256 1024 --threads 1 2`` by default) the three alternate ``--rounds``
times in one process after one untimed measurement each; the best-of steps/s of each, their
ratios, and the median of the within-round bf16 / fp32 ratios (robust to a machine whose
speed drifts) are printed as a Markdown table. Both run under
the allocator settings training uses (:func:`grimgep.perf.tune_malloc`, process-wide);
``--default-malloc`` keeps glibc's defaults for both.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator

import numpy as np
import torch

from grimgep.imgep.sac import SAC, SACBatch, SACConfig
from grimgep.perf import tune_malloc

OBS_DIM, ACT_DIM = 32, 3


def make_sb3(buffer_size: int, batch_size: int, hidden: list[int], seed: int, device: str = "cpu"):
    """SB3 SAC with a replay buffer full of random transitions."""
    try:
        import gymnasium as gym
        from stable_baselines3 import SAC as SB3SAC
        from stable_baselines3.common.logger import configure
    except ImportError:
        sys.exit(
            'bench_sac.py needs Stable-Baselines3 (benchmark only): .venv/bin/pip install "stable-baselines3>=2.3,<3"'
        )

    class DummyEnv(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (OBS_DIM,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(OBS_DIM, np.float32), {}

        def step(self, action):
            return np.zeros(OBS_DIM, np.float32), 0.0, False, False, {}

    model = SB3SAC(
        "MlpPolicy",
        DummyEnv(),
        learning_rate=1e-3,
        buffer_size=buffer_size,
        learning_starts=0,
        batch_size=batch_size,
        tau=1e-3,
        gamma=0.99,
        policy_kwargs=dict(net_arch=hidden),
        seed=seed,
        device=device,
    )
    model.set_logger(configure(None, []))
    rb = model.replay_buffer
    rng = np.random.default_rng(seed)
    rb.observations[:] = rng.standard_normal(rb.observations.shape, dtype=np.float32)
    rb.next_observations[:] = rng.standard_normal(rb.next_observations.shape, dtype=np.float32)
    rb.actions[:] = rng.uniform(-1.0, 1.0, rb.actions.shape).astype(np.float32)
    rb.rewards[:] = rng.standard_normal(rb.rewards.shape, dtype=np.float32)
    rb.dones[:] = (rng.random(rb.dones.shape) < 0.02).astype(np.float32)
    rb.full = True
    return model


CPU = torch.device("cpu")


class TensorBuffer:
    """Preallocated random transitions, sampled with ``torch.randint`` + indexing."""

    def __init__(self, size: int, batch_size: int, seed: int, device: torch.device = CPU):
        self.gen = torch.Generator(device=device).manual_seed(seed)
        kw = {"generator": self.gen, "device": device}
        self.obs = torch.randn(size, OBS_DIM, **kw)
        self.next_obs = torch.randn(size, OBS_DIM, **kw)
        self.actions = torch.rand(size, ACT_DIM, **kw) * 2 - 1
        self.rewards = torch.randn(size, **kw)
        self.dones = (torch.rand(size, **kw) < 0.02).float()
        self.size, self.batch_size, self.device = size, batch_size, device

    def batches(self, n: int) -> Iterator[SACBatch]:
        for _ in range(n):
            idx = torch.randint(self.size, (self.batch_size,), generator=self.gen, device=self.device)
            yield SACBatch(self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.dones[idx])


IMPLS = ("sb3", "fp32", "bf16")


def median(xs: list[float]) -> float:
    xs = sorted(xs)
    mid = len(xs) // 2
    return xs[mid] if len(xs) % 2 else 0.5 * (xs[mid - 1] + xs[mid])


def measure(args: argparse.Namespace, batch_size: int, threads: int, device: torch.device) -> dict[str, list[float]]:
    """Steps/s of each implementation, alternating ``args.rounds`` times at one batch size and thread count."""
    torch.set_num_threads(threads)
    cfg = SACConfig(hidden_sizes=tuple(args.hidden), batch_size=batch_size)
    runs: dict[str, list[float]] = {}
    timers = {}
    if not args.no_sb3:
        sb3 = make_sb3(args.buffer, batch_size, args.hidden, args.seed, args.device)

        def time_sb3(model=sb3) -> None:
            model.train(gradient_steps=args.steps, batch_size=batch_size)

        timers["sb3"] = time_sb3
    buf = TensorBuffer(args.buffer, batch_size, args.seed, device)
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        agent = SAC(OBS_DIM, ACT_DIM, cfg, device, seed=args.seed, compute_dtype=dtype)

        def time_ours(agent=agent) -> None:
            agent.update_many(buf.batches(args.steps))  # stats synced once at the end

        timers[name] = time_ours
    for name, fn in timers.items():  # warm-up, untimed
        fn()
        runs[name] = []
    for r in range(args.rounds):
        for name, fn in timers.items():
            t0 = time.perf_counter()
            fn()
            runs[name].append(args.steps / (time.perf_counter() - t0))
        line = ", ".join(f"{k} {v[-1]:.2f}" for k, v in runs.items())
        print(f"batch {batch_size}, {threads} threads, round {r}: {line} steps/s", flush=True)
    return runs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch.set_num_threads values")
    p.add_argument("--steps", type=int, default=25, help="gradient steps per timed measurement")
    p.add_argument("--rounds", type=int, default=8, help="alternating measurements of each side (best-of)")
    p.add_argument("--batch-size", type=int, nargs="+", default=[256, 1024])
    p.add_argument("--buffer", type=int, default=10_000, help="replay buffer transitions")
    p.add_argument("--hidden", type=int, nargs="+", default=[400, 300])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="`cpu` or `cuda` (every side)")
    p.add_argument("--no-sb3", action="store_true", help="time grimgep's SAC alone (Stable-Baselines3 not installed)")
    p.add_argument(
        "--default-malloc",
        action="store_true",
        help="keep glibc's default allocator settings (training calls grimgep.perf.tune_malloc)",
    )
    args = p.parse_args()
    tuned = False if args.default_malloc else tune_malloc()  # process-wide: every side gets it
    device = torch.device(args.device)
    results = {(b, t): measure(args, b, t, device) for b in args.batch_size for t in args.threads}

    print()
    print(
        f"hidden {args.hidden}, obs {OBS_DIM}, act {ACT_DIM}, {args.device}, {args.steps} steps x {args.rounds} "
        f"rounds, best-of, {'tuned' if tuned else 'default'} malloc; ratios: best over best, and the median of "
        "the within-round ratios"
    )
    print()
    print(
        "| batch | threads | SB3 steps/s | fp32 steps/s | bf16 steps/s | bf16 / fp32 (best) | bf16 / fp32 (median) "
        "| fp32 / SB3 | bf16 / SB3 |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for (b, t), runs in results.items():
        best = {k: max(v) for k, v in runs.items()}
        sb3 = best.get("sb3", float("nan"))
        within = median([x / y for x, y in zip(runs["bf16"], runs["fp32"], strict=True)])
        print(
            f"| {b} | {t} | {sb3:.2f} | {best['fp32']:.2f} | {best['bf16']:.2f} | {best['bf16'] / best['fp32']:.2f} "
            f"| {within:.2f} | {best['fp32'] / sb3:.2f} | {best['bf16'] / sb3:.2f} |"
        )


if __name__ == "__main__":
    main()
