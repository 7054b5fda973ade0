"""Evaluate a checkpoint on the env's fixed test goals; save final frames next to the goals.

The rollouts are training's own evaluation (:func:`grimgep.training.policy.build_evaluation` and
:class:`~grimgep.training.policy.GoalPolicy`, which the Trainer uses too), so the success rate at a
checkpoint matches the ``test_*`` metric logged at that epoch.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
from PIL import Image

from grimgep.envs.adapters import EnvFactory
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.collect import TestSetResult


def run_folder(run_dir: pathlib.Path) -> pathlib.Path:
    """``run_dir`` as a path, or a clear error if it is not the folder of a grimgep run."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.exists():
        raise FileNotFoundError(f"{run_dir} does not exist: give the folder of a grimgep run")
    if not (run_dir / runs.CONFIG).exists():
        raise FileNotFoundError(f"{run_dir} holds no {runs.CONFIG}: give the folder of a grimgep run")
    return run_dir


def evaluate_checkpoint(
    run_dir: pathlib.Path,
    test_sets: tuple[str, ...] = (),
    device: str | None = None,
    progress: bool = True,
    keep: int = 0,
    env: EnvFactory | None = None,
) -> tuple[int, list[TestSetResult]]:
    """``(epoch, results)`` of the run's checkpoint on ``test_sets`` (default: the run's). Builds the
    checkpoint's policy and the evaluation envs only (no buffer, sampler or training envs).
    ``keep``: each set's first ``keep`` episodes are kept step by step (``episodes``, for videos);
    ``env``: the factory of the user's env the run was trained with in Python (default: its ``env_id``)."""
    from tqdm import tqdm

    from grimgep.training.policy import GoalPolicy, build_agent, build_evaluation
    from grimgep.training.resolve import resolve
    from grimgep.training.snapshot import Snapshot

    run_dir = run_folder(run_dir)
    cfg = config_mod.load(run_dir / runs.CONFIG, validate=False)  # resolve() validates it
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    run = resolve(dataclasses.replace(cfg, test_sets=test_sets or cfg.test_sets), env)  # names the bad option
    evaluation = None
    try:
        snapshot = Snapshot.from_dict(runs.load_checkpoint(run_dir, "cpu"))  # before any env starts
        vae, sac = build_agent(run)
        try:
            vae.load_state_dict(snapshot.vae)
            sac.load_state_dict(snapshot.sac)
        except (KeyError, ValueError, RuntimeError, TypeError) as e:  # the shapes or keys of another config
            raise runs.RunFileError(
                run_dir / runs.CHECKPOINT,
                f"does not match the run's {runs.CONFIG} ({type(e).__name__}: {str(e)[:300]})",
                "restore the config.json the run was started with",
            ) from None
        policy = GoalPolicy(vae.model, sac, run.device)
        evaluation = build_evaluation(run, policy.encode)
        if evaluation is None:
            raise ValueError(
                f"{cfg.env_id} offers no test goals (grimgep.envs.protocol.Evaluator): nothing to evaluate; "
                "`grimgep eval RUN --video --goals buffer:K` shows K goals the run's own sampler draws"
            )
        out = []
        for name, goals in tqdm(evaluation.test_goals.items(), desc="eval", unit="set", disable=not progress):
            out.append(
                evaluation.evaluate_set(name, goals, lambda images: policy.towards(images, deterministic=True), keep)
            )
        return snapshot.epoch, out
    finally:
        if evaluation is not None:
            evaluation.rollouts.envs.close()
        run.close()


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
