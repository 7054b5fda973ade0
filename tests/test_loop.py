"""The training loop on an env and a sampler this project did not write: pixels only, a protocol-only
sampler inside GRIMGEP through a full cycle (fit, ALP, bandit, masked draws), episodes that end early."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from fake_envs import DotWorld, StepCounter, VectorObs, dotworld
from gymnasium.utils.env_checker import check_env

from grimgep.envs import make_vector_env
from grimgep.envs.adapters import DiscreteActions, ResizeImage, adapt, check_pixel_env
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.samplers import EpochReport, categorical_sample
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train
from grimgep.training.loop import SamplerContext, Trainer


class UniformGoals:
    """A goal sampler written against the protocol alone (no grimgep base class): uniform over the
    goal candidates, and it counts what the loop told it."""

    def __init__(self, space):
        self.space, self.n, self.calls = space, 0, {"begin": [], "end": [], "refresh": 0, "goals": 0}

    def begin_epoch(self, epoch):
        self.calls["begin"].append(epoch)

    def add_states(self, flat_idx, images):
        self.n = max(self.n, int(flat_idx.max()) + 1)

    def refresh(self, ctx):
        self.calls["refresh"] += 1

    def goal_probs(self):
        w = self.space.candidates[: self.n].astype(float)
        return w / w.sum()

    def sample(self, n, rng):
        return categorical_sample(self.goal_probs(), n, rng)

    def sample_goals(self, n, rng):
        self.calls["goals"] += 1
        return self.sample(n, rng)

    def end_epoch(self, outcome):
        self.calls["end"].append(outcome.epoch)
        return EpochReport({"uniform_seen": float(len(self.calls["end"]))})

    def cluster_labels(self, flat_idx):
        return None

    def state_dict(self):
        return {"n": self.n}

    def load_state_dict(self, d):
        self.n = int(d["n"])


def loop_config(**kw) -> config_mod.TrainConfig:
    cfg = config_mod.tiny()
    cfg = dataclasses.replace(cfg, env_id="dotworld", epochs=5, warmup_steps=120, goals_per_epoch=4, **kw)
    cfg.grim.clustering.n_clusters = 2
    return cfg


def grim_around_uniform(made: list):
    def factory(ctx: SamplerContext):
        inner = UniformGoals(ctx.space)
        made.append(inner)
        return Grimgep(inner, ctx.cfg.grim, ctx.space, ctx.image_shape, device=ctx.device, seed=ctx.seed)

    return factory


def test_the_adapters_make_a_foreign_env_pass_check_env():
    env, notes = adapt(dotworld(), 48)
    assert isinstance(env, DiscreteActions) and isinstance(env.env, ResizeImage)
    assert [n.split(":")[0] for n in notes] == ["ResizeImage", "DiscreteActions"]
    assert env.observation_space.shape == (48, 48, 3) and env.action_space.shape == (4,)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (48, 48, 3) and obs.dtype == np.uint8
    # argmax picks the discrete action; ties go to the first
    assert env.action(np.array([0.1, 0.9, -1, 0.2])) == 1 and env.action(np.zeros(4)) == 0


def test_envs_that_cannot_work_are_refused_saying_why():
    with pytest.raises(ValueError, match=r"observes \(4,\) float32.*not uint8 images.*AddRenderObservation"):
        check_pixel_env(VectorObs(), "VectorObs")
    env = DotWorld()
    env.observation_space = gym.spaces.Dict({"image": env.observation_space})
    with pytest.raises(ValueError, match="Dict observations.*ObservationWrapper"):
        check_pixel_env(env, "DictObs")
    env = DotWorld()
    env.action_space = gym.spaces.Box(-np.inf, np.inf, (2,))
    with pytest.raises(ValueError, match="bounded Box"):
        check_pixel_env(env, "Unbounded")


def test_a_run_without_an_episode_limit_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no episode limit.*--max-episode-steps"):
        train(loop_config(), tmp_path / "run", env=DotWorld, progress=False)
    assert not (tmp_path / "run").exists()


def test_loop_on_a_foreign_env_with_a_protocol_only_sampler_inside_grimgep(tmp_path):
    """A few epochs end to end: GRIMGEP fits, gets ALPs, draws clusters by its bandit and masks the
    inner distribution; the inner sampler hears every call; no ground truth, no evaluation; some
    episodes end early and are stored as they are; the envs are closed at the end."""
    made: list = []
    cfg = loop_config(start_exploration=1)
    res = train(cfg, tmp_path / "run", env=dotworld, sampler=grim_around_uniform(made), progress=False)
    assert res.epochs_done == 5
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4, 5]
    assert not any(k.startswith(GT_PREFIXES) for k in rows[0])  # no ground truth
    assert [int(r["grim_active"]) for r in rows] == [0, 1, 1, 1, 1]  # fitted after epoch 1, explores from 2
    assert [float(r["uniform_seen"]) for r in rows] == [1, 2, 3, 4, 5]  # the inner sampler's reports, merged
    (trainer_inner,) = made
    assert trainer_inner.calls["begin"] == [1, 2, 3, 4, 5] and trainer_inner.calls["end"] == [1, 2, 3, 4, 5]
    assert trainer_inner.calls["goals"] == 1  # epoch 1's goals are the inner sampler's; later GRIMGEP's
    # once after the warm-up, then after each epoch whose VAE trained (tiny's schedule: all five)
    refreshes = 1 + sum(cfg.vae_schedule.batches(e) > 0 for e in range(1, cfg.epochs + 1))
    assert refreshes == 6 and trainer_inner.calls["refresh"] == refreshes
    lines = runs.read_jsonl(tmp_path / "run" / runs.CLUSTERS)
    assert [r["epoch"] for r in lines] == [1, 2, 3, 4, 5]
    assert all(len(r["alp"]) == r["n_clusters"] == 2 and "composition" not in r for r in lines)
    assert sum(len(r["exploration_clusters"]) for r in lines) == 4 * 4  # epochs 2..5 drew their goals by cluster
    snap = runs.load_checkpoint(tmp_path / "run")
    lengths = np.asarray(snap["buffer"]["lengths"])
    assert lengths.max() == 12 and lengths.min() < 12  # DotWorld terminates some episodes early
    assert len(lengths) == 3 * 4 + 5 * 4  # warm-up (120 steps: 3 batches of 4) and 5 epochs, all still stored
    assert int(rows[-1]["env_steps"]) == lengths.sum()  # padding past an end is not experience
    assert "truth" not in snap


def test_trainer_checks_the_sampler_it_is_handed(tmp_path):
    class Partial:
        def sample(self, n, rng):
            return np.zeros(n, int)

    with pytest.raises(TypeError, match=r"lacks begin_epoch\(\).*goal_probs\(\)"):
        Trainer(loop_config(max_episode_steps=12), tmp_path, env=DotWorld, sampler=lambda ctx: Partial())


def test_trainer_closes_its_envs_on_every_exit(tmp_path):
    closed = []

    class Closing(DotWorld):
        def close(self):
            closed.append(1)

    def boom(ctx):
        raise RuntimeError("sampler broke")

    cfg = loop_config(max_episode_steps=12)
    with pytest.raises(RuntimeError, match="sampler broke"):
        train(cfg, tmp_path / "a", env=Closing, sampler=boom, progress=False)
    assert len(closed) == 1  # the sampler is built before the training envs start: only the tool env was open
    closed.clear()
    with Trainer(cfg, tmp_path / "b", env=Closing, sampler=lambda ctx: UniformGoals(ctx.space)) as tr:
        n_open = cfg.goals_per_epoch + 1  # training envs and the tool env (no evaluation: no eval envs)
    assert tr.parts.envs is None and len(closed) == n_open


@pytest.mark.integration
def test_ground_truth_logging_never_changes_the_training_stream(tmp_path):
    """The same GRIMGEP run with the env's ground truth logged and not: every training column and
    the final SAC weights are equal; only the ground-truth columns differ."""
    base = config_mod.tiny()
    base = dataclasses.replace(base, epochs=3, sampler=dataclasses.replace(base.sampler, name="grim-countbased"))
    train(base, tmp_path / "on", progress=False)
    train(dataclasses.replace(base, ground_truth=False), tmp_path / "off", progress=False)
    on, off = (runs.read_metrics(tmp_path / d / runs.METRICS) for d in ("on", "off"))
    gt_cols = [k for k in on[0] if k.startswith(GT_PREFIXES) or k in GT_QUALITY]
    assert gt_cols and not any(k in off[0] for k in gt_cols if k not in GT_QUALITY)
    train_cols = [k for k in off[0] if k != "wall_time" and not k.startswith("time_") and k not in GT_QUALITY]
    assert len(train_cols) > 10
    for a, b in zip(on, off, strict=True):
        assert {k: a[k] for k in train_cols} == {k: b[k] for k in train_cols}
    sac = [runs.load_checkpoint(tmp_path / d)["sac"] for d in ("on", "off")]
    assert_same_tensors(sac[0], sac[1])


def assert_same_tensors(a, b, where="sac"):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same_tensors(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, (list, tuple)):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_tensors(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


GT_PREFIXES = ("test_", "goal_frac_", "goal_share_", "goal_room_")  # ground-truth columns
GT_QUALITY = ("grim_tv_isolation", "grim_room_purity", "grim_tv_clusters")


class RecordingGoals(UniformGoals):
    """:class:`UniformGoals` that records every protocol call, in order, with its epoch argument."""

    def __init__(self, space):
        super().__init__(space)
        self.log: list[tuple] = []

    def begin_epoch(self, epoch):
        self.log.append(("begin_epoch", epoch))

    def add_states(self, flat_idx, images):
        self.log.append(("add_states",))
        super().add_states(flat_idx, images)

    def refresh(self, ctx):
        self.log.append(("refresh", ctx.epoch))

    def sample_goals(self, n, rng):
        self.log.append(("sample_goals",))
        return self.sample(n, rng)

    def end_epoch(self, outcome):
        self.log.append(("end_epoch", outcome.epoch))
        return EpochReport({})


@pytest.mark.parametrize("inside_grimgep", [False, True])
def test_the_sampler_hears_begin_epoch_once_per_epoch_first_and_in_order(tmp_path, inside_grimgep):
    """The documented call order (docs/extending/sampler.md): ``begin_epoch(k)`` first in epoch k,
    once (the warm-up is the start of epoch 1), ``end_epoch(k)`` last; over 3 epochs."""
    made: list = []

    def factory(ctx: SamplerContext):
        inner = RecordingGoals(ctx.space)
        made.append(inner)
        if not inside_grimgep:
            return inner
        return Grimgep(inner, ctx.cfg.grim, ctx.space, ctx.image_shape, device=ctx.device, seed=ctx.seed)

    cfg = dataclasses.replace(loop_config(start_exploration=1), epochs=3)
    train(cfg, tmp_path / "run", env=dotworld, sampler=factory, progress=False)
    (log,) = [m.log for m in made]
    epochs = [c for c in log if c[0] in ("begin_epoch", "end_epoch")]
    assert epochs == [(f, k) for k in (1, 2, 3) for f in ("begin_epoch", "end_epoch")]
    assert log[0] == ("begin_epoch", 1)  # before the warm-up's states
    # between begin_epoch(k) and end_epoch(k): the states and refreshes of epoch k only
    for k in (1, 2, 3):
        inside = log[log.index(("begin_epoch", k)) + 1 : log.index(("end_epoch", k))]
        assert ("add_states",) in inside and all(c[0] in ("add_states", "refresh", "sample_goals") for c in inside)
        assert all(c[1] == k for c in inside if c[0] == "refresh")
    # the inner sampler draws epoch 1's goals itself; GRIMGEP draws later ones through its own masked sampling
    assert log.count(("sample_goals",)) == (1 if inside_grimgep else 3)


@pytest.mark.integration
@pytest.mark.parametrize("own_process", [False, True])
def test_the_first_step_after_a_reset_steps_the_episode(own_process):
    """Each collection resets the vector env and steps it: the first step after a reset must step the
    new episode, also when the last episode ended at the step before (gymnasium's next-step autoreset
    then has a reset pending; a subprocess without shared memory kept it through reset() and reset
    again, dropping the action)."""
    envs = make_vector_env(StepCounter, 2, own_process=own_process)
    try:
        for seeds in ([0, 1], [2, 3], [4, 5]):
            obs, _ = envs.reset(seed=seeds)
            steps = [envs.step(np.zeros(2, np.int64))[0][:, 0, 0, 0].tolist() for _ in range(3)]
            assert obs[:, 0, 0, 0].tolist() == [0, 0] and steps == [[1, 1], [2, 2], [3, 3]], seeds
    finally:
        envs.close()
