"""A synthetic demonstration of GRIMGEP's ALP bandit that needs no RL.

Three groups (clusters) of goals are attempted every epoch; the recomputed performance of
goals in group 0 rises over epochs (a learnable region), group 1 stays constant (mastered or
unlearnable but predictable), group 2 is random noise around a constant (the distractor).
Each epoch the clusters' ALPs are estimated from the pair history exactly as in training
(:func:`grimgep.grim.alp.cluster_histories`, :func:`grimgep.grim.alp.alp_from_histories`) and the
bandit's probabilities computed; goals for the next epoch are drawn from them.

Run: ``.venv/bin/python -m grimgep.suite.synthetic``
"""

from __future__ import annotations

import numpy as np

from grimgep.grim import alp as alp_math
from grimgep.grim import bandit
from grimgep.grim.config import ClusterSampling
from grimgep.imgep.samplers import categorical_sample


def simulate(
    epochs: int = 100,
    goals_per_epoch: int = 10,
    slope: float = 0.01,
    noise: float = 0.3,
    window: int = 50,
    temperature: float = 5.0,
    mode: ClusterSampling = ClusterSampling.lp,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Returns per-epoch ``probs (epochs, 3)``, ``alp (epochs, 3)`` and goal counts ``sampled (epochs, 3)``."""
    rng = np.random.default_rng(seed)
    probs = np.full(3, 1 / 3)
    clusters_hist, epochs_hist, noise_hist = [], [], []
    out = {"probs": np.zeros((epochs, 3)), "alp": np.zeros((epochs, 3)), "sampled": np.zeros((epochs, 3), int)}
    for ep in range(epochs):
        c = categorical_sample(probs, goals_per_epoch, rng)
        out["sampled"][ep] = np.bincount(c, minlength=3)
        clusters_hist.append(c)
        epochs_hist.append(np.full(goals_per_epoch, ep))
        noise_hist.append(rng.normal(0.0, noise, goals_per_epoch))
        cl, eps, nz = map(np.concatenate, (clusters_hist, epochs_hist, noise_hist))
        # group 0: a goal attempted at epoch e scores -1 + slope * e (later attempts get closer);
        # group 1: always -0.5; group 2: -0.5 plus fresh noise per attempt (the distractor)
        perf = np.select([cl == 0, cl == 1, cl == 2], [-1.0 + slope * eps, np.full(len(cl), -0.5), -0.5 + nz])
        values, lengths = alp_math.cluster_histories(perf, cl, eps, 3, window)
        a = alp_math.alp_from_histories(values, lengths)
        probs = bandit.cluster_probabilities(a, np.ones(3, bool), temperature, 0.2, mode)
        out["probs"][ep], out["alp"][ep] = probs, a
    return out


def main() -> None:
    res = simulate()
    print("epoch | ALP rising, constant, noisy | p(cluster) rising, constant, noisy")
    for ep in (0, 4, 9, 19, 29, 49, 74, 99):
        a, p = res["alp"][ep], res["probs"][ep]
        print(f"{ep + 1:5d} | {a[0]:.3f} {a[1]:.3f} {a[2]:.3f} | {p[0]:.3f} {p[1]:.3f} {p[2]:.3f}")
    last = res["sampled"][50:].sum(0)
    print(
        f"goals sampled in epochs 51-100: rising {last[0]}, constant {last[1]}, noisy {last[2]} "
        f"(floor 0.2/C = {0.2 / 3:.3f} of {last.sum()} = {0.2 / 3 * last.sum():.0f})"
    )


if __name__ == "__main__":
    main()
