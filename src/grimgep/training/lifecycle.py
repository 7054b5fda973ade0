"""A run folder's lifecycle: check before writing, start new, resume, overwrite, hold the lock.

:func:`train` is the one entry point (the CLI's ``grimgep train``, sweeps' workers, Python
users): it decides whether ``run_dir`` is a new run, a run to resume or one to replace, checks
everything that can be checked before the file system changes (:func:`check_runnable`), holds
the folder's lock while the :class:`~grimgep.training.loop.Trainer` trains, and leaves no folder
behind when a new run fails before its first checkpoint. The training loop itself never creates,
deletes or locks a folder.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil

from tqdm import tqdm

from grimgep.envs.adapters import EnvFactory
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.loop import RunResult, SamplerFactory, Trainer
from grimgep.training.resolve import ResolvedRun, resolve


def check_runnable(
    cfg: config_mod.TrainConfig, env: EnvFactory | None = None, sampler: SamplerFactory | None = None
) -> tuple[str, ...]:
    """Everything a run needs that can be checked before anything is written or started
    (:func:`grimgep.training.resolve.resolve`, keeping no env: a sweep checks many runs of one env,
    built once). Raises ``ValueError`` saying what to change. Returns the test sets the run
    evaluates on (every set the env offers unless given)."""
    return resolve(cfg, env, sampler, build_env=False).cfg.test_sets


#: Options a resumed run may be given with other values than it was started with: how long it
#: runs, where and on how many threads (no effect on what an epoch computes on one device), and
#: whether it also writes TensorBoard events (logging only).
RESUMABLE = ("epochs", "device", "torch_threads", "tensorboard", "tb_videos")


def resume_config(
    stored: config_mod.TrainConfig, given: config_mod.TrainConfig, run_dir: pathlib.Path
) -> tuple[config_mod.TrainConfig, dict]:
    """The config a resumed run goes on with: ``stored``, with the :data:`RESUMABLE` options of
    ``given`` applied. Returns it and the applied changes ``{field: (old, new)}``; any other
    difference is refused with a ``ValueError`` listing every one of them."""
    diff = config_mod.differences(stored, given)
    refused = {k: v for k, v in diff.items() if k not in RESUMABLE}
    if refused:
        lines = "; ".join(f"{k}: run has {a!r}, given {b!r}" for k, (a, b) in refused.items())
        raise ValueError(
            f"{run_dir} was started with other options than given: {lines}. A resumed run keeps its "
            f"config (only {', '.join('--' + k.replace('_', '-') for k in RESUMABLE)} may change): "
            "drop those options, or start a new run with another --run-dir"
        )
    applied = {k: v for k, v in diff.items() if k in RESUMABLE}
    return dataclasses.replace(stored, **{k: b for k, (_, b) in applied.items()}), applied


@dataclasses.dataclass(frozen=True)
class TrainRequest:
    """One call of :func:`train`, as its start and resume paths take it."""

    cfg: config_mod.TrainConfig
    run_dir: pathlib.Path
    progress: bool
    lock_wait: float
    overwrite: bool
    env: EnvFactory | None
    sampler: SamplerFactory | None

    def say(self, text: str) -> None:
        """A line for the user (``progress``)."""
        if self.progress:
            tqdm.write(text)


def train(
    cfg: config_mod.TrainConfig,
    run_dir: pathlib.Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    lock_wait: float = 0.0,
    env: EnvFactory | None = None,
    sampler: SamplerFactory | None = None,
) -> RunResult:
    """Train one run into ``run_dir``.

    ``env`` / ``sampler``: factories of a Python user's env and goal sampler
    (:class:`~grimgep.training.loop.Trainer`); a resumed run must be given the same ones.

    A new run needs a missing or empty folder (or ``overwrite``); everything it needs is
    checked (:func:`check_runnable`) before the folder is created, so a refused start leaves
    the file system as it was. ``resume`` continues a run folder from its checkpoint with its
    stored config; ``cfg`` must agree with it but for :data:`RESUMABLE` options, which are
    applied (``epochs`` extends or finishes a run). The process holds the folder's lock while
    it trains (:class:`grimgep.training.runs.RunLock`; ``lock_wait``: seconds to wait for it).
    """
    run_dir = pathlib.Path(run_dir)
    if resume and overwrite:
        raise ValueError("choose either --resume or --overwrite, not both")
    if run_dir.exists() and not run_dir.is_dir():
        raise runs.RunExistsError(f"--run-dir {run_dir} is a file, not a folder; choose another --run-dir")
    req = TrainRequest(cfg, run_dir, progress, lock_wait, overwrite, env, sampler)
    return _resume(req) if resume else _start(req)


def _resume(req: TrainRequest) -> RunResult:
    """:func:`train` with ``resume``: the stored config with the resumable options applied, resolved,
    the checkpoint and the metrics checked against each other, then the epochs left."""
    run_dir, say = req.run_dir, req.say
    if runs.is_empty_run_dir(run_dir):
        raise runs.RunNotFoundError(
            f"--resume: {run_dir} {'is empty' if run_dir.exists() else 'does not exist'}; "
            "start the run without --resume, or give the --run-dir of an existing run"
        )
    if not (run_dir / runs.CONFIG).exists():
        raise runs.RunExistsError(
            f"{run_dir} exists but holds no {runs.CONFIG}: it is not a grimgep run; pick another --run-dir"
        )
    stored = config_mod.load(run_dir / runs.CONFIG, validate=False)  # resolve() validates it, once
    cfg, applied = resume_config(stored, req.cfg, run_dir)
    try:
        run = resolve(cfg, req.env, req.sampler)
    except ValueError as e:
        raise ValueError(f"resuming {run_dir}: {e}") from None
    try:
        with runs.RunLock(run_dir, wait=req.lock_wait):
            checkpoint = _checked_checkpoint(run, run_dir)
            epoch = 0 if checkpoint is None else int(checkpoint["epoch"])
            if applied:
                config_mod.save(run.cfg, run_dir / runs.CONFIG)
                say(
                    "resuming with "
                    + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in applied.items())
                    + f" (saved in {run_dir / runs.CONFIG})"
                )
            if run.cfg.epochs > epoch:
                (run_dir / runs.DONE).unlink(missing_ok=True)
            say(
                f"run folder {run_dir}: resuming from epoch {epoch} of {run.cfg.epochs}"
                if checkpoint
                else f"run folder {run_dir}: no checkpoint yet, starting from the beginning"
            )
            return Trainer(run, run_dir, req.progress).run(checkpoint)
    finally:
        run.close()  # its env (the Trainer's own close got there first when it was built)


def _checked_checkpoint(run: ResolvedRun, run_dir: pathlib.Path) -> dict | None:
    """The run's checkpoint (None: none written yet), checked against its metrics and ``--epochs``."""
    checkpoint = runs.load_checkpoint(run_dir) if (run_dir / runs.CHECKPOINT).exists() else None
    epoch = 0 if checkpoint is None else int(checkpoint["epoch"])
    runs.check_metrics(run_dir, epoch)
    if checkpoint is None:
        # a row past the first checkpoint's epoch is written only after that checkpoint
        logged = runs.logged_epochs(run_dir)
        if (run_dir / runs.PREV_CHECKPOINT).exists() or logged > run.cfg.checkpoint_every:
            raise runs.RunFileError(
                run_dir / runs.CHECKPOINT,
                f"is missing, but the run has logged {logged} epochs",
                runs.damaged_checkpoint_remedy(run_dir),
            )
    if run.cfg.epochs < epoch:
        raise ValueError(f"{run_dir} has already trained {epoch} epochs; --epochs must be >= {epoch}")
    return checkpoint


