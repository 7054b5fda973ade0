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
import functools
import pathlib
import shutil

from tqdm import tqdm

from grimgep.envs import env_source
from grimgep.envs.adapters import EnvFactory
from grimgep.envs.protocol import evaluator_of
from grimgep.perf import resolve_precision
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.loop import RunResult, SamplerFactory, Trainer, pick_device


def _facts_of(source) -> tuple[int, tuple[str, ...] | None, bool]:
    """Build one env: its episode budget, the test sets it offers (None: no evaluator), whether the probe can use it."""
    built, T, _ = source.build()
    try:
        evaluator = evaluator_of(built)
        names = None if evaluator is None else tuple(evaluator.test_set_names)
        probe_ok = all(hasattr(built.unwrapped, m) for m in ("probe_states", "truth_of_states"))
    finally:
        built.close()
    return T, names, probe_ok


@functools.lru_cache(maxsize=16)
def _env_facts(env_id: str, image_size: int, max_episode_steps: int, imports: tuple[str, ...]):
    return _facts_of(env_source(env_id, image_size, max_episode_steps, imports))


def check_runnable(
    cfg: config_mod.TrainConfig, env: EnvFactory | None = None, sampler: SamplerFactory | None = None
) -> tuple[str, ...]:
    """Everything a run needs that can be checked before anything is written or started: the
    config's values, the env (built once: pixels, an episode limit, the test sets it offers), the
    buffer against one epoch's episodes, the device, and a backbone file. Raises ``ValueError``
    saying what to change. Returns the test sets the run evaluates on
    (:func:`grimgep.training.config.resolve_test_sets`: every set the env offers unless given)."""
    cfg.validate(sampler_by_name=sampler is None)
    if env is None:  # a sweep checks many runs of one env: build it once
        facts = _env_facts(cfg.env_id, cfg.image_size, cfg.max_episode_steps, tuple(cfg.imports))
    else:
        facts = _facts_of(env_source(cfg.env_id, cfg.image_size, cfg.max_episode_steps, cfg.imports, env))
    T, test_set_names, probe_ok = facts
    if test_set_names is not None and cfg.ground_truth:
        bad = [t for t in cfg.test_sets or () if t not in test_set_names]
        if bad:
            raise ValueError(
                f"unknown test set{'s' * (len(bad) > 1)} {', '.join(map(repr, bad))} of {cfg.env_id}; "
                f"choose from {', '.join(map(repr, test_set_names))} (--test-sets)"
            )
    if cfg.probe and not probe_ok:
        raise ValueError(f"--probe needs an env that draws ground-truth goal states (grimgep's do), not {cfg.env_id}")
    episodes = cfg.buffer_capacity // (T + 1)
    if episodes < cfg.goals_per_epoch:
        raise ValueError(
            f"buffer_capacity {cfg.buffer_capacity} holds {episodes} episodes of {T + 1} states, fewer "
            f"than one epoch's {cfg.goals_per_epoch}; raise --buffer-capacity to at least "
            f"{cfg.goals_per_epoch * (T + 1)}"
        )
    device = pick_device(cfg.device)
    if cfg.tensorboard:
        from grimgep.extras import require

        require("tensorboard", "tensorboard")
    clustering = cfg.grim.clustering
    if sampler is None and config_mod.SamplerName.parse(cfg.sampler.name).grim and clustering.embedder == "pretrained":
        from grimgep.grim.clustering import check_backbone

        check_backbone(
            clustering.backbone, device, clustering.backbone_runtime, clustering.backbone_input or cfg.image_size
        )
    return config_mod.resolve_test_sets(cfg.test_sets, test_set_names if cfg.ground_truth else ())


#: Options a resumed run may be given with other values than it was started with: how long it
#: runs, where and on how many threads (no effect on what an epoch computes on one device), and
#: whether it also writes TensorBoard events (logging only).
RESUMABLE = ("epochs", "device", "torch_threads", "tensorboard")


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
    say = tqdm.write if progress else (lambda _: None)
    if resume and overwrite:
        raise ValueError("choose either --resume or --overwrite, not both")
    if run_dir.exists() and not run_dir.is_dir():
        raise runs.RunExistsError(f"--run-dir {run_dir} is a file, not a folder; choose another --run-dir")
    if resume:
        return _resume(cfg, run_dir, say, progress, lock_wait, env, sampler)
    return _start(cfg, run_dir, say, progress, lock_wait, overwrite, env, sampler)


