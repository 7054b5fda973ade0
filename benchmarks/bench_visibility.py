"""Explore3D's visibility (``pixel_counts``: the ground truth of goals, logs and test F1), with the
objects outside the view frustum skipped against every object drawn.

Run: ``.venv/bin/python benchmarks/bench_visibility.py [--poses 500] [--rounds 5]``.

One env, one process; the same random poses (TV on for half) for both, in the TV room (where a
run's states are) and over the whole map, the two variants alternating ``--rounds`` times; the
median milliseconds per pose of each and their ratio. The counts are checked equal on every pose.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def poses(rng: np.random.Generator, n: int, high: float) -> np.ndarray:
    """(n, 4) x, z, dir, tv_on: uniform positions in [0.3, high]^2, any heading."""
    return np.column_stack(
        [rng.uniform(0.3, high, n), rng.uniform(0.3, high, n), rng.uniform(-np.pi, np.pi, n), rng.random(n) < 0.5]
    )


def timed(env, ps: np.ndarray, cull: bool) -> tuple[float, list]:
    out = []
    t0 = time.perf_counter()
    for x, z, d, on in ps:
        env.agent.pos, env.agent.dir, env.tv_on = np.array([x, 0.0, z]), d, bool(on)
        out.append(env.pixel_counts(cull=cull))
    return (time.perf_counter() - t0) / len(ps) * 1e3, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--poses", type=int, default=500)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    from grimgep.envs.explore3d import Explore3DEnv

    env = Explore3DEnv()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    print("| poses | culled (ms) | every object drawn (ms) | ratio |\n|---|---:|---:|---:|")
    for name, high in (("TV room", 5.7), ("whole map", 11.7)):
        ps = poses(rng, args.poses, high)
        ms: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(args.rounds):
            for cull in (True, False):
                t, counts = timed(env, ps, cull)
                ms[cull].append(t)
                if cull:
                    culled = counts
                elif counts != culled:
                    raise SystemExit("culled counts differ from drawn ones: the culling is wrong")
        a, b = statistics.median(ms[True]), statistics.median(ms[False])
        print(f"| {name} | {a:.3f} | {b:.3f} | {a / b:.2f} |", flush=True)
    env.close()


if __name__ == "__main__":
    main()