def _start(req: TrainRequest) -> RunResult:
    """:func:`train` of a new run: resolved (so `auto` precision and the test sets are decided and
    stored in its config.json), the folder made (or replaced), then the run; a failure before the
    first checkpoint leaves no folder behind."""
    run_dir, say = req.run_dir, req.say
    run = resolve(req.cfg, req.env, req.sampler)
    try:
        if run.cfg.precision != req.cfg.precision:
            why = f"{run.precision_why}; stored in the run's {runs.CONFIG}"
            say(f"precision {req.cfg.precision} -> {run.cfg.precision} ({why})")
        if not runs.is_empty_run_dir(run_dir):
            if not req.overwrite:
                raise runs.RunExistsError(
                    f"run folder {run_dir} already exists; pass --resume to continue it, --overwrite "
                    "to replace it, or choose another --run-dir"
                )
            with runs.RunLock(run_dir):  # never delete a folder another process writes to
                shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        with runs.RunLock(run_dir, wait=req.lock_wait):
            config_mod.save(run.cfg, run_dir / runs.CONFIG)
            say(f"run folder {run_dir}: new run of {run.cfg.epochs} epochs, {run.cfg.sampler.name} on {run.cfg.env_id}")
            try:
                return Trainer(run, run_dir, req.progress).run()
            except BaseException:
                if not (run_dir / runs.CHECKPOINT).exists():  # nothing to resume: leave no folder that blocks a retry
                    shutil.rmtree(run_dir, ignore_errors=True)
                raise
    finally:
        run.close()  # its env (the Trainer's own close got there first when it was built)
