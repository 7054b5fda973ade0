"""What the training loop and the analysis may ask of an env beyond the Gymnasium API.

The algorithm (``imgep/``, ``grim/``) sees only pixels; this ground truth is for test goals,
evaluation and logs (goal categories, cluster composition and quality).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Protocol

import numpy as np


class GroundTruthEnv(Protocol):
    """An env with goal categories, test goals and a restorable state (both grimgep envs)."""

    categories: ClassVar[tuple[str, ...]]
    """Exclusive goal categories: every state has exactly one."""
    label_names: ClassVar[tuple[str, ...]]
    """Goal labels, several per state (what an image shows); the categories for envs with one per state."""
    room_names: ClassVar[tuple[str, ...]]
    """Rooms a state can lie in (cluster-quality logging)."""
    test_set_names: ClassVar[tuple[str, ...]]
    """Names :meth:`test_states` accepts."""
    gt_dim: ClassVar[int]
    """0: each step's ``info["category"]`` gives the category; > 0: ``info`` gives ground-truth
    vectors (:meth:`state_vectors`) and :meth:`ground_truth` computes categories later, for the
    few stored states that need one (they are costly: Explore3D renders each)."""

    def state_vectors(self, info: dict) -> np.ndarray:
        """Batched vector-env ``info`` -> (n, gt_dim) float32 ground-truth vectors."""

    def ground_truth(self, categories: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stored states' ``categories`` (n,) int (-1: not computed) and ``vectors`` (n, gt_dim) ->
        category indices (n,), labels (n, len(label_names)) bool and room indices (n,)."""

    def test_states(self, name: str) -> list[Any]:
        """The fixed goals of test set ``name`` (env states)."""

    def evaluate(self, goals: Sequence[Any], finals: Sequence[Any]) -> np.ndarray:
        """Score (n,) of each final state against its goal state."""

    def render_state(self, state: Any) -> np.ndarray:
        """The observation (H, W, 3) uint8 of ``state``, leaving the env's own state as it was."""

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> np.ndarray: ...
