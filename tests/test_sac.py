"""Fast deterministic checks of grimgep.imgep.sac (tiny nets, CPU)."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch
from torch import nn

from grimgep.imgep.sac import (
    SAC,
    GaussianPolicy,
    SACBatch,
    SACConfig,
    TwinQ,
    _MLPTrainFnLowP,
    _TwinQTrainFn,
    _TwinQTrainFnLowP,
    polyak_,
    squashed_gaussian,
    td_target,
)

OBS, ACT, B = 6, 2, 64
TINY = SACConfig(hidden_sizes=(32, 32), batch_size=B)


def make_batch(seed: int, dones: bool = True) -> SACBatch:
    g = torch.Generator().manual_seed(seed)
    return SACBatch(
        obs=torch.randn(B, OBS, generator=g),
        actions=torch.rand(B, ACT, generator=g) * 2 - 1,
        rewards=torch.randn(B, generator=g),
        next_obs=torch.randn(B, OBS, generator=g),
        dones=(torch.rand(B, generator=g) < 0.2).float() if dones else None,
    )


def all_tensors(agent: SAC) -> list[torch.Tensor]:
    return [
        *agent.policy.parameters(),
        *agent.q.parameters(),
        *agent.q_target.parameters(),
        agent.log_alpha,
    ]


def assert_same_agents(a: SAC, b: SAC) -> None:
    for x, y in zip(all_tensors(a), all_tensors(b), strict=True):
        assert torch.equal(x, y)


def test_act_shapes_range_and_determinism() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0)
    obs = torch.randn(10, OBS, generator=torch.Generator().manual_seed(1)) * 10
    a = agent.act(obs)
    assert a.shape == (10, ACT) and a.dtype == torch.float32
    assert a.abs().max() <= 1.0
    d1, d2 = agent.act(obs, deterministic=True), agent.act(obs, deterministic=True)
    assert torch.equal(d1, d2) and d1.abs().max() <= 1.0
    assert not torch.equal(agent.act(obs), agent.act(obs))  # stochastic acts differ


def test_same_seed_same_results() -> None:
    a, b = SAC(OBS, ACT, TINY, seed=3), SAC(OBS, ACT, TINY, seed=3)
    assert_same_agents(a, b)
    obs = torch.randn(5, OBS, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a.act(obs), b.act(obs))
    for i in range(5):
        sa, sb = a.update(make_batch(i)), b.update(make_batch(i))
        assert sa == sb
    assert_same_agents(a, b)
    c = SAC(OBS, ACT, TINY, seed=4)
    assert not torch.equal(next(c.policy.parameters()), next(a.policy.parameters()))


def test_state_dict_roundtrip() -> None:
    a = SAC(OBS, ACT, TINY, seed=0)
    for i in range(3):
        a.update(make_batch(i))
    b = SAC(OBS, ACT, TINY, seed=123)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    assert_same_agents(a, b)
    for i in range(3, 6):
        sa, sb = a.update(make_batch(i)), b.update(make_batch(i))
        assert sa == sb
    assert_same_agents(a, b)
    obs = torch.randn(4, OBS)
    assert torch.equal(a.act(obs), b.act(obs))  # generator state travelled too


def test_update_many_averages() -> None:
    a, b = SAC(OBS, ACT, TINY, seed=0), SAC(OBS, ACT, TINY, seed=0)
    stats = [a.update(make_batch(i)) for i in range(4)]
    mean = b.update_many(make_batch(i) for i in range(4))
    for f in dataclasses.fields(mean):
        ref = sum(getattr(s, f.name) for s in stats) / 4
        assert math.isclose(getattr(mean, f.name), ref, rel_tol=1e-5, abs_tol=1e-6)
    assert_same_agents(a, b)
    with pytest.raises(ValueError, match="at least one"):
        a.update_many([])


def test_squashed_gaussian_log_prob_matches_torch_distributions() -> None:
    mean = torch.tensor([[0.3, -1.2, 0.0], [2.0, 0.5, -0.7]])
    log_std = torch.tensor([[-0.5, 0.1, -2.0], [0.3, -1.0, 0.0]])
    noise = torch.tensor([[0.2, -0.4, 1.1], [-1.5, 0.0, 0.6]])
    a, logp = squashed_gaussian(mean, log_std, noise)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.transforms.TanhTransform()]
    )
    u = mean + log_std.exp() * noise
    assert torch.allclose(a, torch.tanh(u))
    assert torch.allclose(logp, dist.log_prob(torch.tanh(u)).sum(-1), atol=1e-4)
    # naive formula, well away from saturation
    naive = (torch.distributions.Normal(mean, log_std.exp()).log_prob(u) - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    assert torch.allclose(logp, naive, atol=1e-4)


def test_td_target_by_hand() -> None:
    r = torch.tensor([1.0, -0.5, 2.0])
    d = torch.tensor([0.0, 1.0, 0.0])
    q1 = torch.tensor([3.0, 4.0, -1.0])
    q2 = torch.tensor([2.5, 5.0, -2.0])
    logp = torch.tensor([-1.0, 0.5, 2.0])
    y = td_target(r, d, 0.9, q1, q2, logp, 0.2)
    # 1 + 0.9 * (2.5 + 0.2);  -0.5 (terminal);  2 + 0.9 * (-2 - 0.4)
    assert torch.allclose(y, torch.tensor([3.43, -0.5, -0.16]))
    y_none = td_target(r, None, 0.9, q1, q2, logp, 0.2)
    assert torch.allclose(y_none[1], torch.tensor(-0.5 + 0.9 * (4.0 - 0.1)))


def naive_q(q: TwinQ, k: int, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """Critic k of a TwinQ rebuilt from nn.Linear layers."""
    layers: list[nn.Module] = []
    w0 = torch.cat([q.w0_obs[k], q.w0_act[k]], 0)  # (in, H0)
    lin = nn.Linear(*w0.shape)
    lin.weight.data, lin.bias.data = w0.t().clone(), q.b0[k, 0].clone()
    layers += [lin, nn.ReLU()]
    for i, (w, b) in enumerate(zip(q.weights, q.biases, strict=True)):
        lin = nn.Linear(w.shape[1], w.shape[2])
        lin.weight.data, lin.bias.data = w[k].t().clone(), b[k, 0].clone()
        layers.append(lin)
        if i < len(q.weights) - 1:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)(torch.cat([obs, act], -1)).squeeze(-1)


def autograd_q(q: TwinQ, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """``Q (E, B)`` of a TwinQ in plain autograd on its own parameters (the gradients' reference)."""
    x = torch.cat([obs, act], 1)  # (B, obs_dim + A)
    h = torch.relu(torch.baddbmm(q.b0, x.expand(2, *x.shape), torch.cat([q.w0_obs, q.w0_act], 1)))  # (E, B, H0)
    n = len(q.weights)
    for i, (w, b) in enumerate(zip(q.weights, q.biases, strict=True)):
        h = torch.baddbmm(b, h, w)  # (E, B, out)
        if i < n - 1:
            h = torch.relu(h)
    return h.squeeze(-1)


def test_the_target_critics_forward_refuses_autograd() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0)
    batch = make_batch(0)
    with pytest.raises(RuntimeError, match="torch.no_grad"):
        agent.q_target(batch.obs, batch.actions)
    with torch.no_grad():
        for k in range(2):  # and the reference agrees with the naive MLPs
            ref = naive_q(agent.q, k, batch.obs, batch.actions)
            assert torch.allclose(autograd_q(agent.q, batch.obs, batch.actions)[k], ref, atol=1e-5)


