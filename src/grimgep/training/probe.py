"""The learnability probe: a diagnostic source of exploration goals that knows the ground truth.

It is never a method in a results table. It answers one question: *what can this agent learn at
this budget when goal choice is perfect?* Each epoch's exploration goals are env states drawn by
the env's ground truth over the regions its test sets cover (:meth:`probe_states` of the env:
PlaygroundRGB's Object room with the objects moved and its Start room; Explore3D's three rooms),
rendered with ``render_state`` even where the agent has never been. Everything else stays the
run's own: HER replacement goals and the reward VAE's batches come from the run's goal sampler
(``--sampler.name``), and the episodes are stored as usual.

``grimgep train quick --probe`` (``TrainConfig.probe``) turns it on.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from grimgep.envs.protocol import GroundTruthEnv


@dataclasses.dataclass(frozen=True)
class ProbeGoals:
    """An epoch's probe goals and their ground truth (the logs' goal shares, as for stored goals)."""

    images: np.ndarray  # (n, H, W, 3) uint8
    categories: np.ndarray  # (n,) category indices
    labels: np.ndarray  # (n, len(label_names)) bool
    rooms: np.ndarray  # (n,) room indices into the env's room_names


class GroundTruthProbe:
    """Exploration goals (:class:`ProbeGoals`: images, categories, labels, rooms) from an env's :meth:`probe_states`."""

    def __init__(self, env: GroundTruthEnv):
        missing = [m for m in ("probe_states", "truth_of_states", "render_state") if not hasattr(env, m)]
        if missing:
            raise ValueError(
                f"{type(env).__name__} has no {', '.join(missing)}: the probe needs an env that draws ground-truth "
                "states over its test sets' regions (both grimgep envs do); drop --probe"
            )
        self.env = env

    def goals(self, n: int, rng: np.random.Generator) -> ProbeGoals:
        """n goals, rendered, with their ground truth."""
        states = self.env.probe_states(n, rng)
        images = np.stack([self.env.render_state(s) for s in states])
        return ProbeGoals(images, *self.env.truth_of_states(states))
