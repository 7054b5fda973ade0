"""Evaluate a checkpoint on the env's fixed test goals; save final frames next to the goals.

The rollouts are training's own evaluation (:meth:`grimgep.training.loop.Trainer.evaluate_set`), so the
success rate at a checkpoint matches the ``test_*`` metric logged at
that epoch.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
from PIL import Image

from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.collect import TestSetResult


def evaluate_checkpoint(
    run_dir: pathlib.Path, test_sets: tuple[str, ...] = (), device: str | None = None, progress: bool = True
) -> tuple[int, list[TestSetResult]]:
    """``(epoch, results)`` of the run's checkpoint on ``test_sets`` (default: the run's)."""
    from tqdm import tqdm

    from grimgep.training.lifecycle import check_runnable
    from grimgep.training.loop import Trainer
    from grimgep.training.snapshot import Snapshot

    run_dir = pathlib.Path(run_dir)
    if not run_dir.exists():
        raise FileNotFoundError(f"{run_dir} does not exist: give the folder of a grimgep run")
    if not (run_dir / runs.CONFIG).exists():
        raise FileNotFoundError(f"{run_dir} holds no {runs.CONFIG}: give the folder of a grimgep run")
    cfg = config_mod.load(run_dir / runs.CONFIG)
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    check_runnable(dataclasses.replace(cfg, test_sets=test_sets or cfg.test_sets))  # names the bad option
    # before any env starts: a damaged file is reported at once
    snapshot = Snapshot.from_dict(runs.load_checkpoint(run_dir, "cpu"))
    with Trainer(dataclasses.replace(cfg, test_sets=test_sets or cfg.test_sets), run_dir) as trainer:
        if trainer.evaluation is None:
            raise ValueError(
                f"{cfg.env_id} offers no test goals (grimgep.envs.protocol.Evaluator): nothing to evaluate"
            )
        trainer.load_state_dict(snapshot)
        out = []
        for name, goals in tqdm(trainer.test_goals.items(), desc="eval", unit="set", disable=not progress):
            out.append(trainer.evaluate_set(name, goals))
        return snapshot.epoch, out


def pairs_image(res: TestSetResult, per_row: int = 5, scale: int = 2, border: int = 2) -> Image.Image:
    """Grid of (goal | final frame) pairs; the pair's frame is green if it scored >= 0.5, red otherwise."""
    g, h, w, _ = res.goal_images.shape
    cell_w, cell_h = 2 * w + 3 * border, h + 2 * border
    rows = -(-g // per_row)
    canvas = np.full((rows * (cell_h + 4), per_row * (cell_w + 4), 3), 255, np.uint8)
    for k in range(g):
        r, c = divmod(k, per_row)
        y, x = r * (cell_h + 4), c * (cell_w + 4)
        color = (40, 170, 60) if res.success[k] >= 0.5 else (200, 40, 40)
        canvas[y : y + cell_h, x : x + cell_w] = color
        canvas[y + border : y + border + h, x + border : x + border + w] = res.goal_images[k]
        canvas[y + border : y + border + h, x + 2 * border + w : x + 2 * border + 2 * w] = res.final_images[k]
    img = Image.fromarray(canvas)
    return img.resize((img.width * scale, img.height * scale), Image.NEAREST)
