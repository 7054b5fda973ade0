"""Soft Actor-Critic (SAC) for continuous actions, goal-conditioning agnostic.

The agent sees flat observation vectors; a goal-conditioned caller concatenates
``[state_latent, goal_latent]`` itself. The algorithm is standard SAC with automatic
entropy tuning, as in rlkit / Stable-Baselines3 / CleanRL:

* tanh-squashed diagonal Gaussian policy, log-std clamped to ``[-20, 2]``, with the
  tanh log-det correction in the log-probability;
* twin Q networks with polyak-averaged target copies;
  ``y = r + gamma * (1 - done) * (min_k Q_targ_k(s', a') - alpha * log pi(a' | s'))``
  with ``a' ~ pi(. | s')``;
* critic loss ``0.5 * sum_k mean((Q_k(s, a) - y)^2)`` (the SB3 convention);
* policy loss ``mean(alpha * log pi(a~|s) - min_k Q_k(s, a~))``, ``a~ ~ pi(. | s)``;
* entropy loss ``-mean(log_alpha * (log pi(a~|s) + target_entropy))``;
* soft target update with ``tau`` after every gradient step.

Order of the losses: like rlkit, all three losses of one step are computed at the same
(pre-step) parameters and then every parameter takes its Adam step; ``alpha`` in the
critic target and in the policy loss is the pre-step value (as in SB3 and rlkit).

Speed (the work removed relative to SB3's ``SAC.train``; numerics stay float32 SAC):

* the twin critic is one ensemble: first layer one ``(in, 2*H1)`` matmul, the rest
  ``baddbmm`` over weights of shape ``(2, in, out)``;
* ``Q(s, a)`` and ``Q(s, pi(s))`` are evaluated in one forward over ``2B`` rows, with
  the observation part of the first layer computed once; a hand-written backward
  (:class:`_TwinQTrainFn`) accumulates weight gradients from the ``Q(s, a)`` rows only,
  so the policy loss sends gradients to the action ``pi(s)`` but never computes (and
  discards) gradients for the Q parameters, as SB3 does;
* one backward pass for all three losses, one fused Adam over all parameters,
  polyak with ``torch._foreach_lerp_``, and no ``.item()`` inside :meth:`SAC.update_many`.

Precision (``SAC(..., compute_dtype=torch.bfloat16)``, ``--precision bf16``): the matrix
products of every *hidden* layer (the first layer and each layer before the last) run in
bfloat16, forward and backward, with float32 accumulation inside the GEMM and bfloat16
results (what ``torch.autocast`` does for ``mm``); their weights are cast from the float32
masters once per forward. Float32 stays for: the master weights, their gradients and Adam's
state (one fused float32 Adam), the output layers (the Q heads ``H -> 1`` and the policy's
``H -> 2A`` head, input cast up), so Q values, TD targets, the critic loss, means, log-stds,
``tanh``, log-probabilities, the entropy temperature and the polyak update are float32
throughout. The bf16 layers run through their own functions (:func:`linear_relu`,
:class:`_TwinQTrainFnLowP`, :class:`_MLPTrainFnLowP`); ``compute_dtype=torch.float32`` (the
default) runs the float32 code above, unchanged.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn

from grimgep.imgep.config import SACConfig

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)


@dataclasses.dataclass
class SACBatch:
    """One minibatch of transitions."""

    obs: torch.Tensor  # (B, obs_dim) float32
    actions: torch.Tensor  # (B, act_dim) in [-1, 1]
    rewards: torch.Tensor  # (B,)
    next_obs: torch.Tensor  # (B, obs_dim)
    dones: torch.Tensor | None = None  # (B,) float 0/1; None = never terminal


@dataclasses.dataclass
class SACStats:
    """Scalars of one update (or the mean over several)."""

    q_loss: float
    policy_loss: float
    alpha: float
    alpha_loss: float
    entropy: float  # -mean log pi(a~|s) over the batch
    q_mean: float  # mean of Q_k(s, a) over the batch and both critics


# --------------------------------------------------------------------------- pure functions


def td_target(
    rewards: torch.Tensor,  # (B,)
    dones: torch.Tensor | None,  # (B,) 0/1 or None
    gamma: float,
    q1_next: torch.Tensor,  # (B,) Q_targ_1(s', a')
    q2_next: torch.Tensor,  # (B,) Q_targ_2(s', a')
    logp_next: torch.Tensor,  # (B,) log pi(a' | s')
    alpha: torch.Tensor | float,
) -> torch.Tensor:  # (B,)
    """Soft Bellman target ``r + gamma * (1 - done) * (min(q1, q2) - alpha * logp)``."""
    soft_v = torch.minimum(q1_next, q2_next) - alpha * logp_next
    if dones is None:
        return rewards + gamma * soft_v
    return rewards + gamma * (1.0 - dones) * soft_v


def squashed_gaussian(
    mean: torch.Tensor,  # (B, A)
    log_std: torch.Tensor,  # (B, A), already clamped
    noise: torch.Tensor,  # (B, A) standard normal
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample ``a = tanh(mean + std * noise)`` and its log-density.

    ``log pi(a) = sum_i [log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2)]`` with the
    stable form ``log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u))``.
    Returns ``(a (B, A), logp (B,))``.
    """
    u = mean + log_std.exp() * noise  # (B, A) pre-squash action
    log_gauss = -0.5 * noise.square() - log_std - _HALF_LOG_2PI  # (B, A)
    log_det = 2.0 * (_LOG_2 - u - nn.functional.softplus(-2.0 * u))  # (B, A)
    return torch.tanh(u), (log_gauss - log_det).sum(-1)