def test_fused_twin_q_matches_naive_mlps() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0)
    batch = make_batch(0)
    pi = torch.rand(B, ACT) * 2 - 1
    with torch.no_grad():
        fused = agent.q(batch.obs, batch.actions)  # (2, B)
        train = _TwinQTrainFn.apply(batch.obs, batch.actions, pi, *agent.q.params())  # (2, 2, B)
        for k in range(2):
            ref = naive_q(agent.q, k, batch.obs, batch.actions)
            assert torch.allclose(fused[k], ref, atol=1e-5)
            assert torch.allclose(train[k, 0], ref, atol=1e-5)
            assert torch.allclose(train[k, 1], naive_q(agent.q, k, batch.obs, pi), atol=1e-5)


def test_no_grad_fast_paths_match_autograd_forwards() -> None:
    """Without autograd the nets use matmul + fused bias/ReLU; values must not change."""
    agent = SAC(OBS, ACT, TINY, seed=0)
    batch = make_batch(1)
    mean_g, log_std_g = agent.policy(batch.obs)
    q_g = autograd_q(agent.q, batch.obs, batch.actions)
    with torch.no_grad():
        mean_n, log_std_n = agent.policy(batch.obs)
        q_n = agent.q(batch.obs, batch.actions)
    assert torch.allclose(mean_g, mean_n, atol=1e-6) and torch.allclose(log_std_g, log_std_n, atol=1e-6)
    assert torch.allclose(q_g, q_n, atol=1e-5)


