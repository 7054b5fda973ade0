"""The ``grimgep`` command line: one entry point, subcommands.

``grimgep train quick --sampler.name countbased --sampler.alpha -0.5 --run-dir runs/cb``
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated

import tyro

from grimgep import config as config_mod
from grimgep import rollout


@dataclasses.dataclass
class TrainCommand:
    """Train one IMGEP agent; writes config.json, metrics.csv and checkpoint.pt into the run folder."""

    config: Annotated[config_mod.TrainConfig, tyro.conf.arg(name="")]
    run_dir: pathlib.Path | None = None
    """Run folder (default: a new runs/<preset>-<sampler>-seed<seed>[-k])."""
    resume: bool = False
    """Continue an existing run folder from its last checkpoint."""
    overwrite: bool = False
    """Delete an existing run folder and start again."""


def fresh_dir(base: pathlib.Path) -> pathlib.Path:
    """``base``, or ``base-2``, ``base-3``... whichever does not exist yet (default run folders only)."""
    path, k = base, 2
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def train_main(argv: list[str]) -> None:
    from grimgep.train import train

    presets = {
        name: (fn.__doc__.strip().splitlines()[0], TrainCommand(config=fn()))
        for name, fn in config_mod.PRESETS.items()
    }
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["quick", *argv]  # the default preset
    cmd = tyro.extras.overridable_config_cli(presets, args=argv, prog="grimgep train")
    cfg = cmd.config
    preset = argv[0] if argv and argv[0] in presets else "run"
    run_dir = cmd.run_dir or fresh_dir(pathlib.Path("runs") / f"{preset}-{cfg.sampler.name}-seed{cfg.seed}")
    try:
        cfg.validate()
        result = train(cfg, run_dir, resume=cmd.resume, overwrite=cmd.overwrite)
    except (ValueError, FileExistsError) as e:
        raise SystemExit(f"grimgep train: error: {e}") from None
    tests = ", ".join(f"{k} {v:.3f}" for k, v in result.last_test.items())
    print(f"done: {result.epochs_done} epochs in {result.wall_time:.0f} s; test success: {tests}; run folder: {run_dir}")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    commands = {"train": "train one agent (presets: " + ", ".join(config_mod.PRESETS) + ")",
                "rollout": "random-policy rollout: PNG strip and goal-category counts"}
    if argv and argv[0] == "train":
        return train_main(argv[1:])
    if argv and argv[0] == "rollout":
        return rollout.main(tyro.cli(rollout.RolloutConfig, args=argv[1:], prog="grimgep rollout"))
    print("usage: grimgep {" + ",".join(commands) + "} [--help]\n")
    for k, v in commands.items():
        print(f"  {k:10s} {v}")
    if argv and argv[0] not in ("-h", "--help"):
        print(f"\nunknown command {argv[0]!r}", file=sys.stderr)
        raise SystemExit(2)


if __name__ == "__main__":
    main()
