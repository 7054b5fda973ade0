"""The agent's policy parts and its evaluation, built from a resolved run alone.

:func:`build_agent` builds the reward VAE and SAC a run trains (the Trainer's, and the ones
``grimgep eval`` loads a checkpoint into); :class:`GoalPolicy` acts towards goal images with
them; :func:`build_evaluation` starts a run's evaluation envs on its test goals. Evaluating a
checkpoint needs these three and nothing else of training (no buffer, no goal sampler, no
training envs).
"""

from __future__ import annotations

import numpy as np
import torch

from grimgep.envs import make_vector_env, one_per_process
from grimgep.envs.protocol import Evaluator, evaluator_of
from grimgep.imgep.sac import SAC
from grimgep.imgep.sac_plain import PlainSAC
from grimgep.imgep.vae import ConvVAE, VAETrainer, to_float
from grimgep.perf import torch_dtype
from grimgep.training.collect import Evaluation, Policy, Rollouts
from grimgep.training.resolve import ResolvedRun


def build_agent(run: ResolvedRun) -> tuple[VAETrainer, SAC | PlainSAC]:
    """The run's reward VAE (its trainer) and SAC (``--sac.impl``: fused in its precision, or plain
    float32), seeded by the run's seed."""
    cfg = run.cfg
    if run.tool is None:
        raise ValueError("this ResolvedRun was resolved only to check (build_env=False): it holds no env")
    act_dim = run.tool.action_space.shape[0]
    L = cfg.vae.latent_dim
    vae = VAETrainer(cfg.vae, (cfg.image_size, cfg.image_size, 3), run.device, seed=cfg.seed)
    if cfg.sac.impl == "plain":  # float32 only (resolve() refuses another precision)
        return vae, PlainSAC(2 * L, act_dim, cfg.sac, run.device, seed=cfg.seed)
    dtype = torch_dtype(cfg.precision)
    return vae, SAC(2 * L, act_dim, cfg.sac, run.device, seed=cfg.seed, compute_dtype=dtype)


class GoalPolicy:
    """Acts towards goal images: the reward VAE's encoder gives both latents, SAC's actor the action."""

    def __init__(self, vae: ConvVAE, sac: SAC | PlainSAC, device: torch.device):
        self.vae, self.sac, self.device = vae, sac, device

    def encode(self, images: np.ndarray) -> np.ndarray:
        """``(n, H, W, 3) uint8 -> (n, L)`` posterior means."""
        return self.vae.latent_means(images, self.device)

    def towards(self, goal_images: np.ndarray, deterministic: bool) -> Policy:
        """The policy conditioned on ``goal_images`` (n, H, W, 3), one per env."""
        z_goal = torch.as_tensor(self.encode(goal_images), device=self.device)

        @torch.no_grad()
        def policy(obs: np.ndarray):
            mu, _ = self.vae.encode(to_float(obs, self.device))
            a = self.sac.act(torch.cat([mu, z_goal], 1), deterministic=deterministic)
            return mu.cpu().numpy(), a.cpu().numpy()

        return policy


def run_evaluator(run: ResolvedRun) -> Evaluator | None:
    """The env's evaluator when the run evaluates (ground truth on, test sets decided), else None."""
    offered = evaluator_of(run.tool.unwrapped) if run.cfg.ground_truth else None
    return offered if run.cfg.test_sets else None


def build_evaluation(run: ResolvedRun, encode) -> Evaluation | None:
    """The run's evaluation on its test sets in ``eval_parallel`` envs of its own (None: the run
    evaluates nothing: ground truth off, no test sets, or an env without an evaluator). Close it
    with ``evaluation.rollouts.envs.close()``."""
    cfg = run.cfg
    offered = run_evaluator(run)
    if offered is None:
        return None
    envs = make_vector_env(run.source.make, cfg.eval_parallel, one_per_process(run.tool.unwrapped))
    rollouts = Rollouts(envs, run.facts.episode_steps, cfg.vae.latent_dim, encode, evaluator=offered)
    return Evaluation(rollouts, offered, cfg.test_sets)


__all__ = ["GoalPolicy", "build_agent", "build_evaluation", "run_evaluator"]
