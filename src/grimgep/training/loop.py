"""The IMGEP training loop (the paper's Algorithm 2): a run trained to its last epoch.

:class:`Trainer` is the loop: warm-up or a checkpoint, then each epoch's phases
(:class:`grimgep.training.epoch.EpochPhases`), its log (:class:`grimgep.training.record.EpochRecorder`
makes it, :class:`grimgep.training.logger.RunLogger` writes it) and every ``checkpoint_every``
epochs a checkpoint. Epoch ``k`` writes the ``metrics.csv`` row and ``clusters.jsonl`` line with
``epoch`` = k. Run folders (new, resume, overwrite, lock) are :mod:`grimgep.training.lifecycle`'s;
the run's decisions :mod:`grimgep.training.resolve`'s, its parts :mod:`grimgep.training.parts`'s.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time

import numpy as np
import torch
from tqdm import tqdm

import grimgep  # noqa: F401  (registers the envs)
from grimgep.envs.adapters import EnvFactory
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.epoch import Collected, EpochPhases, sac_batch
from grimgep.training.eta import EpochEta, clock
from grimgep.training.logger import EpochLog, RunLogger
from grimgep.training.parts import RunParts, SamplerContext, SamplerFactory, build_parts, build_sampler
from grimgep.training.record import COMPOSITION_SAMPLE, LOG_STREAM, EpochRecorder
from grimgep.training.resolve import ResolvedRun, pick_device, resolve
from grimgep.training.snapshot import Snapshot


@dataclasses.dataclass
class RunResult:
    run_dir: pathlib.Path
    epochs_done: int
    last_test: dict[str, float]
    wall_time: float


class Trainer(EpochPhases):
    """Trains one run to ``cfg.epochs``: from its start or a checkpoint, each epoch's phases, log and checkpoint.

    The phases, the parts and the state they advance are :class:`EpochPhases`' (``tr.sampler``,
    ``tr.warmup()``...); :meth:`run_epoch` is one epoch with its log, :meth:`run` the loop.
    ``env``: a factory of the user's env (default: ``cfg.env_id``); ``sampler``: a factory of the
    user's goal sampler (default: the one ``cfg.sampler.name`` names). Use it as a context
    manager, or call :meth:`close`, to close its envs when not calling :meth:`run`.
    """

    def __init__(
        self,
        cfg: config_mod.TrainConfig | ResolvedRun,
        run_dir: pathlib.Path,
        progress: bool = False,
        *,
        env: EnvFactory | None = None,
        sampler: SamplerFactory | None = None,
    ):
        if isinstance(cfg, ResolvedRun) and (env is not None or sampler is not None):
            raise ValueError("a ResolvedRun holds its env and sampler factories: give them to resolve(), not Trainer")
        resolved = cfg if isinstance(cfg, ResolvedRun) else resolve(cfg, env, sampler)
        self.resolved, self.run_dir, self.progress = resolved, pathlib.Path(run_dir), progress
        self.parts: RunParts | None = None
        if resolved.cfg.torch_threads:
            torch.set_num_threads(resolved.cfg.torch_threads)
        self.parts = build_parts(resolved, self.say)  # closes what it started when a part fails
        super().__init__(resolved, self.parts, progress)
        self.recorder = EpochRecorder(
            self.cfg.seed,
            self.sampler,
            self.buffer,
            self.truth,
            self.T + 1,
            self.test_sets,
            self.evaluation is not None,
            None if self.probe is None else (self.probe.env.categories, self.probe.env.label_names),
            self.cfg.tensorboard,
        )
        self.wall_offset = 0.0  # wall time of earlier sessions of this run

    def close(self) -> None:
        """Close every env (idempotent)."""
        (self.resolved if self.parts is None else self.parts).close()
        self.envs = self.eval_envs = None

    def __enter__(self) -> Trainer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run_epoch(self) -> EpochLog:
        """Epoch ``self.epoch + 1``: its phases, then its log (``metrics.csv`` row and ``clusters.jsonl`` line)."""
        return self.recorder.record(self.run_phases())

    # -- checkpoints ---------------------------------------------------------------------------
    def snapshot(self, wall: float) -> Snapshot:
        return Snapshot(
            epoch=self.epoch,
            env_steps=self.env_steps,
            wall_time=wall,
            rng=self.rng.bit_generator.state,
            vae=self.vae.state_dict(),
            sac=self.sac.state_dict(),
            buffer=self.buffer.state_dict(),
            sampler=self.sampler.state_dict(),
            sampler_gen=self.sampler_gen.get_state(),
            truth=None if self.truth is None else self.truth.state_dict(),
            eval_steps=0 if self.evaluation is None else self.evaluation.eval_steps,
        )

    def state_dict(self, wall: float) -> dict:
        return self.snapshot(wall).to_dict()

    def load_state_dict(self, d: dict | Snapshot) -> None:
        try:
            self._load(d if isinstance(d, Snapshot) else Snapshot.from_dict(d))
        except (KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:  # shapes or keys of another config
            raise runs.RunFileError(
                self.run_dir / runs.CHECKPOINT,
                f"does not match the run's {runs.CONFIG} ({type(e).__name__}: {str(e)[:300]})",
                "restore the config.json the run was started with, or pass --overwrite to start again",
            ) from None

    def _load(self, s: Snapshot) -> None:
        self.epoch, self.wall_offset = int(s.epoch), float(s.wall_time)
        self.collector.env_steps = int(s.env_steps)
        if self.evaluation is not None:
            self.evaluation.rollouts.env_steps = int(s.eval_steps)
        self.rng.bit_generator.state = s.rng
        self.vae.load_state_dict(s.vae)
        self.sac.load_state_dict(s.sac)
        self.buffer.load_state_dict(s.buffer)
        self.sampler.load_state_dict(s.sampler)
        self.sampler_gen.set_state(s.sampler_gen)
        if self.truth is not None and s.truth is not None:
            self.truth.load_state_dict(s.truth)

    def run(self, checkpoint: dict | Snapshot | None = None) -> RunResult:
        """Train to ``cfg.epochs``, from ``checkpoint`` (a loaded ``checkpoint.pt``) or from the
        start; the envs are closed however it ends."""
        try:
            return self._run(checkpoint)
        finally:
            self.close()

    def _run(self, checkpoint) -> RunResult:
        start = time.perf_counter()
        if checkpoint is not None:
            self.load_state_dict(checkpoint)
        else:
            self.warmup()
        categories = list(self.truth.categories) if self.truth is not None else []
        with RunLogger(self.run_dir, self.epoch, categories, self.cfg.tensorboard) as logger:
            return self._epochs(logger, start)

    def _epochs(self, logger: RunLogger, start: float) -> RunResult:
        last_test: dict[str, float] = {}
        # the ETA is priced phase by phase (grimgep.training.eta), not tqdm's mean seconds per epoch
        bar = tqdm(
            total=self.cfg.epochs,
            initial=self.epoch,
            desc="epochs",
            unit="ep",
            disable=not self.progress,
            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
        )
        eta = EpochEta(self.cfg)
        while self.epoch < self.cfg.epochs:
            log = self.run_epoch()
            eta.observe(self.epoch, log.row)
            wall = self.wall_offset + time.perf_counter() - start
            row = logger.write(self.epoch, log, wall)
            if not np.isnan(row.get("test_success", np.nan)):
                last_test = {name: row[f"test_{name}"] for name in self.test_sets}
            left = eta.seconds_left(self.epoch)
            bar.set_postfix_str(
                ", ".join(
                    [
                        f"{clock(left)} left" if left is not None else "",
                        *(f"{k}={v:.2f}" for k, v in last_test.items()),
                    ]
                ),
                refresh=False,
            )
            if self.epoch % self.cfg.checkpoint_every == 0 or self.epoch == self.cfg.epochs:
                runs.save_checkpoint(self.run_dir, self.state_dict(wall))
            bar.update(1)
        bar.close()
        (self.run_dir / runs.DONE).write_text(f"{self.epoch}\n")
        return RunResult(self.run_dir, self.epoch, last_test, self.wall_offset + time.perf_counter() - start)


__all__ = [
    "COMPOSITION_SAMPLE",
    "LOG_STREAM",
    "Collected",
    "RunResult",
    "SamplerContext",
    "SamplerFactory",
    "Trainer",
    "build_sampler",
    "pick_device",
    "sac_batch",
]
