"""SAC written plainly, as CleanRL writes it: ``nn.Linear`` layers, autograd, one update function.

The reference the fast :class:`grimgep.imgep.sac.SAC` is tested against (``tests/test_sac_plain.py``:
the same weights, batches and noise give the same losses, statistics and parameters after each
step, in float32 and within bf16's rounding in bfloat16), and a choice of its own
(``--sac.impl plain``). The losses are those of the module docstring of :mod:`grimgep.imgep.sac`:
all three at the pre-step parameters, then every parameter's Adam step, then the soft target
update. Float32 only; the interface is :class:`~grimgep.imgep.sac.SAC`'s (``act``, ``update``,
``update_many``, ``state_dict``, ``load_state_dict``).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import nn

from grimgep.imgep.config import SACConfig
from grimgep.imgep.sac import LOG_STD_MAX, LOG_STD_MIN, SAC, SACBatch, SACStats, squashed_gaussian


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    """``Linear -> ReLU -> ... -> Linear`` over ``sizes`` (no activation after the last layer)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers += [nn.Linear(a, b)] + ([nn.ReLU()] if i < len(sizes) - 2 else [])
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """``obs -> (mean, log_std)`` of the tanh-squashed Gaussian policy (log-std clamped)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.act_dim = act_dim
        self.net = mlp((obs_dim, *hidden, 2 * act_dim))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).split(self.act_dim, dim=-1)  # (B, A) each
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class QNetwork(nn.Module):
    """``(obs, action) -> Q (B,)``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp((obs_dim + act_dim, *hidden, 1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], 1)).squeeze(-1)