def test_twin_q_train_fn_gradients_match_autograd() -> None:
    g = torch.Generator().manual_seed(0)
    q = TwinQ(OBS, ACT, (7, 5), g, torch.device("cpu")).double()
    obs, a = torch.randn(9, OBS, dtype=torch.double), torch.randn(9, ACT, dtype=torch.double)
    pi = torch.randn(9, ACT, dtype=torch.double, requires_grad=True)
    w = torch.randn(2, 2, 9, dtype=torch.double)
    (_TwinQTrainFn.apply(obs, a, pi, *q.params()) * w).sum().backward()
    got = [p.grad.clone() for p in q.params()]
    got_pi = pi.grad.clone()
    ref = torch.autograd.grad((autograd_q(q, obs, a) * w[:, 0]).sum(), q.params())  # critic rows only
    (ref_pi,) = torch.autograd.grad((autograd_q(q, obs, pi) * w[:, 1]).sum(), pi)
    for x, y in zip(got, ref, strict=True):
        assert torch.allclose(x, y, atol=1e-10)
    assert torch.allclose(got_pi, ref_pi, atol=1e-10)


def test_polyak_exact() -> None:
    tau = 0.25
    online = [torch.randn(3, 4), torch.randn(5)]
    target = [torch.randn(3, 4), torch.randn(5)]
    old = [t.clone() for t in target]
    polyak_(target, online, tau)
    for t, o, t0 in zip(target, online, old, strict=True):
        assert torch.allclose(t, tau * o + (1 - tau) * t0, atol=1e-7)
    # inside the agent: one update moves the target by tau toward the post-step online net
    cfg = dataclasses.replace(TINY, tau=0.1)
    agent = SAC(OBS, ACT, cfg, seed=0)
    old = [p.clone() for p in agent.q_target.parameters()]
    agent.update(make_batch(0))
    for t, o, t0 in zip(agent.q_target.parameters(), agent.q.parameters(), old, strict=True):
        assert torch.allclose(t, 0.1 * o + 0.9 * t0, atol=1e-6)


def test_policy_loss_sends_no_gradient_to_q() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0)
    batch = make_batch(0)
    # the full loss minus the critic loss == policy loss + alpha loss
    agent.optimizer.zero_grad(set_to_none=True)
    _, policy_loss, alpha_loss, _ = agent._losses(batch)
    (policy_loss + alpha_loss).backward()
    for p in agent.q.parameters():
        assert p.grad is None or torch.count_nonzero(p.grad) == 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.policy.parameters())
    # and a full update changes the policy
    before = [p.clone() for p in agent.policy.parameters()]
    agent.update(batch)
    assert any(not torch.equal(x, y) for x, y in zip(before, agent.policy.parameters(), strict=True))


def test_policy_loss_gradient_matches_autograd_reference() -> None:
    """Policy-parameter gradient of the fused loss == autograd through the plain twin Q."""
    agent = SAC(OBS, ACT, TINY, seed=0)
    batch = make_batch(0)
    state = copy.deepcopy(agent.gen.get_state())
    agent.optimizer.zero_grad(set_to_none=True)
    q_loss, policy_loss, alpha_loss, _ = agent._losses(batch)
    (q_loss + policy_loss + alpha_loss).backward()
    got = [p.grad.clone() for p in agent.policy.parameters()]
    got_q = [p.grad.clone() for p in agent.q.parameters()]
    # reference: same noise, plain autograd, separate losses
    agent.gen.set_state(state)
    agent.optimizer.zero_grad(set_to_none=True)
    alpha = agent.log_alpha.detach().exp()
    with torch.no_grad():
        mn, lsn = agent.policy(batch.next_obs)
        an, lpn = squashed_gaussian(mn, lsn, agent._noise((B, ACT)))
        qn = agent.q_target(batch.next_obs, an)
        y = td_target(batch.rewards, batch.dones, agent.cfg.gamma, qn[0], qn[1], lpn, alpha)
    m, ls = agent.policy(batch.obs)
    a_pi, logp = squashed_gaussian(m, ls, agent._noise((B, ACT)))
    q_params = list(agent.q.parameters())
    q_pi = autograd_q(agent.q, batch.obs, a_pi)
    pol = (alpha * logp - q_pi.min(0).values).mean()
    ref = torch.autograd.grad(pol, list(agent.policy.parameters()))
    q_loss = 0.5 * (autograd_q(agent.q, batch.obs, batch.actions) - y).square().mean(1).sum()
    ref_q = torch.autograd.grad(q_loss, q_params)
    for x, r in zip(got, ref, strict=True):
        assert torch.allclose(x, r, atol=1e-6)
    for x, r in zip(got_q, ref_q, strict=True):
        assert torch.allclose(x, r, atol=1e-6)


