"""The training loop, its run folders, its config and presets, and the logger's ground truth.

``from grimgep.training import train, Trainer`` (loaded on first use: importing the config alone
never loads torch).
"""

from __future__ import annotations

from typing import Any

__all__ = ["train", "Trainer", "SamplerContext", "TrainConfig"]


def __getattr__(name: str) -> Any:
    if name == "train":
        from grimgep.training.lifecycle import train

        return train
    if name in ("Trainer", "SamplerContext"):
        from grimgep.training import loop

        return getattr(loop, name)
    if name == "TrainConfig":
        from grimgep.training.config import TrainConfig

        return TrainConfig
    raise AttributeError(f"module 'grimgep.training' has no attribute {name!r}")