def _resume(cfg, run_dir: pathlib.Path, say, progress: bool, lock_wait: float, env, sampler) -> RunResult:
    """:func:`train` with ``resume``: the stored config with the resumable options applied, the
    checkpoint and the metrics checked against each other, then the epochs left."""
    if runs.is_empty_run_dir(run_dir):
        raise runs.RunNotFoundError(
            f"--resume: {run_dir} {'is empty' if run_dir.exists() else 'does not exist'}; "
            "start the run without --resume, or give the --run-dir of an existing run"
        )
    if not (run_dir / runs.CONFIG).exists():
        raise runs.RunExistsError(
            f"{run_dir} exists but holds no {runs.CONFIG}: it is not a grimgep run; pick another --run-dir"
        )
    cfg, applied = resume_config(config_mod.load(run_dir / runs.CONFIG, sampler_by_name=sampler is None), cfg, run_dir)
    check_runnable(cfg, env, sampler)
    with runs.RunLock(run_dir, wait=lock_wait):
        checkpoint = runs.load_checkpoint(run_dir) if (run_dir / runs.CHECKPOINT).exists() else None
        epoch = 0 if checkpoint is None else int(checkpoint["epoch"])
        runs.check_metrics(run_dir, epoch)
        if checkpoint is None:
            # a row past the first checkpoint's epoch is written only after that checkpoint
            logged = runs.logged_epochs(run_dir)
            if (run_dir / runs.PREV_CHECKPOINT).exists() or logged > cfg.checkpoint_every:
                raise runs.RunFileError(
                    run_dir / runs.CHECKPOINT,
                    f"is missing, but the run has logged {logged} epochs",
                    runs.damaged_checkpoint_remedy(run_dir),
                )
        if cfg.epochs < epoch:
            raise ValueError(f"{run_dir} has already trained {epoch} epochs; --epochs must be >= {epoch}")
        if applied:
            config_mod.save(cfg, run_dir / runs.CONFIG)
            say(
                "resuming with "
                + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in applied.items())
                + f" (saved in {run_dir / runs.CONFIG})"
            )
        if cfg.epochs > epoch:
            (run_dir / runs.DONE).unlink(missing_ok=True)
        say(
            f"run folder {run_dir}: resuming from epoch {epoch} of {cfg.epochs}"
            if checkpoint
            else f"run folder {run_dir}: no checkpoint yet, starting from the beginning"
        )
        return Trainer(cfg, run_dir, progress, env=env, sampler=sampler).run(checkpoint)


def _start(cfg, run_dir: pathlib.Path, say, progress: bool, lock_wait: float, overwrite: bool, env, sampler):
    """:func:`train` of a new run: everything checked, `auto` precision and the test sets decided and
    stored in its config.json, the folder made (or replaced), then the run; a failure before the first
    checkpoint leaves no folder behind."""
    test_sets = check_runnable(cfg, env, sampler)
    # `auto` and the env's test sets are decided here, once: the run's config.json stores them
    precision, why = resolve_precision(cfg.precision, str(pick_device(cfg.device)))
    if precision != cfg.precision:
        say(f"precision {cfg.precision} -> {precision} ({why}; stored in the run's {runs.CONFIG})")
    cfg = dataclasses.replace(cfg, precision=precision, test_sets=test_sets)
    if not runs.is_empty_run_dir(run_dir):
        if not overwrite:
            raise runs.RunExistsError(
                f"run folder {run_dir} already exists; pass --resume to continue it, --overwrite "
                "to replace it, or choose another --run-dir"
            )
        with runs.RunLock(run_dir):  # never delete a folder another process writes to
            shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with runs.RunLock(run_dir, wait=lock_wait):
        config_mod.save(cfg, run_dir / runs.CONFIG)
        say(f"run folder {run_dir}: new run of {cfg.epochs} epochs, {cfg.sampler.name} on {cfg.env_id}")
        try:
            return Trainer(cfg, run_dir, progress, env=env, sampler=sampler).run()
        except BaseException:
            if not (run_dir / runs.CHECKPOINT).exists():  # nothing to resume: leave no folder that blocks a retry
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
