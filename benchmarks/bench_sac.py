"""Gradient steps per second of ``grimgep.imgep.sac.SAC`` next to Stable-Baselines3's ``SAC.train()``.

Run: ``.venv/bin/python benchmarks/bench_sac.py`` (CPU, 2 torch threads by default).
Needs the benchmark-only dependency ``.venv/bin/pip install "stable-baselines3>=2.3,<3"``.

Both sides use the same sizes: batch 1024, hidden [400, 300] for the policy and each of
the twin critics, obs dim 32 (16-d state latent + 16-d goal latent), act dim 3, lr 1e-3,
automatic entropy tuning, a soft target update after every gradient step.

* SB3: ``SAC("MlpPolicy")`` on a dummy gymnasium env with ``Box`` obs ``(32,)`` and
  ``Box`` action ``(3,)``, ``learning_starts=0``; its replay buffer is filled with
  random transitions and ``model.train(gradient_steps=N, batch_size=1024)`` is timed
  (this includes SB3's own buffer sampling and its per-step ``.item()`` logging).
* ours: ``SAC.update_many`` over ``N`` batches drawn from a preallocated buffer of random
  tensors (same capacity) by ``torch.randint`` + tensor indexing inside the timed loop,
  so the data-preparation cost is comparable to SB3's buffer sampling.

After warm-up the two measurements alternate ``--rounds`` times in one process; the
best-of steps/s of each and the ratio ours/SB3 are printed as a Markdown table, with the
median of the within-round ratios (robust to a machine whose speed drifts). Both run under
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    p.add_argument("--steps", type=int, default=25, help="gradient steps per timed measurement")
    p.add_argument("--warmup", type=int, default=10, help="untimed gradient steps of each side first")
    p.add_argument("--rounds", type=int, default=12, help="alternating measurements of each side (best-of)")
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--buffer", type=int, default=10_000, help="replay buffer transitions")
    p.add_argument("--hidden", type=int, nargs="+", default=[400, 300])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="`cpu` or `cuda` (both sides)")
    p.add_argument("--no-sb3", action="store_true", help="time grimgep's SAC alone (Stable-Baselines3 not installed)")
    p.add_argument(
        "--default-malloc",
        action="store_true",
        help="keep glibc's default allocator settings (training calls grimgep.perf.tune_malloc)",
    )
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    tuned = False if args.default_malloc else tune_malloc()  # process-wide: both sides get it

    device = torch.device(args.device)
    sb3 = None if args.no_sb3 else make_sb3(args.buffer, args.batch_size, args.hidden, args.seed, args.device)
    ours = SAC(
        OBS_DIM, ACT_DIM, SACConfig(hidden_sizes=tuple(args.hidden), batch_size=args.batch_size), device, seed=args.seed
    )
    buf = TensorBuffer(args.buffer, args.batch_size, args.seed, device)

    def time_sb3() -> float:
        if sb3 is None:
            return float("nan")
        t0 = time.perf_counter()
        sb3.train(gradient_steps=args.steps, batch_size=args.batch_size)
        return args.steps / (time.perf_counter() - t0)

    def time_ours() -> float:
        t0 = time.perf_counter()
        ours.update_many(buf.batches(args.steps))  # stats synced once at the end
        return args.steps / (time.perf_counter() - t0)

    if sb3 is not None:
        sb3.train(gradient_steps=args.warmup, batch_size=args.batch_size)
    ours.update_many(buf.batches(args.warmup))
    sb3_runs, our_runs = [], []
    for r in range(args.rounds):
        sb3_runs.append(time_sb3())
        our_runs.append(time_ours())
        print(f"round {r}: SB3 {sb3_runs[-1]:.2f} steps/s, ours {our_runs[-1]:.2f} steps/s", flush=True)

    best_sb3, best_ours = max(sb3_runs), max(our_runs)
    paired = sorted(o / s for o, s in zip(our_runs, sb3_runs, strict=True))  # ratio within each round
    median_paired = (
        paired[len(paired) // 2] if len(paired) % 2 else 0.5 * sum(paired[len(paired) // 2 - 1 : len(paired) // 2 + 1])
    )
    print()
    print(
        f"batch {args.batch_size}, hidden {args.hidden}, obs {OBS_DIM}, act {ACT_DIM}, "
        f"{args.device}, {args.threads} torch threads, {args.steps} steps x {args.rounds} rounds, best-of, "
        f"{'tuned' if tuned else 'default'} malloc"
    )
    print()
    print("| implementation | gradient steps/s | ratio vs SB3 |")
    print("|---|---:|---:|")
    if sb3 is None:  # --no-sb3
        print(f"| grimgep `SAC.update_many` | {best_ours:.2f} | |")
        return
    print(f"| Stable-Baselines3 `SAC.train()` | {best_sb3:.2f} | 1.00 |")
    print(f"| grimgep `SAC.update_many` | {best_ours:.2f} | {best_ours / best_sb3:.2f} |")
    print()
    print(f"median over rounds of the within-round ratio ours/SB3: {median_paired:.2f}")


if __name__ == "__main__":
    main()
