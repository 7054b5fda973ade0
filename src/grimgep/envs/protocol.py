"""What the training loop may ask of an env beyond the Gymnasium API: nothing it needs, two things it uses.

The contract is pixels: any Gymnasium env whose observations are ``uint8`` images (H, W, 3)
trains (:mod:`grimgep.envs.adapters` resizes images and adapts ``Discrete`` actions). The
algorithm (``imgep/``, ``grim/``) sees only those pixels. An env may also offer ground truth,
for test goals, evaluation and logs, through two optional protocols, checked on the unwrapped env:

* :class:`Evaluator`: fixed test goals (env states, rendered as images) and a score of a final
  state against its goal. With it, the loop evaluates the policy every ``eval_every`` epochs
  and logs ``test_*`` columns; without it, no evaluation runs.
* :class:`Annotator`: per-state labels (one exclusive category, several labels such as
  ``tv_on``, a room). With it, the loop logs the share of goals per category and label and
  the composition and quality of GRIMGEP's clusters; without it, those columns are absent.

Both grimgep envs offer both. :class:`GroundTruthEnv` is the two together.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Evaluator(Protocol):
    """An env with named sets of fixed test goals and a score of how well a final state reaches its goal."""

    test_set_names: ClassVar[tuple[str, ...]]
    """Names :meth:`test_states` accepts."""

    def test_states(self, name: str) -> list[Any]:
        """The fixed goals of test set ``name`` (env states)."""

    def evaluate(self, goals: Sequence[Any], finals: Sequence[Any]) -> np.ndarray:
        """Score (n,) of each final state against its goal state (1.0: reached)."""

    def render_state(self, state: Any) -> np.ndarray:
        """The observation (H, W, 3) uint8 of ``state``, leaving the env's own state as it was."""

    def get_state(self) -> Any:
        """The env's current state, in the form :meth:`evaluate` scores."""


def score_name_of(evaluator: Evaluator) -> str:
    """What an evaluator's score is called (``success``, ``F1``): its optional ``score_name``
    attribute, ``score`` without one. Shown in videos; not part of the protocol, so an env without
    it is still an :class:`Evaluator`."""
    return str(getattr(evaluator, "score_name", "score"))


@runtime_checkable
class Annotator(Protocol):
    """An env that labels its states: ground truth the loop's logger compares goals and clusters with."""

    categories: ClassVar[tuple[str, ...]]
    """Exclusive goal categories: every state has exactly one."""
    label_names: ClassVar[tuple[str, ...]]
    """Goal labels, several per state (what an image shows); the categories for envs with one per state."""
    room_names: ClassVar[tuple[str, ...]]
    """Rooms a state can lie in (cluster-quality logging; may be empty); the first is the start room,
    where every episode starts (the logs' share of states and episodes outside it)."""
    distractor_label: ClassVar[str | None]
    """The label marking a distractor state (``"tv_on"`` in both grimgep envs): cluster quality
    measures how well the clusters isolate it. None: no distractor, no quality columns."""
    gt_dim: ClassVar[int]
    """0: each step's ``info["category"]`` gives the category; > 0: ``info`` gives ground-truth
    vectors (:meth:`state_vectors`) and :meth:`ground_truth` computes categories later, for the
    few stored states that need one (they are costly: Explore3D renders each)."""

    def state_vectors(self, info: dict) -> np.ndarray:
        """Batched vector-env ``info`` -> (n, gt_dim) float32 ground-truth vectors."""

    def ground_truth(self, categories: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stored states' ``categories`` (n,) int (-1: not computed) and ``vectors`` (n, gt_dim) ->
        category indices (n,), labels (n, len(label_names)) bool and room indices (n,)."""


@dataclasses.dataclass(frozen=True)
class GoalOutcomes:
    """Where test episodes ended, against their goals: finer measures than the score, for logs."""

    room_names: tuple[str, ...]
    """Rooms the indices below name (the first is where episodes start)."""
    goal_room: np.ndarray
    """(G,) int: room index of each goal's state."""
    final_room: np.ndarray
    """(G,) int: room index of each episode's final state."""
    distance: np.ndarray
    """(G,) float: distance from each final position to its goal's (the env's units: metres in 3D)."""
    heading_error: np.ndarray
    """(G,) float: absolute difference of final and goal headings, in degrees, in [0, 180]."""


@runtime_checkable
class OutcomeDescriber(Protocol):
    """An :class:`Evaluator` that also says where each test episode ended relative to its goal
    (Explore3D: rooms, distance, heading); the loop logs these beside the score."""

    def goal_outcomes(self, goals: Sequence[Any], finals: Sequence[Any]) -> GoalOutcomes:
        """Rooms, distances and heading errors of each (goal, final state) pair."""


class GroundTruthEnv(Evaluator, Annotator, Protocol):
    """Both protocols and a restorable state: what both grimgep envs offer (and the probe needs)."""

    def set_state(self, state: Any) -> np.ndarray: ...


def evaluator_of(env: Any) -> Evaluator | None:
    """``env.unwrapped`` when it offers :class:`Evaluator`, else None."""
    inner = getattr(env, "unwrapped", env)
    return inner if isinstance(inner, Evaluator) else None


def annotator_of(env: Any) -> Annotator | None:
    """``env.unwrapped`` when it offers :class:`Annotator`, else None."""
    inner = getattr(env, "unwrapped", env)
    return inner if isinstance(inner, Annotator) else None
