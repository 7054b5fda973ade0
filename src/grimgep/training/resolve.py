"""A run resolved once: every decision a run's config leaves open, made in one place.

:func:`resolve` turns a :class:`~grimgep.training.config.TrainConfig` (and a Python user's env or
sampler factory) into a :class:`ResolvedRun`: the config validated (user modules imported, enum
fields typed), the sampler name parsed, the device and precision chosen, the env built once and
its facts known (episode budget, test sets, probe support), the test sets decided, and everything
that can be refused before a file is written checked. :func:`grimgep.training.lifecycle.train`
resolves a run before it touches the run folder, and the
:class:`~grimgep.training.loop.Trainer` builds its parts from the result without deciding
again. ``tests/test_resolve.py`` counts each decision during a one-epoch run.
"""

from __future__ import annotations

import dataclasses
import functools

import gymnasium as gym
import torch

from grimgep.envs import env_source
from grimgep.envs.adapters import EnvFactory, EnvSource
from grimgep.envs.protocol import annotator_of, evaluator_of
from grimgep.perf import Precision, resolve_precision
from grimgep.training import config as config_mod
from grimgep.training.factories import SamplerFactory


def pick_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else the CPU; a named device that is absent is refused."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for but CUDA is not available; use --device cpu or auto")
    return dev


@dataclasses.dataclass(frozen=True)
class EnvFacts:
    """What one built env says about itself."""

    episode_steps: int
    """``T``: steps per episode (``--max-episode-steps``, else the env's registered limit)."""
    test_set_names: tuple[str, ...] | None
    """The test sets its evaluator offers; None when it offers no evaluator."""
    probe_ok: bool
    """Whether it draws ground-truth goal states (``--probe`` needs them)."""
    rooms_known: bool = False
    """Whether it tells each stored state's room without rendering (``--oracle-lean`` needs it)."""


def _facts_of(env: gym.Env, T: int) -> EnvFacts:
    evaluator = evaluator_of(env)
    names = None if evaluator is None else tuple(evaluator.test_set_names)
    u = env.unwrapped
    probe_ok = all(hasattr(u, m) for m in ("probe_states", "truth_of_states"))
    rooms_known = (
        annotator_of(env) is not None
        and bool(u.room_names)
        and (hasattr(u, "rooms_of_vectors") or u.gt_dim == 0)  # StoredGroundTruth's rooms without a render
    )
    return EnvFacts(T, names, probe_ok, rooms_known)


@functools.lru_cache(maxsize=16)
def _cached_facts(env_id: str, image_size: int, max_episode_steps: int, imports: tuple[str, ...]) -> EnvFacts:
    """A registered env's facts, one build per distinct env (a sweep checks many runs of one env)."""
    built, T, _ = env_source(env_id, image_size, max_episode_steps, imports).build()
    try:
        return _facts_of(built, T)
    finally:
        built.close()


@dataclasses.dataclass(frozen=True)
class ResolvedRun:
    """A run with nothing left to decide. Holds the one env built to learn the facts (``tool``);
    whoever resolved it hands it to the :class:`~grimgep.training.loop.Trainer` (which closes it) or
    calls :meth:`close`."""

    cfg: config_mod.TrainConfig
    """The config, validated, with ``precision`` and ``test_sets`` resolved (what ``config.json`` stores)."""
    sampler_name: config_mod.SamplerName | None
    """``--sampler.name`` parsed; None when a Python factory builds the sampler (the name is its label)."""
    device: torch.device
    precision_why: str
    """Why ``cfg.precision`` is what it is (``as asked``, or how ``auto`` chose)."""
    source: EnvSource
    facts: EnvFacts
    tool: gym.Env | None
    """The env built for the facts, adapted as the stepped ones are (None: resolved only to check)."""
    env_notes: tuple[str, ...]
    """One line per adapter put on the env."""
    sampler_factory: SamplerFactory | None
    _open: list[bool] = dataclasses.field(default_factory=lambda: [True], repr=False, compare=False)

    def close(self) -> None:
        """Close ``tool`` (idempotent)."""
        if self.tool is not None and self._open[0]:
            self._open[0] = False
            self.tool.close()