def add_relu_(x: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """In place ``x <- relu(x + other)`` (broadcasting ``other``), one pass on CPU."""
    if x.device.type == "cpu":
        return torch.ops.aten._add_relu_(x, other)
    return x.add_(other).relu_()


def _fused_linear_pointwise():
    """oneDNN's fused ``linear + bias + activation`` (``torch.ops.mkldnn._linear_pointwise``,
    the kernel torch's inductor uses on CPU), or None where this torch build lacks it or this
    CPU cannot run oneDNN's bfloat16 kernels (no AVX-512: an AVX2-only CPU fails to create the
    primitive; ``addmm`` then computes in bfloat16 without oneDNN)."""
    try:
        if torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported():
            return torch.ops.mkldnn._linear_pointwise
    except (AttributeError, RuntimeError):
        pass
    return None


_LINEAR_POINTWISE = _fused_linear_pointwise()


def linear_relu(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``relu(x @ w + b)``: x (N, in), w (in, out), b (out,), all of one dtype -> (N, out).

    Without autograd, bfloat16 on CPU runs as one oneDNN call (bias and ReLU in the GEMM's
    epilogue, faster than ``baddbmm`` + ``relu_``: ``docs/precision``); elsewhere ``addmm`` +
    ``relu``, differentiable.
    """
    if (
        _LINEAR_POINTWISE is not None
        and x.dtype == torch.bfloat16
        and x.device.type == "cpu"
        and not (torch.is_grad_enabled() and (x.requires_grad or w.requires_grad or b.requires_grad))
    ):
        return _LINEAR_POINTWISE(x, w.t(), b, "relu", [None], "")
    return torch.relu(torch.addmm(b, x, w))


def polyak_(target: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """In place ``target <- tau * online + (1 - tau) * target``."""
    with torch.no_grad():
        torch._foreach_lerp_(target, online, tau)


# --------------------------------------------------------------------------- networks


def _uniform(shape: tuple[int, ...], fan_in: int, gen: torch.Generator, device: torch.device) -> torch.Tensor:
    """``nn.Linear``'s default init, ``U(-1/sqrt(fan_in), 1/sqrt(fan_in))``, from ``gen``."""
    bound = 1.0 / math.sqrt(fan_in)
    return (torch.rand(shape, generator=gen, device=device) * 2.0 - 1.0) * bound


class GaussianPolicy(nn.Module):
    """ReLU MLP ``obs -> (mean, log_std)``; weights stored ``(in, out)`` for ``addmm``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator, device: torch.device):
        super().__init__()
        sizes = (obs_dim, *hidden, 2 * act_dim)
        self.act_dim = act_dim
        self.weights = nn.ParameterList(
            nn.Parameter(_uniform((i, o), i, gen, device)) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.biases = nn.ParameterList(
            nn.Parameter(_uniform((o,), i, gen, device)) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )

    def forward(self, obs: torch.Tensor, cdt: torch.dtype | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs (B, obs_dim) -> mean (B, A), log_std (B, A)`` (log-std clamped).

        ``cdt``: the hidden layers' compute dtype (None: the parameters' own, float32 in
        :class:`SAC`); the output layer always computes in the parameters' dtype.
        """
        if cdt is not None and cdt != self.biases[0].dtype:
            out = _MLPTrainFnLowP.apply(cdt, obs, *self.weights, *self.biases)  # (B, 2A)
            mean, log_std = out.split(self.act_dim, dim=-1)
            return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        h = obs
        n = len(self.weights)
        fused = not torch.is_grad_enabled()  # no autograd: matmul, then bias + ReLU in one pass
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if fused and i < n - 1:
                h = add_relu_(torch.mm(h, w), b)  # (B, out)
                continue
            h = torch.addmm(b, h, w)  # (B, out)
            if i < n - 1:
                h = torch.relu(h)
        mean, log_std = h.split(self.act_dim, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class TwinQ(nn.Module):
    """An ensemble of ``E = 2`` ReLU MLPs ``(obs, action) -> Q`` with stacked weights.

    Layer 0 is split in an observation part ``w0_obs (E, obs_dim, H0)`` and an action part
    ``w0_act (E, act_dim, H0)``; all layers are ``(E, in, out)`` for ``baddbmm`` and the
    activations are kept contiguous as ``(E, N, H)``. Each critic ``k`` is mathematically
    ``Linear(obs_dim + act_dim, H0) -> ReLU -> ... -> Linear(., 1)`` (weights transposed).
    """

    n_critics = 2

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator, device: torch.device):
        super().__init__()
        e, h0, fan0 = self.n_critics, hidden[0], obs_dim + act_dim
        w0 = _uniform((e, fan0, h0), fan0, gen, device)  # (E, fan0, H0), nn.Linear's init per critic
        self.w0_obs = nn.Parameter(w0[:, :obs_dim].contiguous())
        self.w0_act = nn.Parameter(w0[:, obs_dim:].contiguous())
        self.b0 = nn.Parameter(_uniform((e, 1, h0), fan0, gen, device))
        sizes = (*hidden, 1)
        self.weights = nn.ParameterList(
            nn.Parameter(_uniform((e, i, o), i, gen, device)) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.biases = nn.ParameterList(
            nn.Parameter(_uniform((e, 1, o), i, gen, device)) for i, o in zip(sizes[:-1], sizes[1:], strict=True)
        )

    def params(self) -> list[torch.Tensor]:
        """All parameters in the fixed order used by :class:`_TwinQTrainFn`."""
        return [self.w0_obs, self.w0_act, self.b0, *self.weights, *self.biases]

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, cdt: torch.dtype | None = None) -> torch.Tensor:
        """``obs (B, obs_dim), actions (B, A) -> Q (E, B)``, without autograd: the target critic's
        forward (training's critic goes through :class:`_TwinQTrainFn`, whose reference is
        :class:`grimgep.imgep.sac_plain.PlainSAC`).

        ``cdt``: the hidden layers' compute dtype (None: the parameters' own); the Q heads
        always compute in the parameters' dtype.
        """
        if torch.is_grad_enabled():
            raise RuntimeError(
                "TwinQ.forward runs without autograd (the target critic): call it under torch.no_grad(); "
                "gradients of the critic come from _TwinQTrainFn"
            )
        e = self.n_critics
        if cdt is not None and cdt != self.b0.dtype:
            x = torch.cat([obs, actions], 1).to(cdt)  # (B, obs_dim + A)
            ws = [torch.cat([self.w0_obs, self.w0_act], 1), *self.weights[:-1]]  # (E, in, out) each
            bs = [self.b0, *self.biases[:-1]]
            q = []
            for k in range(e):
                h = x
                for w, b in zip(ws, bs, strict=True):
                    h = linear_relu(h, w[k].to(cdt), b[k, 0].to(cdt))  # (B, out)
                q.append(torch.addmm(self.biases[-1][k, 0], h.to(self.b0.dtype), self.weights[-1][k]).squeeze(-1))
            return torch.stack(q)  # (E, B)
        x = torch.cat([obs, actions], 1)  # (B, obs_dim + A)
        w0 = torch.cat([self.w0_obs, self.w0_act], 1)  # (E, obs_dim + A, H0)
        h = add_relu_(torch.matmul(x, w0), self.b0)  # matmul, then bias + ReLU in one pass: (E, B, H0)
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = add_relu_(torch.bmm(h, w), b)  # (E, B, out)
        return torch.baddbmm(self.biases[-1], h, self.weights[-1]).squeeze(-1)  # (E, B)


_threshold_backward = torch.ops.aten.threshold_backward


class _TwinQTrainFn(torch.autograd.Function):
    """``Q(s, a)`` and ``Q(s, pi(s))`` of a :class:`TwinQ` in one pass over ``2B`` rows.

    Forward returns ``q (E, 2, B)``: branch 0 at the replay actions, branch 1 at the
    policy actions. Backward gives the Q parameters gradients from branch 0 only (the
    critic loss) and the policy actions gradients from branch 1 only (the policy loss);
    the gradients SB3 computes for the Q parameters from the policy loss and then throws
    away are never computed. Numerically it is the standard SAC gradient.
    """

    @staticmethod
    def forward(ctx: Any, obs: torch.Tensor, act_data: torch.Tensor, act_pi: torch.Tensor, *params: torch.Tensor):
        n_layers = (len(params) - 3) // 2
        w0o, w0a, b0 = params[:3]
        ws, bs = params[3 : 3 + n_layers], params[3 + n_layers :]
        bsz = obs.shape[0]
        e = w0o.shape[0]
        z_obs = torch.baddbmm(b0, obs.expand(e, *obs.shape), w0o)  # (E, B, H0): shared by both branches
        # activations are (2, E, B, H), branch-major, so each branch's (E, B, H) block is
        # contiguous for the backward; every matmul writes into its branch block (out=)
        x = obs.new_empty(2, e, bsz, z_obs.shape[-1])
        for br, act in enumerate((act_data, act_pi)):
            torch.bmm(act.expand(e, *act.shape), w0a, out=x[br])  # (E, B, H0) action part
        add_relu_(x, z_obs)  # relu(obs part + action part + b0)
        hs = [x]
        for i in range(n_layers):
            y = obs.new_empty(2, e, bsz, ws[i].shape[-1])  # (2, E, B, out)
            for br in range(2):
                torch.bmm(x[br], ws[i], out=y[br])
            x = add_relu_(y, bs[i]) if i < n_layers - 1 else y.add_(bs[i])  # bias (+ ReLU) in one pass
            if i < n_layers - 1:
                hs.append(x)
        ctx.save_for_backward(obs, act_data, *hs, *params)
        ctx.n_layers = n_layers
        return x.squeeze(-1).transpose(0, 1)  # (E, 2, B)

    @staticmethod
    def backward(ctx: Any, g_q: torch.Tensor):
        saved = ctx.saved_tensors
        n_layers = ctx.n_layers
        obs, act_data = saved[0], saved[1]
        hs = saved[2 : 2 + n_layers]  # post-ReLU inputs of layers 1..n: (2, E, B, in)
        params = saved[2 + n_layers :]
        ws = params[3 : 3 + n_layers]
        bsz = obs.shape[0]
        e = ws[0].shape[0]
        g_q = g_q.reshape(e, 2, bsz)
        # critic branch (branch 0): weight and bias grads, and the grad down to layer 0
        g = g_q[:, 0].unsqueeze(-1)  # (E, B, 1)
        g_ws: list[torch.Tensor] = [None] * n_layers  # type: ignore[list-item]
        g_bs: list[torch.Tensor] = [None] * n_layers  # type: ignore[list-item]
        for i in reversed(range(n_layers)):
            x = hs[i][0]  # (E, B, in) post-ReLU input of layer i+1, replay-action branch
            g_ws[i] = torch.bmm(x.transpose(1, 2), g)  # (E, in, out)
            g_bs[i] = g.sum(1, keepdim=True)  # (E, 1, out)
            g = _threshold_backward(torch.bmm(g, ws[i].transpose(1, 2)), x, 0.0)  # (E, B, in)
        g_w0o = torch.matmul(obs.t(), g)  # (E, obs_dim, H0)
        g_w0a = torch.matmul(act_data.t(), g)  # (E, A, H0)
        g_b0 = g.sum(1, keepdim=True)  # (E, 1, H0)
        g_act_pi = None
        if ctx.needs_input_grad[2]:
            # policy branch (branch 1): input grads only. Under min(Q1, Q2) each row has a
            # nonzero grad for one critic only; on CPU skip the all-zero rows exactly.
            g_pi = g_q[:, 1]  # (E, B)
            w0a = params[1]
            if g_pi.device.type == "cpu":
                g_act_pi = torch.zeros(bsz, w0a.shape[1], dtype=g_pi.dtype, device=g_pi.device)
                for k in range(e):
                    rows = g_pi[k].nonzero().squeeze(1)  # (n_k,) rows where critic k is the min
                    if rows.numel() == 0:
                        continue
                    gk = g_pi[k, rows].unsqueeze(-1)  # (n_k, 1)
                    for i in reversed(range(n_layers)):
                        xk = hs[i][1, k].index_select(0, rows)  # (n_k, in)
                        gk = _threshold_backward(gk @ ws[i][k].t(), xk, 0.0)  # (n_k, in)
                    g_act_pi.index_add_(0, rows, gk @ w0a[k].t())  # (B, A)
            else:  # dense: no host sync
                gp = g_pi.unsqueeze(-1)  # (E, B, 1)
                for i in reversed(range(n_layers)):
                    gp = _threshold_backward(torch.bmm(gp, ws[i].transpose(1, 2)), hs[i][1], 0.0)
                g_act_pi = torch.bmm(gp, w0a.transpose(1, 2)).sum(0)  # (B, A)
        return (None, None, g_act_pi, g_w0o, g_w0a, g_b0, *g_ws, *g_bs)


class _TwinQTrainFnLowP(torch.autograd.Function):
    """:class:`_TwinQTrainFn` with the hidden layers in a low precision ``cdt`` (bfloat16).

    The same values and gradients (up to bfloat16 rounding): forward returns ``q (E, 2, B)``
    in the parameters' dtype; backward gives the Q parameters gradients from branch 0 (the
    replay actions) only and the policy actions gradients from branch 1 only. What differs
    is the layout, chosen by measurement on oneDNN (AMX): elementwise passes over bfloat16
    activations cost as much as the GEMMs, so each critic's hidden layer is one fused
    ``linear + bias + ReLU`` over the ``2B`` stacked rows of both branches
    (:func:`linear_relu`), with the observation part of layer 0 computed per branch (a
    ``K = obs_dim + act_dim`` GEMM costs no more in bfloat16 than the ``K = act_dim`` one).
    Casts: the hidden weights to ``cdt`` once per call, the last hidden activation to the
    parameters' dtype for the Q head, and every gradient of a parameter back to it.
    """

    @staticmethod
    def forward(
        ctx: Any,
        cdt: torch.dtype,
        obs: torch.Tensor,
        act_data: torch.Tensor,
        act_pi: torch.Tensor,
        *params: torch.Tensor,
    ):
        n_layers = (len(params) - 3) // 2
        w0o, w0a, b0 = params[:3]
        ws, bs = params[3 : 3 + n_layers], params[3 + n_layers :]
        bsz, obs_dim = obs.shape
        e = w0o.shape[0]
        rows = torch.cat([torch.cat([obs, act_data], 1), torch.cat([obs, act_pi], 1)], 0).to(cdt)  # (2B, O + A)
        # hidden layers l = 0 .. n-1, weights (E, in, out) and biases (E, 1, out) in cdt
        w_hidden = [torch.cat([w0o, w0a], 1).to(cdt), *(w.to(cdt) for w in ws[:-1])]
        b_hidden = [b0.to(cdt), *(b.to(cdt) for b in bs[:-1])]
        q = []
        hs: list[torch.Tensor] = []  # per critic k, per hidden layer l: post-ReLU (2B, out) at k * n_layers + l
        for k in range(e):
            h = rows
            for w, b in zip(w_hidden, b_hidden, strict=True):
                h = linear_relu(h, w[k], b[k, 0])  # (2B, out)
                hs.append(h)
            q.append(torch.addmm(bs[-1][k, 0], h.to(ws[-1].dtype), ws[-1][k]))  # (2B, 1) the head
        ctx.save_for_backward(rows, *hs, *w_hidden, ws[-1])
        ctx.dims = (n_layers, e, bsz, obs_dim)
        return torch.stack(q).view(e, 2, bsz)  # (E, 2, B)

    @staticmethod
    def backward(ctx: Any, g_q: torch.Tensor):
        n_layers, e, bsz, obs_dim = ctx.dims
        saved = ctx.saved_tensors
        rows, hs = saved[0], saved[1 : 1 + e * n_layers]
        w_hidden, w_head = saved[1 + e * n_layers : -1], saved[-1]
        cdt, mdt = rows.dtype, w_head.dtype
        need_pi = ctx.needs_input_grad[3]
        # rows [0, B): the critic branch, whose grads reach the Q parameters; rows [B, 2B): the
        # policy branch, whose grads reach the policy actions only. Both go down each layer in
        # one GEMM of 2B rows (B rows when the actions need no grad); weight and bias grads
        # read the first B rows only.
        n = 2 * bsz if need_pi else bsz
        g_q = g_q.reshape(e, 2 * bsz, 1)[:, :n]  # (E, n, 1)
        g_w = [torch.empty(e, *w.shape[1:], dtype=mdt, device=w.device) for w in (*w_hidden, w_head)]
        g_b = [torch.empty(e, 1, w.shape[-1], dtype=mdt, device=w.device) for w in (*w_hidden, w_head)]
        g_act_pi = torch.zeros(bsz, rows.shape[1] - obs_dim, dtype=mdt, device=rows.device) if need_pi else None
        for k in range(e):
            h_k = [h[:n] for h in hs[k * n_layers : (k + 1) * n_layers]]  # (n, out) each, layer 0 first
            ins = [rows[:n], *h_k[:-1]]  # the input of each hidden layer, (n, in)
            g = g_q[k]  # (n, 1)
            g_w[-1][k] = h_k[-1][:bsz].to(mdt).t() @ g[:bsz]  # (H, 1) the head
            g_b[-1][k] = g[:bsz].sum(0)
            gh = _threshold_backward(g.to(cdt) * w_head[k].t().to(cdt), h_k[-1], 0.0)  # (n, H) in cdt
            for layer in reversed(range(n_layers)):
                x = ins[layer]  # (n, in)
                g_w[layer][k] = x[:bsz].t() @ gh[:bsz]  # (in, out), cast into mdt
                g_b[layer][k] = gh[:bsz].sum(0)
                if layer:
                    gh = _threshold_backward(gh @ w_hidden[layer][k].t(), x, 0.0)  # (n, in)
            if need_pi:  # the action rows of layer 0
                g_act_pi += gh[bsz:] @ w_hidden[0][k, obs_dim:].t()  # (B, A)
        g_w0o, g_w0a = g_w[0][:, :obs_dim].contiguous(), g_w[0][:, obs_dim:].contiguous()
        return (None, None, None, g_act_pi, g_w0o, g_w0a, g_b[0], *g_w[1:], *g_b[1:])


class _MLPTrainFnLowP(torch.autograd.Function):
    """The policy's MLP ``x -> head`` with its hidden layers in ``cdt`` (bfloat16), for training.

    Forward: each hidden layer one fused ``linear + bias + ReLU`` (:func:`linear_relu`), the
    head in the parameters' dtype; backward by hand (autograd's bfloat16 ``addmm`` + ``relu``
    measured slower). ``params`` are the weights ``(in, out)`` then the biases ``(out,)``;
    the input needs no gradient (observations).
    """

    @staticmethod
    def forward(ctx: Any, cdt: torch.dtype, x: torch.Tensor, *params: torch.Tensor):
        n = len(params) // 2
        ws, bs = params[:n], params[n:]
        w_hidden = [w.to(cdt) for w in ws[:-1]]
        h = x.to(cdt)
        hs = [h]
        for w, b in zip(w_hidden, bs[:-1], strict=True):
            h = linear_relu(h, w, b.to(cdt))  # (B, out)
            hs.append(h)
        ctx.save_for_backward(*hs, *w_hidden, ws[-1])
        return torch.addmm(bs[-1], h.to(ws[-1].dtype), ws[-1])  # (B, out) the head

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor):
        saved = ctx.saved_tensors
        n = (len(saved) + 1) // 2  # layers
        hs, w_hidden, w_head = saved[:n], saved[n : 2 * n - 1], saved[-1]
        mdt, cdt = w_head.dtype, hs[0].dtype
        g_w: list[torch.Tensor] = [None] * n  # type: ignore[list-item]
        g_b: list[torch.Tensor] = [None] * n  # type: ignore[list-item]
        g_w[-1] = hs[-1].to(mdt).t() @ g  # (H, out)
        g_b[-1] = g.sum(0)
        gh = _threshold_backward((g @ w_head.t()).to(cdt), hs[-1], 0.0)  # (B, H)
        for layer in reversed(range(n - 1)):
            g_w[layer] = (hs[layer].t() @ gh).to(mdt)
            g_b[layer] = gh.sum(0).to(mdt)
            if layer:
                gh = _threshold_backward(gh @ w_hidden[layer].t(), hs[layer], 0.0)
        return (None, None, *g_w, *g_b)


# --------------------------------------------------------------------------- agent


class SAC:
    """Soft Actor-Critic agent: see the module docstring for the exact losses."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: SACConfig,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        compute_dtype: torch.dtype = torch.float32,
    ):
        cfg.validate()
        if compute_dtype not in (torch.float32, torch.bfloat16):
            raise ValueError(
                f"SAC: compute_dtype={compute_dtype} is not supported; use torch.float32 or torch.bfloat16"
            )
        self.compute_dtype = compute_dtype
        if obs_dim <= 0 or act_dim <= 0:
            raise ValueError(f"SAC: obs_dim={obs_dim} and act_dim={act_dim} must both be positive")
        self.cfg = cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.device = torch.device(device)
        self.gen = torch.Generator(device=self.device)
        if seed is None:
            self.gen.seed()
        else:
            self.gen.manual_seed(int(seed))
        hidden = tuple(int(h) for h in cfg.hidden_sizes)
        self.policy = GaussianPolicy(obs_dim, act_dim, hidden, self.gen, self.device)
        self.q = TwinQ(obs_dim, act_dim, hidden, self.gen, self.device)
        self.q_target = TwinQ(obs_dim, act_dim, hidden, self.gen, self.device)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(cfg.init_log_alpha), device=self.device))
        self.target_entropy = float(-act_dim if cfg.target_entropy is None else cfg.target_entropy)
        self._q_params = self.q.params()
        self._q_target_params = self.q_target.params()
        params = [*self.policy.parameters(), *self._q_params, self.log_alpha]
        # one Adam over everything == three Adams with the same lr (Adam is per element)
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr, fused=True)

    # ----------------------------------------------------------------- acting

    def _noise(self, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.randn(shape, generator=self.gen, device=self.device)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """``obs (B, obs_dim) -> actions (B, act_dim)`` in ``[-1, 1]``."""
        obs = obs.to(self.device, torch.float32)
        mean, log_std = self.policy(obs, self.compute_dtype)
        if deterministic:
            return torch.tanh(mean)
        return torch.tanh(mean + log_std.exp() * self._noise(tuple(mean.shape)))

    # ----------------------------------------------------------------- learning

    def _losses(self, batch: SACBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(q_loss, policy_loss, alpha_loss, stats (6,))`` of one step, all at the current parameters."""
        dev = self.device
        obs = batch.obs.to(dev, torch.float32, non_blocking=True)  # (B, O)
        act = batch.actions.to(dev, torch.float32, non_blocking=True)  # (B, A)
        rew = batch.rewards.to(dev, torch.float32, non_blocking=True).reshape(-1)  # (B,)
        next_obs = batch.next_obs.to(dev, torch.float32, non_blocking=True)  # (B, O)
        dones = None if batch.dones is None else batch.dones.to(dev, torch.float32, non_blocking=True).reshape(-1)
        bsz = obs.shape[0]
        alpha = self.log_alpha.detach().exp()  # pre-step temperature
        cdt = self.compute_dtype

        with torch.no_grad():
            mean_n, log_std_n = self.policy(next_obs, cdt)
            a_next, logp_next = squashed_gaussian(mean_n, log_std_n, self._noise((bsz, self.act_dim)))
            q_next = self.q_target(next_obs, a_next, cdt)  # (E, B)
            y = td_target(rew, dones, self.cfg.gamma, q_next[0], q_next[1], logp_next, alpha)  # (B,)

        mean, log_std = self.policy(obs, cdt)
        a_pi, logp = squashed_gaussian(mean, log_std, self._noise((bsz, self.act_dim)))  # (B, A), (B,)
        q_all = (
            _TwinQTrainFn.apply(obs, act, a_pi, *self._q_params)
            if cdt == torch.float32
            else _TwinQTrainFnLowP.apply(cdt, obs, act, a_pi, *self._q_params)
        )  # (E, 2, B)
        q_data, q_pi = q_all[:, 0], q_all[:, 1]  # (E, B) each
        q_loss = 0.5 * (q_data - y).square().mean(1).sum()
        policy_loss = (alpha * logp - q_pi.min(0).values).mean()
        logp_d = logp.detach()
        alpha_loss = -(self.log_alpha * (logp_d + self.target_entropy)).mean()
        stats = torch.stack(
            [q_loss.detach(), policy_loss.detach(), alpha, alpha_loss.detach(), -logp_d.mean(), q_data.detach().mean()]
        )
        return q_loss, policy_loss, alpha_loss, stats

    def _step(self, batch: SACBatch) -> torch.Tensor:
        q_loss, policy_loss, alpha_loss, stats = self._losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        # one backward: Q params get grads from q_loss only, policy from policy_loss only
        (q_loss + policy_loss + alpha_loss).backward()
        self.optimizer.step()
        polyak_(self._q_target_params, self._q_params, self.cfg.tau)
        return stats

    @staticmethod
    def _to_stats(v: torch.Tensor) -> SACStats:
        q_loss, policy_loss, alpha, alpha_loss, entropy, q_mean = v.tolist()
        return SACStats(q_loss, policy_loss, alpha, alpha_loss, entropy, q_mean)

    def update(self, batch: SACBatch) -> SACStats:
        """One gradient step of Q, policy and alpha, then the soft target update."""
        return self._to_stats(self._step(batch))

    def update_many(self, batches: Iterable[SACBatch]) -> SACStats:
        """One :meth:`update` per batch; stats averaged, synchronised once at the end."""
        total: torch.Tensor | None = None
        n = 0
        for batch in batches:
            s = self._step(batch)
            total = s if total is None else total.add_(s)
            n += 1
        if total is None:
            raise ValueError("SAC.update_many: got no batches; pass at least one SACBatch")
        return self._to_stats(total / n)

    # ----------------------------------------------------------------- checkpointing

    def state_dict(self) -> dict:
        """Everything needed to resume exactly: nets, targets, optimizer, log_alpha, RNG."""
        return {
            "policy": self.policy.state_dict(),
            "q": self.q.state_dict(),
            "q_target": self.q_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.gen.get_state(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            # plain values only (enums as their strings): a checkpoint loads with weights_only=True
            "cfg": {k: v.value if isinstance(v, enum.Enum) else v for k, v in dataclasses.asdict(self.cfg).items()},
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore a :meth:`state_dict` (in place, so optimizer references stay valid)."""
        if d.get("obs_dim", self.obs_dim) != self.obs_dim or d.get("act_dim", self.act_dim) != self.act_dim:
            raise ValueError(
                f"SAC.load_state_dict: checkpoint dims (obs {d.get('obs_dim')}, act {d.get('act_dim')}) do not match"
                f" this agent (obs {self.obs_dim}, act {self.act_dim}); build the agent with the checkpoint's dims"
            )
        self.policy.load_state_dict(d["policy"])
        self.q.load_state_dict(d["q"])
        self.q_target.load_state_dict(d["q_target"])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.gen.set_state(d["generator"].cpu())
