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


class Trainer:
    """Trains one run to ``cfg.epochs``: from its start or a checkpoint, each epoch's phases, log and checkpoint.

    Composed of one object for each job: :attr:`parts` (every part of the run, built once by
    :func:`~grimgep.training.parts.build_parts`: ``tr.parts.sampler``, ``tr.parts.buffer``...),
    :attr:`phases` (an epoch's phases over those parts, and the state they advance:
    ``tr.phases.warmup()``, ``tr.phases.epoch``), :attr:`recorder` (an epoch's result as its log).
    :meth:`run_epoch` is one epoch with its log, :meth:`run` the loop. ``env``: a factory of the
    user's env (default: ``cfg.env_id``); ``sampler``: a factory of the user's goal sampler
    (default: the one ``cfg.sampler.name`` names). Use it as a context manager, or call
    :meth:`close`, to close its envs when not calling :meth:`run`.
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
        self.resolved, self.cfg, self.run_dir, self.progress = resolved, resolved.cfg, pathlib.Path(run_dir), progress
        self.parts: RunParts | None = None
        if self.cfg.torch_threads:
            torch.set_num_threads(self.cfg.torch_threads)
        self.parts = build_parts(resolved, self.say)  # closes what it started when a part fails
        self.phases = EpochPhases(resolved, self.parts, progress)
        probe = self.parts.probe
        self.recorder = EpochRecorder(
            self.cfg.seed,
            self.parts,
            resolved.facts.episode_steps + 1,
            self.cfg.test_sets,
            self.parts.evaluation is not None,
            None if probe is None else (probe.env.categories, probe.env.label_names),
            self.cfg.tensorboard,
        )
        self.wall_offset = 0.0  # wall time of earlier sessions of this run

    def say(self, text: str) -> None:
        """A line for the user watching (``progress``), printed at once."""
        if self.progress:
            tqdm.write(text)

    def close(self) -> None:
        """Close every env (idempotent)."""
        (self.resolved if self.parts is None else self.parts).close()

    def __enter__(self) -> Trainer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run_epoch(self) -> EpochLog:
        """Epoch ``phases.epoch + 1``: its phases, then its log (``metrics.csv`` row and ``clusters.jsonl`` line)."""
        return self.recorder.record(self.phases.run_phases())

    # -- checkpoints ---------------------------------------------------------------------------
    def snapshot(self, wall: float) -> Snapshot:
        p, ph = self.parts, self.phases
        return Snapshot(
            epoch=ph.epoch,
            env_steps=ph.env_steps,
            wall_time=wall,
            rng=ph.rng.bit_generator.state,
            vae=p.vae.state_dict(),
            sac=p.sac.state_dict(),
            buffer=p.buffer.state_dict(),
            sampler=p.sampler.state_dict(),
            sampler_gen=p.sampler_gen.get_state(),
            truth=None if p.truth is None else p.truth.state_dict(),
            eval_steps=0 if p.evaluation is None else p.evaluation.eval_steps,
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
        p, ph = self.parts, self.phases
        ph.epoch, self.wall_offset = int(s.epoch), float(s.wall_time)
        p.collector.env_steps = int(s.env_steps)
        if p.evaluation is not None:
            p.evaluation.rollouts.env_steps = int(s.eval_steps)
        ph.rng.bit_generator.state = s.rng
        p.vae.load_state_dict(s.vae)
        p.sac.load_state_dict(s.sac)
        p.buffer.load_state_dict(s.buffer)
        p.sampler.load_state_dict(s.sampler)
        p.sampler_gen.set_state(s.sampler_gen)
        if p.truth is not None and s.truth is not None:
            p.truth.load_state_dict(s.truth)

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
            self.phases.warmup()
        truth = self.parts.truth
        categories = list(truth.categories) if truth is not None else []
        with RunLogger(self.run_dir, self.phases.epoch, categories, self.cfg.tensorboard) as logger:
            return self._epochs(logger, start)

    def _epochs(self, logger: RunLogger, start: float) -> RunResult:
        """The loop: each epoch's phases (Algorithm 2's body), its log, the progress bar, a checkpoint."""
        ph = self.phases
        last_test: dict[str, float] = {}
        # the ETA is priced phase by phase (grimgep.training.eta), not tqdm's mean seconds per epoch
        bar = tqdm(
            total=self.cfg.epochs,
            initial=ph.epoch,
            desc="epochs",
            unit="ep",
            disable=not self.progress,
            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
        )
        eta = EpochEta(self.cfg)
        while ph.epoch < self.cfg.epochs:
            log = self.run_epoch()  # sample goals, roll out, train the VAE and SAC, the sampler's update; its log
            wall = self.wall_offset + time.perf_counter() - start
            logger.write(ph.epoch, log, wall)
            eta.observe(ph.epoch, log.times)  # the typed phase times (the log's own included), not the CSV row
            last_test = log.tests or last_test
            left = eta.seconds_left(ph.epoch)
            bar.set_postfix_str(
                ", ".join(
                    [
                        f"{clock(left)} left" if left is not None else "",
                        *(f"{k}={v:.2f}" for k, v in last_test.items()),
                    ]
                ),
                refresh=False,
            )
            if ph.epoch % self.cfg.checkpoint_every == 0 or ph.epoch == self.cfg.epochs:
                runs.save_checkpoint(self.run_dir, self.state_dict(wall))
            bar.update(1)
        bar.close()
        (self.run_dir / runs.DONE).write_text(f"{ph.epoch}\n")
        return RunResult(self.run_dir, ph.epoch, last_test, self.wall_offset + time.perf_counter() - start)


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
