import dataclasses

import pytest

from grimgep.cli import main as cli_main
from grimgep.perf import Precision, resolve_precision
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train
from grimgep.training.loop import Trainer


def tiny(**kw):
    cfg = config_mod.tiny()
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.mark.integration
@pytest.mark.parametrize("sampler", ["onlinerig", "skewfit", "countbased"])
def test_tiny_end_to_end_each_sampler(tmp_path, sampler):
    cfg = tiny()
    cfg.sampler = dataclasses.replace(cfg.sampler, name=sampler, alpha=-0.5)
    res = train(cfg, tmp_path / "run", progress=False)
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert int(rows[-1]["env_steps"]) == cfg.warmup_steps + 2 * cfg.goals_per_epoch * 50  # warm-up included
    for col in (
        "test_success",
        "test_object",
        "test_start",
        "goal_frac_start",
        "goal_frac_tv_on",
        "vae_loss",
        "q_loss",
        "policy_loss",
        "entropy_coef",
        "stored_outside_start",
        "stored_episodes_left_start",
        "episodes_left_start",
    ):
        assert rows[-1][col] != "", col
    assert not any(k.startswith("eval_") for k in rows[-1])  # PlaygroundRGB does not describe its outcomes
    fracs = sum(float(rows[-1][f"goal_frac_{c}"]) for c in ("start", "object", "tv_off", "tv_on"))
    assert fracs == pytest.approx(1.0)
    for r in rows:  # in 2D the labels are the one-hot categories: the shares equal the fractions
        for c in ("start", "object", "tv_off", "tv_on"):
            assert r[f"goal_share_{c}"] == r[f"goal_frac_{c}"]
        # each 2D category lies in one room: the TV room holds both TV categories
        frac = {c: float(r[f"goal_frac_{c}"]) for c in ("start", "object", "tv_off", "tv_on")}
        assert float(r["goal_room_start"]) == pytest.approx(frac["start"])
        assert float(r["goal_room_object"]) == pytest.approx(frac["object"])
        assert float(r["goal_room_tv"]) == pytest.approx(frac["tv_off"] + frac["tv_on"])
    assert (tmp_path / "run" / runs.DONE).exists() and (tmp_path / "run" / runs.CHECKPOINT).exists()
    # the stored config is the given one with `auto` precision resolved for this machine, and the
    # test sets (None: the env's) resolved to every set PlaygroundRGB offers, in its order
    resolved = resolve_precision(cfg.precision, "cpu")[0]
    assert resolved in (Precision.fp32, Precision.bf16) and cfg.test_sets is None
    stored = dataclasses.replace(cfg, precision=resolved, test_sets=("object", "start"))
    assert config_mod.load(tmp_path / "run" / runs.CONFIG) == stored
    assert set(res.last_test) == {"object", "start"}


@pytest.mark.integration
def test_existing_run_folder_is_never_overwritten_silently(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    with pytest.raises(runs.RunExistsError, match="--resume"):
        train(tiny(epochs=1), d, progress=False)
    assert (d / "notes.txt").read_text() == "mine"
    with pytest.raises(runs.RunExistsError, match="not a grimgep run"):
        train(tiny(epochs=1), d, resume=True, progress=False)
    train(tiny(epochs=1), d, overwrite=True, progress=False)
    assert not (d / "notes.txt").exists()


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_time" and not k.startswith("time_")} for r in rows]


@pytest.mark.integration
def test_resume_after_crash_reproduces_uninterrupted_run(tmp_path, monkeypatch):
    cfg = tiny(epochs=4, checkpoint_every=2)
    train(cfg, tmp_path / "a", progress=False)
    full = runs.read_metrics(tmp_path / "a" / runs.METRICS)

    original = Trainer.run_epoch

    def crashing(self):
        if self.phases.epoch == 3:  # epoch 3's row is written, its checkpoint is not
            raise KeyboardInterrupt("simulated crash")
        return original(self)

    monkeypatch.setattr(Trainer, "run_epoch", crashing)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "b", progress=False)
    assert len(runs.read_metrics(tmp_path / "b" / runs.METRICS)) == 3
    monkeypatch.setattr(Trainer, "run_epoch", original)
    train(cfg, tmp_path / "b", resume=True, progress=False)
    resumed = runs.read_metrics(tmp_path / "b" / runs.METRICS)
    assert [int(r["epoch"]) for r in resumed] == [1, 2, 3, 4]
    assert strip(resumed) == strip(full)


def test_test_sets_follow_the_env_unless_given():
    assert config_mod.resolve_test_sets(None, ("object", "start")) == ("object", "start")
    assert config_mod.resolve_test_sets(None, ("objects",)) == ("objects",)
    assert config_mod.resolve_test_sets(None, None) == ()  # an env without test goals
    assert config_mod.resolve_test_sets(("start",), ("object", "start")) == ("start",)
    assert config_mod.resolve_test_sets((), ("object", "start")) == ()  # asked for no evaluation
    # a resumed run given no --test-sets keeps the ones it stored; other ones are a difference
    stored = dataclasses.replace(tiny(), test_sets=("object", "start"))
    assert config_mod.differences(stored, tiny()) == {}
    assert config_mod.differences(stored, dataclasses.replace(tiny(), test_sets=("start",))) == {
        "test_sets": (["object", "start"], ["start"])
    }


