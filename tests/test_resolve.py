"""A run is resolved once (grimgep.training.resolve): during a one-epoch run, new or resumed, the
config is validated, the sampler name parsed, the device and precision chosen and the env built for
its facts exactly once, wherever in the package the call would come from."""

from __future__ import annotations

import collections
import dataclasses
import sys

import pytest
import torch

import grimgep.perf
from grimgep.envs.adapters import EnvSource
from grimgep.training import config as config_mod
from grimgep.training import resolve as resolve_mod
from grimgep.training.lifecycle import check_runnable, train
from grimgep.training.loop import Trainer
from grimgep.training.resolve import ResolvedRun, resolve


@pytest.fixture
def decisions(monkeypatch) -> collections.Counter:
    """Counts each decision, patched where it is defined and in every grimgep module bound to it."""
    counts: collections.Counter = collections.Counter()

    def counted(name, fn):
        def wrapper(*a, **kw):
            counts[name] += 1
            return fn(*a, **kw)

        return wrapper

    for name, fn in (("pick_device", resolve_mod.pick_device), ("resolve_precision", grimgep.perf.resolve_precision)):
        wrapped = counted(name, fn)
        for mod in [m for k, m in sys.modules.items() if k.startswith("grimgep") and m is not None]:
            if getattr(mod, name, None) is fn:
                monkeypatch.setattr(mod, name, wrapped)
    monkeypatch.setattr(config_mod.TrainConfig, "validate", counted("validate", config_mod.TrainConfig.validate))
    parse = config_mod.SamplerName.parse.__func__
    monkeypatch.setattr(config_mod.SamplerName, "parse", classmethod(counted("SamplerName.parse", parse)))
    build = EnvSource.build
    # the stepped envs are made with EnvSource.make (which builds): only direct builds count
    monkeypatch.setattr(EnvSource, "make", lambda self: build(self)[0])
    monkeypatch.setattr(EnvSource, "build", counted("env built for its facts", build))
    return counts


ONCE = {
    "validate": 1,
    "SamplerName.parse": 1,
    "pick_device": 1,
    "resolve_precision": 1,
    "env built for its facts": 1,
}


def one_epoch(sampler: str = "grim-countbased", **kw) -> config_mod.TrainConfig:
    cfg = dataclasses.replace(config_mod.tiny(), **{"epochs": 1, **kw})
    cfg.sampler = dataclasses.replace(cfg.sampler, name=sampler)
    return cfg


@pytest.mark.parametrize("sampler", ["countbased", "grim-countbased"])
def test_a_new_and_a_resumed_run_each_decide_everything_once(tmp_path, decisions, sampler):
    train(one_epoch(sampler), tmp_path / "r", progress=False)
    assert dict(decisions) == ONCE
    decisions.clear()
    train(one_epoch(sampler, epochs=2), tmp_path / "r", resume=True, progress=False)
    assert dict(decisions) == ONCE


def test_a_trainer_given_a_config_resolves_it_once(tmp_path, decisions):
    with Trainer(one_epoch(), tmp_path) as tr:
        tr.phases.warmup()
        tr.run_epoch()
    assert dict(decisions) == ONCE


def test_the_resolved_run_holds_the_decisions(tmp_path):
    cfg = one_epoch(precision="auto")
    run = resolve(cfg)
    try:
        assert isinstance(run, ResolvedRun)
        assert run.sampler_name == config_mod.SamplerName("countbased", grim=True)
        assert run.device.type == "cpu"
        assert run.cfg.precision in ("fp32", "bf16") and run.precision_why.startswith("auto:")
        assert run.cfg.test_sets == tuple(run.facts.test_set_names)  # every set the env offers
        assert run.facts.episode_steps > 0 and run.tool is not None
        assert cfg.precision == "auto" and cfg.test_sets is None  # the caller's config is left as given
    finally:
        run.close()
        run.close()  # idempotent


def test_checking_keeps_no_env_and_a_checked_run_cannot_train(tmp_path):
    cfg = one_epoch()
    assert check_runnable(cfg) == resolve(cfg, build_env=False).cfg.test_sets
    checked = resolve(cfg, build_env=False)
    assert checked.tool is None
    with pytest.raises(ValueError, match="resolved only to check"):
        Trainer(checked, tmp_path)


def test_resolve_refuses_what_it_decides():
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            resolve(one_epoch(device="cuda"))
    with pytest.raises(ValueError, match="plain runs in float32 only"):
        resolve(one_epoch(precision="bf16", sac=dataclasses.replace(config_mod.tiny().sac, impl="plain")))
    with pytest.raises(ValueError, match="unknown goal sampler"):
        resolve(one_epoch("grim-nope"))


def test_the_config_only_travels_down(tmp_path):
    """Following the run's config (a ``TrainConfig`` or ``ResolvedRun`` argument) from ``train()``
    through every call that takes it: no call enters a module that is still on that path (a call
    back up a layer), and the modules it enters, from which, are the ones below."""
    stack: list[str] = []
    frames: list = []
    entries: set[tuple[str, str]] = set()
    back_up: list[tuple[list[str], str, str]] = []

    def carries(frame) -> bool:
        code = frame.f_code
        names = code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
        return any(isinstance(frame.f_locals.get(n), (config_mod.TrainConfig, ResolvedRun)) for n in names)

    def profile(frame, event, arg):
        if event == "call":
            mod = frame.f_globals.get("__name__", "")
            if mod.startswith("grimgep") and carries(frame):
                if stack and stack[-1] != mod:
                    entries.add((stack[-1].rsplit(".", 1)[-1], mod.rsplit(".", 1)[-1]))
                    if mod in stack:
                        back_up.append((list(stack), mod, frame.f_code.co_name))
                stack.append(mod)
                frames.append(frame)
        elif event == "return" and frames and frames[-1] is frame:
            frames.pop()
            stack.pop()

    sys.setprofile(profile)
    try:
        train(one_epoch(), tmp_path / "r", progress=False)
    finally:
        sys.setprofile(None)
    assert back_up == []
    assert entries == {
        ("lifecycle", "resolve"),  # resolve(), then ResolvedRun.close()
        ("resolve", "config"),  # validate() (and the record's own dataclasses.replace)
        ("lifecycle", "config"),  # save() into the run folder
        ("lifecycle", "loop"),  # Trainer(run)
        ("loop", "parts"),  # build_parts(run)
        ("loop", "epoch"),  # EpochPhases.__init__(run, parts)
        ("parts", "policy"),  # build_agent(run), build_evaluation(run)
        ("parts", "factories"),  # SamplerContext(cfg, ...), the sampler's context
        ("lifecycle", "eta"),  # EpochEta(cfg), made in Trainer.run (whose own frames take no config)
    }