class PlainSAC:
    """SAC with twin Q networks and automatic entropy tuning, in plain PyTorch.

    The initial weights are the fused :class:`~grimgep.imgep.sac.SAC`'s for the same seed (drawn
    by it, then copied), and the noise comes from a generator seeded the same way, so the two
    implementations start from, and step through, the same numbers."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig, device: torch.device | str = "cpu", seed=None):
        fused = SAC(obs_dim, act_dim, cfg, device, seed)  # draws the initial weights and seeds the generator
        self.cfg, self.obs_dim, self.act_dim, self.device = cfg, obs_dim, act_dim, fused.device
        self.compute_dtype = torch.float32
        hidden = tuple(int(h) for h in cfg.hidden_sizes)
        self.actor = Actor(obs_dim, act_dim, hidden).to(self.device)
        self.qf1, self.qf2 = (QNetwork(obs_dim, act_dim, hidden).to(self.device) for _ in range(2))
        copy_from_fused(self, fused)
        self.qf1_target, self.qf2_target = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        self.log_alpha = nn.Parameter(fused.log_alpha.detach().clone())
        self.target_entropy = fused.target_entropy
        self.gen = fused.gen
        q_params = [*self.qf1.parameters(), *self.qf2.parameters()]
        self.q_optimizer = torch.optim.Adam(q_params, lr=cfg.lr)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    def noise(self, batch_size: int) -> torch.Tensor:
        return torch.randn((batch_size, self.act_dim), generator=self.gen, device=self.device)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        mean, log_std = self.actor(obs.to(self.device, torch.float32))
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * self.noise(len(mean)))

    def losses(self, batch: SACBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, SACStats]:
        """The critic, policy and temperature losses of one step at the current parameters, and its stats."""
        obs, actions = batch.obs.to(self.device), batch.actions.to(self.device)
        rewards, next_obs = batch.rewards.to(self.device).reshape(-1), batch.next_obs.to(self.device)
        not_done = 1.0 if batch.dones is None else 1.0 - batch.dones.to(self.device).reshape(-1)
        alpha = self.log_alpha.detach().exp()

        # critic: the soft Bellman target from the target networks at a' ~ pi(s')
        with torch.no_grad():
            a_next, logp_next = squashed_gaussian(*self.actor(next_obs), self.noise(len(obs)))
            q_next = torch.minimum(self.qf1_target(next_obs, a_next), self.qf2_target(next_obs, a_next))
            y = rewards + self.cfg.gamma * not_done * (q_next - alpha * logp_next)
        q1, q2 = self.qf1(obs, actions), self.qf2(obs, actions)
        q_loss = 0.5 * (F.mse_loss(q1, y) + F.mse_loss(q2, y))

        # actor: a~ ~ pi(s) through the critics, whose own gradients from it are not kept
        a_pi, logp = squashed_gaussian(*self.actor(obs), self.noise(len(obs)))
        critics = [*self.qf1.parameters(), *self.qf2.parameters()]
        for p in critics:
            p.requires_grad_(False)
        q_pi = torch.minimum(self.qf1(obs, a_pi), self.qf2(obs, a_pi))
        for p in critics:
            p.requires_grad_(True)
        policy_loss = (alpha * logp - q_pi).mean()

        # temperature: towards the target entropy
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        q_mean = 0.5 * (q1.detach().mean() + q2.detach().mean())
        stats = SACStats(
            q_loss.item(),
            policy_loss.item(),
            alpha.item(),
            alpha_loss.item(),
            -logp.detach().mean().item(),
            q_mean.item(),
        )
        return q_loss, policy_loss, alpha_loss, stats

    def update(self, batch: SACBatch) -> SACStats:
        """One step: the losses, every optimizer's step from one backward, then the soft target update."""
        q_loss, policy_loss, alpha_loss, stats = self.losses(batch)
        optimizers = (self.q_optimizer, self.actor_optimizer, self.alpha_optimizer)
        for opt in optimizers:
            opt.zero_grad()
        (q_loss + policy_loss + alpha_loss).backward()
        for opt in optimizers:
            opt.step()
        with torch.no_grad():
            for net, target in ((self.qf1, self.qf1_target), (self.qf2, self.qf2_target)):
                for p, t in zip(net.parameters(), target.parameters(), strict=True):
                    t.mul_(1.0 - self.cfg.tau).add_(self.cfg.tau * p)
        return stats

    def update_many(self, batches: Iterable[SACBatch]) -> SACStats:
        stats = [self.update(b) for b in batches]
        if not stats:
            raise ValueError("PlainSAC.update_many: got no batches; pass at least one SACBatch")
        return SACStats(*(sum(getattr(s, f) for s in stats) / len(stats) for f in SACStats.__dataclass_fields__))

    def state_dict(self) -> dict:
        nets = ("actor", "qf1", "qf2", "qf1_target", "qf2_target")
        opts = ("q_optimizer", "actor_optimizer", "alpha_optimizer")
        return {
            **{k: getattr(self, k).state_dict() for k in nets + opts},
            "log_alpha": self.log_alpha.detach().clone(),
            "generator": self.gen.get_state(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "impl": "plain",
        }

    def load_state_dict(self, d: dict) -> None:
        if d.get("impl") != "plain":
            raise ValueError(
                "PlainSAC.load_state_dict: this checkpoint holds the fused SAC; resume it with --sac.impl fused"
            )
        for k in (
            "actor",
            "qf1",
            "qf2",
            "qf1_target",
            "qf2_target",
            "q_optimizer",
            "actor_optimizer",
            "alpha_optimizer",
        ):
            getattr(self, k).load_state_dict(d[k])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])
        self.gen.set_state(d["generator"].cpu())


def copy_from_fused(plain: PlainSAC, fused: SAC) -> None:
    """The fused SAC's policy and critics' weights into the plain one's ``nn.Linear`` layers (the
    fused keeps weights as ``(in, out)``, the twin critics stacked, layer 0 split in obs and action parts)."""
    with torch.no_grad():
        linears = [m for m in plain.actor.net if isinstance(m, nn.Linear)]
        for lin, w, b in zip(linears, fused.policy.weights, fused.policy.biases, strict=True):
            lin.weight.copy_(w.t())
            lin.bias.copy_(b)
        for k, qf in enumerate((plain.qf1, plain.qf2)):
            linears = [m for m in qf.net if isinstance(m, nn.Linear)]
            linears[0].weight.copy_(torch.cat([fused.q.w0_obs[k], fused.q.w0_act[k]], 0).t())
            linears[0].bias.copy_(fused.q.b0[k, 0])
            for lin, w, b in zip(linears[1:], fused.q.weights, fused.q.biases, strict=True):
                lin.weight.copy_(w[k].t())
                lin.bias.copy_(b[k, 0])