def test_config_validation_errors():
    bad = [
        (dict(epochs=0), "epochs must be > 0"),
        (dict(buffer_capacity=-1), "buffer_capacity must be > 0"),
        (dict(warmup_steps=-5), "warmup_steps must be >= 0"),
    ]
    for kw, msg in bad:
        with pytest.raises(ValueError, match=msg):
            tiny(**kw).validate()
    cfg = tiny()
    cfg.sampler.alpha = -2.0
    with pytest.raises(ValueError, match="alpha must be in"):
        cfg.validate()
    cfg = tiny()
    cfg.sampler.name = "nope"
    with pytest.raises(ValueError, match="unknown goal sampler"):
        cfg.validate()


def test_presets_validate_and_paper_values():
    for fn in config_mod.PRESETS.values():
        fn().validate()
    p = config_mod.paper()
    assert (p.epochs, p.warmup_steps, p.goals_per_epoch, p.sac_updates_per_epoch, p.buffer_capacity) == (
        1000,
        10_000,
        10,
        1000,
        100_000,
    )
    assert (p.sac.batch_size, p.sac.hidden_sizes, p.sac.lr, p.sac.gamma, p.sac.tau) == (
        1024,
        (400, 300),
        1e-3,
        0.99,
        1e-3,
    )
    assert (p.vae.latent_dim, p.vae.beta, p.vae.batch_size) == (16, 20.0, 128)
    assert [p.vae_schedule.batches(e) for e in (1, 10, 11, 300, 301, 302, 304)] == [1000, 1000, 200, 200, 200, 0, 200]
    assert (p.her.rollout, p.her.buffer, p.her.future) == (0.2, 0.5, 0.3)


@pytest.mark.integration
def test_cli_train_tiny(tmp_path, capsys):
    cli_main(
        [
            "train",
            "tiny",
            "--run-dir",
            str(tmp_path / "cli"),
            "--sampler.name",
            "countbased",
            "--sampler.alpha",
            "-0.25",
            "--epochs",
            "1",
        ]
    )
    out = capsys.readouterr().out
    assert "run folder" in out
    cfg = config_mod.load(tmp_path / "cli" / runs.CONFIG)
    assert cfg.sampler.name == "countbased" and cfg.sampler.alpha == -0.25 and cfg.epochs == 1
    with pytest.raises(SystemExit):
        cli_main(["train", "tiny", "--sampler.alpha", "0.5", "--run-dir", str(tmp_path / "bad")])


def test_old_run_configs_keep_the_vae_objective_they_were_written_with(tmp_path):
    """A config.json from before the rlkit objective has no recon_reduction: it meant `sum`."""
    import json

    cfg = tiny()
    config_mod.save(cfg, tmp_path / "config.json")
    d = json.loads((tmp_path / "config.json").read_text())
    assert config_mod.load(tmp_path / "config.json").vae.recon_reduction == "mean"
    for sub in (d["vae"], d["grim"]["clustering"]["vae"]):
        for k in ("recon_reduction", "min_variance", "clamp_output"):
            del sub[k]
    (tmp_path / "config.json").write_text(json.dumps(d))
    old = config_mod.load(tmp_path / "config.json")
    for v in (old.vae, old.grim.clustering.vae):
        assert (v.recon_reduction, v.min_variance, v.clamp_output) == ("sum", 0.0, False)


def test_old_run_configs_keep_the_skewfit_density_they_were_written_with(tmp_path):
    """Before rlkit's decoder variance e, Skew-Fit's log p(x|z) had variance 1 (log-variance 0)."""
    import json

    cfg = tiny()
    assert cfg.sampler.skew_decoder_logvar == 1.0
    config_mod.save(cfg, tmp_path / "config.json")
    d = json.loads((tmp_path / "config.json").read_text())
    del d["sampler"]["skew_decoder_logvar"]
    (tmp_path / "config.json").write_text(json.dumps(d))
    assert config_mod.load(tmp_path / "config.json").sampler.skew_decoder_logvar == 0.0


@pytest.mark.integration
def test_metrics_of_an_older_run_gain_new_columns_on_resume(tmp_path):
    """A run logged by an earlier version (fewer columns) resumed by this one: the header widens,
    earlier rows keep their values and read blank in the new columns."""
    path = tmp_path / runs.METRICS
    w = runs.MetricsWriter(path)
    w.write({"epoch": 1, "a": 0.5})
    w = runs.MetricsWriter(path)  # a later process
    w.write({"epoch": 2, "a": 0.25, "b": 3})
    assert runs.read_metrics(path) == [{"epoch": "1", "a": "0.5", "b": ""}, {"epoch": "2", "a": "0.25", "b": "3"}]
    w.truncate_after(1)
    assert runs.read_metrics(path) == [{"epoch": "1", "a": "0.5", "b": ""}]
