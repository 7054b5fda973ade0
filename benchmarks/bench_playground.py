"""Steps per second of PlaygroundRGB (random actions, render included) next to a copy floor.

Run: ``.venv/bin/python benchmarks/bench_playground.py`` (one process, one core).
Each loop draws its random action from the same generator; the floor loop copies a
``np.zeros((48, 48, 3), np.uint8)`` instead of stepping an env.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import grimgep  # noqa: F401


def bench_env(env, steps: int, rng: np.random.Generator) -> float:
    env.reset(seed=0)
    t0 = time.perf_counter()
    for t in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, 3).astype(np.float32))
        if term or trunc or (t + 1) % 50 == 0:  # 50-step episodes, wrapped or not
            env.reset()
    return steps / (time.perf_counter() - t0)


def bench_floor(steps: int, rng: np.random.Generator, size: int) -> float:
    frame = np.zeros((size, size, 3), np.uint8)
    t0 = time.perf_counter()
    for _ in range(steps):
        rng.uniform(-1.0, 1.0, 3).astype(np.float32)
        frame.copy()
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--size", type=int, default=48)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = {"floor: np.zeros copy": [], "PlaygroundRGB unwrapped": [], "PlaygroundRGB gym.make (wrappers)": []}
    for _ in range(args.repeats):
        rng = np.random.default_rng(0)
        rows["floor: np.zeros copy"].append(bench_floor(args.steps, rng, args.size))
        env = gym.make("grimgep/PlaygroundRGB-v1", height=args.size, width=args.size)
        rows["PlaygroundRGB unwrapped"].append(bench_env(env.unwrapped, args.steps, rng))
        rows["PlaygroundRGB gym.make (wrappers)"].append(bench_env(env, args.steps, rng))
    floor = max(rows["floor: np.zeros copy"])
    print(f"{args.size}x{args.size}, {args.steps} steps, best of {args.repeats}")
    print(f"{'loop':36s} {'steps/s':>10s} {'vs floor':>9s}")
    for name, vals in rows.items():
        best = max(vals)
        print(f"{name:36s} {best:10.0f} {best / floor:9.3f}")


if __name__ == "__main__":
    main()
