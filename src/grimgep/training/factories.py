"""What a Python user hands the loop to build a goal sampler of their own: its context and the factory type.

Defined apart from :mod:`grimgep.training.parts` (which builds the run's parts) so that
:mod:`grimgep.training.resolve` can name the factory without importing the parts module, which
imports it: the training package has no import circle, type-only imports included.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch

from grimgep.imgep.samplers import GoalSampler, GoalSpace
from grimgep.training import config as config_mod


@dataclasses.dataclass(frozen=True)
class SamplerContext:
    """What a goal-sampler factory may build its sampler from (``Trainer(..., sampler=factory)``)."""

    cfg: config_mod.TrainConfig
    """The run's config (``cfg.sampler``, ``cfg.grim``...)."""
    space: GoalSpace
    """The buffer's slots, its live goal-candidate and valid masks, the exploration start."""
    image_shape: tuple[int, int, int]
    device: torch.device
    seed: int


#: ``(context) -> goal sampler``: how Python users hand the loop a sampler of their own.
SamplerFactory = Callable[[SamplerContext], GoalSampler]

__all__ = ["SamplerContext", "SamplerFactory"]