@pytest.fixture
def one_thread():
    """Tiny nets run fastest (and robustly on a busy machine) on one intra-op thread."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_learns_one_step_bandit(one_thread: None, dtype: torch.dtype) -> None:
    """rewards = -||a - c||^2, every transition terminal: the greedy action must reach c (in both precisions)."""
    c = torch.tensor([0.5, -0.3])
    cfg = SACConfig(hidden_sizes=(32, 32), lr=3e-3, gamma=0.5, tau=0.05, batch_size=128, init_log_alpha=-3.0)
    agent = SAC(OBS, ACT, cfg, seed=0, compute_dtype=dtype)
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(1, OBS, generator=g).expand(1024, OBS)  # one state: a bandit
    act = torch.rand(1024, ACT, generator=g) * 2 - 1
    rew = -(act - c).square().sum(-1)
    ones = torch.ones(1024)
    for _ in range(1200):
        idx = torch.randint(1024, (128,), generator=g)
        agent.update(SACBatch(obs[idx], act[idx], rew[idx], obs[idx], ones[idx]))
    a = agent.act(obs[:64], deterministic=True)
    assert (a - c).abs().max() < 0.1, a.mean(0)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("hidden_sizes", (), "at least one"),
        ("hidden_sizes", (32, 0), "positive"),
        ("lr", 0.0, "lr"),
        ("gamma", 0.0, "gamma"),
        ("gamma", 1.5, "gamma"),
        ("tau", 0.0, "tau"),
        ("tau", 1.01, "tau"),
        ("batch_size", 0, "batch_size"),
    ],
)
def test_config_validation(field: str, value: object, match: str) -> None:
    cfg = dataclasses.replace(TINY, **{field: value})
    with pytest.raises(ValueError, match=match):
        cfg.validate()
    with pytest.raises(ValueError, match=match):
        SAC(OBS, ACT, cfg)


def test_batch_dtype_and_shape_tolerance() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0)
    b = make_batch(0, dones=False)
    b2 = SACBatch(b.obs.double(), b.actions.double(), b.rewards.unsqueeze(-1), b.next_obs.double(), None)
    s = agent.update(b2)
    assert all(math.isfinite(getattr(s, f.name)) for f in dataclasses.fields(s))


def test_tune_malloc_applies_on_glibc() -> None:
    import platform

    from grimgep.perf import tune_malloc

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt is glibc's")
    assert tune_malloc() is True


# --------------------------------------------------------------------------- mixed precision


def test_low_precision_twin_q_layout_is_exact_in_double() -> None:
    """The bf16 path's layout and hand-written backward, run in float64, equal autograd exactly."""
    g = torch.Generator().manual_seed(0)
    q = TwinQ(OBS, ACT, (7, 5), g, torch.device("cpu")).double()
    obs, a = torch.randn(9, OBS, dtype=torch.double), torch.randn(9, ACT, dtype=torch.double)
    w = torch.randn(2, 2, 9, dtype=torch.double)
    for needs_pi in (True, False):
        pi = torch.randn(9, ACT, dtype=torch.double, requires_grad=needs_pi)
        for p in q.params():
            p.grad = None
        out = _TwinQTrainFnLowP.apply(torch.double, obs, a, pi, *q.params())
        assert torch.allclose(out, _TwinQTrainFn.apply(obs, a, pi, *q.params()), atol=1e-12)
        (out * w).sum().backward()
        ref = torch.autograd.grad((autograd_q(q, obs, a) * w[:, 0]).sum(), q.params())  # critic rows only
        for p, r in zip(q.params(), ref, strict=True):
            assert torch.allclose(p.grad, r, atol=1e-10)
        if needs_pi:
            (ref_pi,) = torch.autograd.grad((autograd_q(q, obs, pi) * w[:, 1]).sum(), pi)
            assert torch.allclose(pi.grad, ref_pi, atol=1e-10)


