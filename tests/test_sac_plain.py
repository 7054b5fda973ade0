"""The fused SAC (``grimgep.imgep.sac``) against the plain one (``grimgep.imgep.sac_plain``: nn.Linear,
autograd): the same weights, batches and noise give the same losses, statistics and gradients, in
float32 to rounding and in bf16 to bf16's rounding; and the plain one trains from the CLI."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from grimgep.imgep.sac import SAC, SACBatch, SACConfig
from grimgep.imgep.sac_plain import PlainSAC, copy_from_fused

OBS, ACT, B = 6, 2, 64
CFG = SACConfig(hidden_sizes=(32, 24), batch_size=B)


def batch(seed: int) -> SACBatch:
    g = torch.Generator().manual_seed(seed)
    return SACBatch(
        obs=torch.randn(B, OBS, generator=g),
        actions=torch.rand(B, ACT, generator=g) * 2 - 1,
        rewards=-torch.rand(B, generator=g),
        next_obs=torch.randn(B, OBS, generator=g),
        dones=(torch.rand(B, generator=g) < 0.2).float(),
    )


def fused_grads(agent: SAC) -> dict[str, torch.Tensor]:
    """The fused agent's gradients in the plain agent's layout (``nn.Linear``: (out, in))."""
    out = {}
    for i, (w, b) in enumerate(zip(agent.policy.weights, agent.policy.biases, strict=True)):
        out[f"actor.{i}.w"], out[f"actor.{i}.b"] = w.grad.t(), b.grad
    q = agent.q
    for k in range(2):
        out[f"q{k}.0.w"] = torch.cat([q.w0_obs.grad[k], q.w0_act.grad[k]], 0).t()
        out[f"q{k}.0.b"] = q.b0.grad[k, 0]
        for i, (w, b) in enumerate(zip(q.weights, q.biases, strict=True)):
            out[f"q{k}.{i + 1}.w"], out[f"q{k}.{i + 1}.b"] = w.grad[k].t(), b.grad[k, 0]
    out["log_alpha"] = agent.log_alpha.grad.reshape(())
    return out


def plain_grads(agent: PlainSAC) -> dict[str, torch.Tensor]:
    out = {}
    for name, net in (("actor", agent.actor.net), ("q0", agent.qf1.net), ("q1", agent.qf2.net)):
        for i, lin in enumerate(m for m in net if isinstance(m, nn.Linear)):
            out[f"{name}.{i}.w"], out[f"{name}.{i}.b"] = lin.weight.grad, lin.bias.grad
    out["log_alpha"] = agent.log_alpha.grad.reshape(())
    return out


def step_both(fused: SAC, plain: PlainSAC, b: SACBatch):
    """One step's losses and gradients of both, from the same parameters; returns (stats, grads) of each."""
    fused.optimizer.zero_grad(set_to_none=True)
    q, pi, al, stats = fused._losses(b)
    (q + pi + al).backward()
    for opt in (plain.q_optimizer, plain.actor_optimizer, plain.alpha_optimizer):
        opt.zero_grad()
    pq, ppi, pal, pstats = plain.losses(b)
    (pq + ppi + pal).backward()
    return fused._to_stats(stats), fused_grads(fused), pstats, plain_grads(plain)


# bf16: the hidden layers' gradients of these small nets differ by up to 11% (relative norm) from float32's
@pytest.mark.parametrize("dtype, rtol, grad_rtol", [(torch.float32, 1e-4, 1e-4), (torch.bfloat16, 0.05, 0.2)])
def test_fused_sac_equals_the_plain_one_on_the_same_weights_batches_and_noise(dtype, rtol, grad_rtol):
    fused = SAC(OBS, ACT, CFG, seed=3, compute_dtype=dtype)
    plain = PlainSAC(OBS, ACT, CFG, seed=3)
    obs = torch.randn(5, OBS, generator=torch.Generator().manual_seed(9))
    torch.testing.assert_close(
        fused.act(obs, deterministic=True), plain.act(obs, deterministic=True), rtol=rtol, atol=rtol
    )
    for step in range(4):
        b = batch(step)
        stats, grads, pstats, pgrads = step_both(fused, plain, b)
        for f in ("q_loss", "policy_loss", "alpha", "alpha_loss", "entropy", "q_mean"):
            assert getattr(stats, f) == pytest.approx(getattr(pstats, f), rel=rtol, abs=rtol * 1e-2), (step, f)
        assert grads.keys() == pgrads.keys()
        for k in grads:  # every gradient, critics' from the critic loss only, as a whole relative error
            err = (grads[k] - pgrads[k]).norm() / pgrads[k].norm().clamp_min(1e-12)
            assert err < grad_rtol, (step, k, float(err))
        # both take the step from these gradients; then the plain one is re-synchronised to the fused
        # one's parameters (Adam's first steps, lr * sign(g), would otherwise amplify rounding of g ~ 0)
        fused.optimizer.step()  # (no soft target update here: both keep their equal initial targets)
        copy_from_fused(plain, fused)
        with torch.no_grad():
            plain.log_alpha.copy_(fused.log_alpha)


