"""A run's parts, built by one function from its resolved run.

:func:`build_parts` builds, in this order, everything one run trains and steps: the reward VAE and
SAC (:func:`grimgep.training.policy.build_agent`), the replay buffer and the stored states' ground
truth, the goal sampler (the config's, or a Python user's factory), the probe's goal source, then
the training and evaluation envs. The :class:`~grimgep.training.loop.Trainer` runs the epoch's
phases over the :class:`RunParts` it is given and builds nothing itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import gymnasium as gym
import torch

from grimgep.envs import make_vector_env, one_per_process
from grimgep.envs.protocol import Evaluator, annotator_of, evaluator_of
from grimgep.grim.config import ClusterSampling
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.buffer import EpisodeBuffer
from grimgep.imgep.sac import SAC
from grimgep.imgep.sac_plain import PlainSAC
from grimgep.imgep.samplers import GoalSampler, GoalSpace, check_sampler, make_sampler
from grimgep.imgep.vae import VAETrainer
from grimgep.training import config as config_mod
from grimgep.training.collect import Evaluation, Rollouts
from grimgep.training.factories import SamplerContext, SamplerFactory
from grimgep.training.ground_truth import StoredGroundTruth
from grimgep.training.policy import GoalPolicy, build_agent, build_evaluation, run_evaluator
from grimgep.training.probe import GroundTruthProbe
from grimgep.training.resolve import ResolvedRun


def build_sampler(ctx: SamplerContext, name: config_mod.SamplerName | None = None) -> GoalSampler:
    """The run's goal sampler from its config: ``--sampler.name``'s registered sampler, wrapped in
    GRIMGEP for ``grim-*`` names. ``name``: the name as the run resolved it
    (:class:`~grimgep.training.resolve.ResolvedRun`); parsed from ``ctx.cfg`` when not given."""
    cfg = ctx.cfg
    name = config_mod.SamplerName.parse(cfg.sampler.name) if name is None else name
    inner = make_sampler(name.underlying, cfg.sampler, ctx.space)
    if not name.grim:
        return inner
    mode = ClusterSampling(cfg.cluster_sampling)
    return Grimgep(inner, cfg.grim, ctx.space, ctx.image_shape, mode, ctx.device, cfg.seed)


@dataclasses.dataclass
class RunParts:
    """Owns what one run trains and steps; :meth:`close` closes its envs (idempotent)."""

    run: ResolvedRun
    tool_env: gym.Env
    """The resolved run's env, unwrapped: its own API (ground truth, evaluator, annotator)."""
    evaluator: Evaluator | None
    """The env's evaluator when the run evaluates (ground truth on and test sets), else None."""
    vae: VAETrainer
    sac: SAC | PlainSAC
    policy: GoalPolicy
    buffer: EpisodeBuffer
    truth: StoredGroundTruth | None
    sampler: GoalSampler
    sampler_gen: torch.Generator
    probe: GroundTruthProbe | None
    envs: gym.vector.VectorEnv | None = None
    collector: Rollouts | None = None
    evaluation: Evaluation | None = None

    def close(self) -> None:
        for envs in (self.envs, None if self.evaluation is None else self.evaluation.rollouts.envs):
            if envs is not None:
                envs.close()
        self.envs = None
        self.run.close()


def build_parts(run: ResolvedRun, say: Callable[[str], None]) -> RunParts:
    """Every part of ``run`` (see the module docstring), each reading what the one before it found;
    ``say`` prints a line for the user. Whatever was started is closed when a part fails."""
    if run.tool is None:
        raise ValueError("this ResolvedRun was resolved only to check (build_env=False): it holds no env")
    parts = None
    try:
        parts = _modules(run, say)
        _start_envs(parts, say)
        return parts
    except BaseException:
        (run if parts is None else parts).close()
        raise


def _modules(run: ResolvedRun, say: Callable[[str], None]) -> RunParts:
    """The algorithm's modules: reward VAE, SAC, buffer (and the stored states' ground truth), goal sampler."""
    cfg, tool_env = run.cfg, run.tool.unwrapped
    for note in run.env_notes:
        say(f"env {run.source.name}: {note}")
    annotator = annotator_of(tool_env) if cfg.ground_truth else None
    image_shape = (cfg.image_size, cfg.image_size, 3)
    act_dim = run.tool.action_space.shape[0]
    vae, sac = build_agent(run)
    what = "SAC's hidden layers in bfloat16" if cfg.precision == "bf16" else "float32 throughout"
    why = run.precision_why
    say(f"precision: {cfg.precision} ({what}{'; ' + why if why != 'as asked' else ''})")
    buffer = EpisodeBuffer(cfg.buffer_capacity, run.facts.episode_steps, image_shape, act_dim, cfg.vae.latent_dim)
    truth = StoredGroundTruth(annotator, buffer.capacity) if annotator is not None else None
    space = GoalSpace(buffer.capacity, buffer.goal_candidates, cfg.start_exploration, buffer.valid)
    ctx = SamplerContext(cfg, space, image_shape, run.device, cfg.seed)
    factory = run.sampler_factory
    sampler: GoalSampler = build_sampler(ctx, run.sampler_name) if factory is None else factory(ctx)
    check_sampler(sampler)
    if cfg.oracle_lean and not callable(getattr(sampler, "lean", None)):
        raise ValueError(
            f"--oracle-lean leans GRIMGEP's cluster draws; the sampler {type(sampler).__name__} has no lean()"
        )
    sampler_gen = torch.Generator(device=run.device).manual_seed(cfg.seed + 1)
    probe = GroundTruthProbe(tool_env) if cfg.probe else None
    if probe is not None:
        say("probe: exploration goals from the ground truth over the test sets' regions (a diagnostic)")
    evaluator = run_evaluator(run)
    policy = GoalPolicy(vae.model, sac, run.device)
    return RunParts(run, tool_env, evaluator, vae, sac, policy, buffer, truth, sampler, sampler_gen, probe)


def _start_envs(parts: RunParts, say: Callable[[str], None]) -> None:
    """The envs that step, training and evaluation, each with its own step counter."""
    run = parts.run
    cfg = run.cfg
    if parts.evaluator is None:
        if not cfg.ground_truth:
            why_not = "ground-truth logging is off"
        elif evaluator_of(parts.tool_env) is not None:
            why_not = "no test sets"
        else:
            why_not = "the env offers no test goals (grimgep.envs.protocol.Evaluator)"
        say(f"no evaluation: {why_not}")
    n_eval = cfg.eval_parallel if parts.evaluator is not None else 0
    say(f"starting {cfg.goals_per_epoch} + {n_eval} {run.source.name} envs (training, evaluation)")
    parts.envs = make_vector_env(run.source.make, cfg.goals_per_epoch, one_per_process(parts.tool_env))
    T, L = run.facts.episode_steps, cfg.vae.latent_dim
    parts.collector = Rollouts(parts.envs, T, L, parts.policy.encode, parts.truth)
    parts.evaluation = build_evaluation(run, parts.policy.encode)


__all__ = ["RunParts", "SamplerContext", "SamplerFactory", "build_parts", "build_sampler"]