def test_low_precision_policy_mlp_is_exact_in_double() -> None:
    g = torch.Generator().manual_seed(1)
    pol = GaussianPolicy(OBS, ACT, (7, 5), g, torch.device("cpu")).double()
    obs = torch.randn(9, OBS, dtype=torch.double)
    out = _MLPTrainFnLowP.apply(torch.double, obs, *pol.weights, *pol.biases)
    w = torch.randn(9, 2 * ACT, dtype=torch.double)
    got = torch.autograd.grad((out * w).sum(), list(pol.parameters()))
    h = obs
    for i, (wt, b) in enumerate(zip(pol.weights, pol.biases, strict=True)):
        h = h @ wt + b
        if i < len(pol.weights) - 1:
            h = torch.relu(h)
    assert torch.allclose(out, h, atol=1e-12)
    ref = torch.autograd.grad((h * w).sum(), list(pol.parameters()))
    for x, y in zip(got, ref, strict=True):
        assert torch.allclose(x, y, atol=1e-10)


def _grads(agent: SAC, batch: SACBatch) -> list[torch.Tensor]:
    agent.optimizer.zero_grad(set_to_none=True)
    q_loss, policy_loss, alpha_loss, _ = agent._losses(batch)
    (q_loss + policy_loss + alpha_loss).backward()
    return [p.grad.clone() for p in [*agent.policy.parameters(), *agent.q.params(), agent.log_alpha]]


def test_bf16_update_matches_fp32_within_tolerance() -> None:
    """Same weights, same noise: the bf16 losses and gradients are the fp32 ones up to bfloat16 rounding.

    Tolerances, from bf16's 8 significant bits (0.4% per rounding): losses within 1%; the whole
    gradient within 5% of its norm and each parameter's within 15% (measured at seeds 0-2: at most
    1.0% and 11.7%; the first layer's gradients, sums over the batch with much cancellation, are
    the least precise).
    """
    cfg = dataclasses.replace(TINY, hidden_sizes=(64, 48))
    for seed in range(3):
        f32 = SAC(OBS, ACT, cfg, seed=seed)
        b16 = SAC(OBS, ACT, cfg, seed=seed, compute_dtype=torch.bfloat16)
        batch = make_batch(seed)
        state = copy.deepcopy(f32.gen.get_state())
        l32 = f32._losses(batch)[3]
        b16.gen.set_state(state)
        l16 = b16._losses(batch)[3]
        assert torch.allclose(l16, l32, rtol=1e-2, atol=1e-3)
        f32.gen.set_state(state)
        b16.gen.set_state(state)
        g32, g16 = _grads(f32, batch), _grads(b16, batch)
        assert all(g.dtype == torch.float32 for g in g16)
        for a, b in zip(g32, g16, strict=True):
            assert (b - a).norm() <= 0.15 * a.norm() + 1e-6
        flat32, flat16 = torch.cat([g.flatten() for g in g32]), torch.cat([g.flatten() for g in g16])
        assert (flat16 - flat32).norm() <= 0.05 * flat32.norm()
    # acting: the same deterministic actions up to rounding (the last seed's agents)
    obs = torch.randn(10, OBS, generator=torch.Generator().manual_seed(2))
    assert torch.allclose(b16.act(obs, deterministic=True), f32.act(obs, deterministic=True), atol=2e-2)


def test_bf16_masters_and_optimizer_state_stay_fp32() -> None:
    agent = SAC(OBS, ACT, TINY, seed=0, compute_dtype=torch.bfloat16)
    agent.update_many([make_batch(i) for i in range(3)])
    for p in [*agent.policy.parameters(), *agent.q.parameters(), *agent.q_target.parameters(), agent.log_alpha]:
        assert p.dtype == torch.float32
    for st in agent.optimizer.state.values():
        assert all(v.dtype == torch.float32 for v in st.values() if torch.is_tensor(v) and v.ndim)
    with pytest.raises(ValueError, match="compute_dtype"):
        SAC(OBS, ACT, TINY, seed=0, compute_dtype=torch.float16)