def test_bf16_policy_loss_takes_the_critics_min_not_their_mean():
    """bf16's tolerance (5%) hides a mean taken for the min where the twin critics nearly agree; here
    the second critic reads 100 above the first (its output bias), so the min and the mean differ by
    50 and the fused bf16 policy loss must still match the plain one's, which takes the min."""
    fused = SAC(OBS, ACT, CFG, seed=3, compute_dtype=torch.bfloat16)
    with torch.no_grad():
        fused.q.biases[-1][1] += 100.0  # critic 2's output bias: (1, out) of the stacked (2, 1, out)
    plain = PlainSAC(OBS, ACT, CFG, seed=3)
    copy_from_fused(plain, fused)
    b = batch(0)
    with torch.no_grad():  # the case is built as said: the critics 100 apart on this batch
        gap = plain.qf2(b.obs, b.actions) - plain.qf1(b.obs, b.actions)
    assert gap.min() > 99 and gap.max() < 101
    stats, _, pstats, _ = step_both(fused, plain, b)
    assert abs(pstats.policy_loss) < 10  # the min's loss: nowhere near the mean's, 50 lower
    assert stats.policy_loss == pytest.approx(pstats.policy_loss, rel=0.05, abs=0.5)


def test_plain_sac_learns_the_same_as_fused_over_steps_and_resumes_exactly():
    """Over 30 full updates (their own Adam steps) the two stay close, and a plain agent's state dict
    resumes it bit for bit."""
    fused, plain = SAC(OBS, ACT, CFG, seed=0), PlainSAC(OBS, ACT, CFG, seed=0)
    batches = [batch(100 + i) for i in range(30)]
    f, p = fused.update_many(batches[:20]), plain.update_many(batches[:20])
    assert f.q_loss == pytest.approx(p.q_loss, rel=1e-2) and f.q_mean == pytest.approx(p.q_mean, rel=1e-2)
    twin = PlainSAC(OBS, ACT, CFG, seed=5)
    twin.load_state_dict(copy.deepcopy(plain.state_dict()))  # as through a checkpoint file
    a, b = plain.update_many(batches[20:]), twin.update_many(batches[20:])
    assert a == b
    with pytest.raises(ValueError, match="holds the fused SAC"):
        twin.load_state_dict(fused.state_dict())


def test_plain_sac_config_and_its_refusal_of_bf16(tmp_path):
    from grimgep.training import config as config_mod
    from grimgep.training.loop import Trainer

    with pytest.raises(ValueError, match="SACConfig.impl must be one of .*got 'nope'"):
        SACConfig(impl="nope").validate()
    cfg = config_mod.tiny()
    cfg.sac.impl, cfg.precision = "plain", "bf16"
    with pytest.raises(ValueError, match="float32 only.*--precision fp32"):
        Trainer(cfg, tmp_path / "r")


@pytest.mark.integration
def test_a_tiny_run_trains_with_the_plain_sac_and_resumes(tmp_path):
    import dataclasses

    from grimgep.training import config as config_mod
    from grimgep.training.lifecycle import train

    cfg = config_mod.tiny()
    cfg = dataclasses.replace(cfg, epochs=2, precision="fp32", sac=dataclasses.replace(cfg.sac, impl="plain"))
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs_done == 2
    again = train(dataclasses.replace(cfg, epochs=3), tmp_path / "run", resume=True, progress=False)
    assert again.epochs_done == 3