def resolve(
    cfg: config_mod.TrainConfig,
    env: EnvFactory | None = None,
    sampler: SamplerFactory | None = None,
    *,
    build_env: bool = True,
) -> ResolvedRun:
    """Resolve ``cfg`` (see the module docstring); ``ValueError`` saying what to change.
    ``build_env=False``: only check (a sweep checking its runs), with the env's facts cached per env
    and no env kept."""
    cfg = dataclasses.replace(cfg)  # validate() types fields: leave the caller's object as given
    name = cfg.validate(sampler_by_name=sampler is None)
    device = pick_device(cfg.device)
    precision, why = resolve_precision(cfg.precision, str(device))
    if cfg.sac.impl == "plain" and precision is not Precision.fp32:
        raise ValueError(
            f"--sac.impl plain runs in float32 only; this run resolved precision {precision}: add --precision fp32"
        )
    source = env_source(cfg.env_id, cfg.image_size, cfg.max_episode_steps, cfg.imports, env)
    if build_env or env is not None:
        tool, T, notes = source.build()
        facts = _facts_of(tool, T)
    else:
        facts = _cached_facts(cfg.env_id, cfg.image_size, cfg.max_episode_steps, tuple(cfg.imports))
        tool, notes = None, []
    try:
        test_sets = _check(cfg, name, facts, device)
    except BaseException:
        if tool is not None:
            tool.close()
        raise
    if not build_env and tool is not None:
        tool.close()
        tool = None
    cfg = dataclasses.replace(cfg, precision=precision, test_sets=test_sets)
    return ResolvedRun(cfg, name, device, why, source, facts, tool, tuple(notes), sampler)


def _check(
    cfg: config_mod.TrainConfig, name: config_mod.SamplerName | None, facts: EnvFacts, device: torch.device
) -> tuple[str, ...]:
    """What the env's facts and the device can refuse; returns the test sets the run evaluates on
    (every set the env offers unless ``--test-sets`` names them)."""
    if facts.test_set_names is not None and cfg.ground_truth:
        bad = [t for t in cfg.test_sets or () if t not in facts.test_set_names]
        if bad:
            raise ValueError(
                f"unknown test set{'s' * (len(bad) > 1)} {', '.join(map(repr, bad))} of {cfg.env_id}; "
                f"choose from {', '.join(map(repr, facts.test_set_names))} (--test-sets)"
            )
    if cfg.probe and not facts.probe_ok:
        raise ValueError(f"--probe needs an env that draws ground-truth goal states (grimgep's do), not {cfg.env_id}")
    if cfg.oracle_lean and not (facts.rooms_known and cfg.ground_truth):
        raise ValueError(
            f"--oracle-lean needs the ground truth of each stored state's room without rendering (grimgep's envs, "
            f"with ground truth on); {cfg.env_id}{' has it off' if facts.rooms_known else ' has none'}"
        )
    T = facts.episode_steps
    episodes = cfg.buffer_capacity // (T + 1)
    if episodes < cfg.goals_per_epoch:
        raise ValueError(
            f"buffer_capacity {cfg.buffer_capacity} holds {episodes} episodes of {T + 1} states, fewer "
            f"than one epoch's {cfg.goals_per_epoch}; raise --buffer-capacity to at least "
            f"{cfg.goals_per_epoch * (T + 1)}"
        )
    if cfg.tensorboard:
        from grimgep.extras import require

        require("tensorboard", "tensorboard")
    clustering = cfg.grim.clustering
    if name is not None and name.grim and clustering.embedder == "pretrained":
        from grimgep.grim.clustering import check_backbone

        check_backbone(
            clustering.backbone, device, clustering.backbone_runtime, clustering.backbone_input or cfg.image_size
        )
    return config_mod.resolve_test_sets(cfg.test_sets, facts.test_set_names if cfg.ground_truth else ())


__all__ = ["EnvFacts", "ResolvedRun", "pick_device", "resolve"]
