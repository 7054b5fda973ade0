"""Steps per second of Explore3D next to MiniWorld's own ThreeRooms, and construction time.

Run: ``.venv/bin/python benchmarks/bench_explore3d.py`` (headless EGL, CPU rendering).

Each measurement runs in a fresh ``spawn`` process (MiniWorld allows one env per process),
the two envs alternating ``--rounds`` times; best-of steps/s each. Both get the same pyglet
options (headless, ``debug_gl=False``), ``gym.make`` with the same observation size, and
uniformly random actions, render included; episodes of 50 steps (Explore3D's length) for
both. Explore3D includes all the ground truth the training loop reads per step (room, pose,
TV state; visibility is computed lazily for the states that need it). A third row times
Explore3D with per-step visibility in ``info`` (``info_visibility=True``).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def _measure(env_id: str, size: int, steps: int, kwargs: dict, q) -> None:
    import pyglet

    pyglet.options["headless"] = True
    pyglet.options["debug_gl"] = False
    import gymnasium as gym
    import miniworld  # noqa: F401  (registers MiniWorld-*)

    import grimgep  # noqa: F401

    t0 = time.perf_counter()
    if env_id.startswith("MiniWorld"):
        env = gym.make(env_id, obs_width=size, obs_height=size, max_episode_steps=50, **kwargs)
    else:
        env = gym.make(env_id, height=size, width=size, **kwargs)
    build = time.perf_counter() - t0
    env.action_space.seed(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    q.put((steps / (time.perf_counter() - t0), build))
    env.close()


def measure(env_id: str, size: int, steps: int, **kwargs) -> tuple[float, float]:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_measure, args=(env_id, size, steps, kwargs, q))
    p.start()
    p.join(timeout=900)
    if p.exitcode != 0 or q.empty():
        raise RuntimeError(f"measuring {env_id} failed (exit code {p.exitcode}); its traceback is above")
    return q.get()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    cases = {
        "MiniWorld-ThreeRooms-v0": ("MiniWorld-ThreeRooms-v0", {}),
        "grimgep/Explore3D-v1": ("grimgep/Explore3D-v1", {}),
        "grimgep/Explore3D-v0, info_visibility=True": ("grimgep/Explore3D-v1", {"info_visibility": True}),
    }
    best = {k: (0.0, float("inf")) for k in cases}
    for r in range(args.rounds):
        for name, (env_id, kw) in cases.items():
            sps, build = measure(env_id, args.size, args.steps, **kw)
            best[name] = (max(best[name][0], sps), min(best[name][1], build))
            print(f"round {r}: {name}: {sps:.0f} steps/s, construction {build:.2f} s", flush=True)
    ref = best["MiniWorld-ThreeRooms-v0"][0]
    print(f"\n{args.size}x{args.size}, {args.steps} random steps, best of {args.rounds}\n")
    print("| env | steps/s | vs ThreeRooms | construction (s) |\n|---|---:|---:|---:|")
    for name, (sps, build) in best.items():
        print(f"| {name} | {sps:.0f} | {sps / ref:.2f} | {build:.2f} |")


if __name__ == "__main__":
    main()
