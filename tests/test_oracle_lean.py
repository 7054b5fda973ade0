"""`--oracle-lean` (a diagnostic): a share of GRIMGEP's cluster draws sent to one cluster, chosen by the
training loop from ground truth; the rest from the bandit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_fair_start import _wrapper

from grimgep.imgep.samplers import categorical_sample
from grimgep.suite.experiments import EXPERIMENTS, Method, method_of
from grimgep.training import config as config_mod
from grimgep.training import runs


def test_lean_mixes_a_one_hot_into_the_bandit_by_hand() -> None:
    g, _ = _wrapper(fair=0)
    bright = int(g.labels[60])
    p = g.probs.copy()
    np.testing.assert_array_equal(g.draw_probs(), p)  # no lean: the bandit's
    g.lean(bright, 0.3)
    want = 0.7 * p
    want[bright] += 0.3
    np.testing.assert_allclose(g.draw_probs(), want)
    np.testing.assert_array_equal(g.probs, p)  # the bandit's own, as logged, unchanged
    # every use draws from the leaned probabilities: goal_probs sums them per cluster
    gp = g.goal_probs()
    np.testing.assert_allclose(np.bincount(g.labels[: len(gp)], weights=gp, minlength=3), want)
    # exploration goals: the same draws as categorical_sample on the leaned probabilities
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    idx = g.sample_goals(200, rng_a)
    np.testing.assert_array_equal(g.labels[idx], categorical_sample(want, 200, rng_b))
    with pytest.raises(ValueError, match=r"share must be in \[0, 1\)"):
        g.lean(bright, 1.0)
    with pytest.raises(ValueError, match=r"cluster must be in \[0, 3\)"):
        g.lean(3, 0.3)


def test_an_update_clears_the_lean_and_a_checkpoint_keeps_it() -> None:
    g, images = _wrapper(fair=0)
    g.lean(0, 0.5)
    h, _ = _wrapper(fair=0)
    h.load_state_dict(g.state_dict())
    assert h.leaning == (0, 0.5)
    np.testing.assert_array_equal(h.draw_probs(), g.draw_probs())
    g.update(images, lambda x: x.reshape(len(x), -1)[:, :1].astype(np.float32), np.random.default_rng(1))
    assert g.leaning is None and np.array_equal(g.draw_probs(), g.probs)
    k, _ = _wrapper(fair=0)
    k.load_state_dict(g.state_dict())  # a checkpoint without a lean
    assert k.leaning is None


def test_oracle_lean_config_method_and_validation() -> None:
    m = Method("grim-countbased", -1.0, oracle_lean=0.3)
    assert m.key == "grim-countbased-a1-lean0.3" and m.label.endswith(
        "30% of draws to the most-outside cluster (oracle lean)"
    )
    assert m.reference == Method("grim-countbased", -1.0)
    cfg = m.apply(config_mod.tiny())
    assert cfg.oracle_lean == 0.3 and method_of(cfg) == m
    assert EXPERIMENTS["horizon-lean"].methods == (m,) and EXPERIMENTS["horizon-lean"].base().epochs == 300
    with pytest.raises(ValueError, match="oracle_lean 0.3 needs a GRIM method"):
        Method("countbased", -1.0, oracle_lean=0.3)
    bad = config_mod.tiny()
    bad.oracle_lean = 1.0
    with pytest.raises(ValueError, match=r"oracle_lean must be in \[0, 1\)"):
        bad.validate()
    bad = config_mod.tiny()
    bad.oracle_lean, bad.sampler.name = 0.3, "countbased"
    with pytest.raises(ValueError, match="draws no clusters"):
        bad.validate()


@pytest.mark.integration
def test_a_run_with_oracle_lean_leans_to_the_cluster_most_outside(tmp_path) -> None:
    """A tiny PlaygroundRGB run: each epoch the logged lean names the cluster with the most stored goal
    candidates outside the start room (the record's exact room_counts of the same clustering)."""
    from grimgep.training import train

    cfg = config_mod.tiny()
    cfg.sampler.name, cfg.oracle_lean, cfg.epochs, cfg.start_exploration = "grim-countbased", 0.3, 3, 0
    train(cfg, tmp_path / "run")
    rows = runs.read_metrics(tmp_path / "run" / runs.METRICS)
    recs = [json.loads(x) for x in (tmp_path / "run" / runs.CLUSTERS).read_text().splitlines()]
    assert len(rows) == len(recs) == 3
    for row, rec in zip(rows, recs):
        counts = np.asarray(rec["room_counts"])  # (K, R); room 0: the start room
        outside = counts[:, 1:].sum(1)
        assert outside.any(), "tiny's buffer holds states outside the start room"
        assert rec["lean"] == [int(np.argmax(outside)), 0.3] and int(row["grim_lean_cluster"]) == rec["lean"][0]
        k = rec["lean"][0]
        assert float(row["grim_lean_outside"]) == pytest.approx(outside[k] / counts[k].sum())
    bad = config_mod.tiny()
    bad.sampler.name, bad.oracle_lean, bad.ground_truth = "grim-countbased", 0.3, False
    with pytest.raises(ValueError, match="--oracle-lean needs the ground truth"):
        train(bad, tmp_path / "no-truth")
    assert not (tmp_path / "no-truth").exists()  # refused before the run folder is made
