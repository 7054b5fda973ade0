"""The run's ETA, priced phase by phase, against hand-computed values."""

from __future__ import annotations

import dataclasses

import pytest

from grimgep.training.config import VAEScheduleConfig, tiny
from grimgep.training.epoch import PhaseTimes
from grimgep.training.eta import EpochEta, clock


def eta_config(epochs=5):
    # VAE: 10 batches in epochs 1-2, 2 batches from epoch 3; evaluation at epochs 2 and 4 (and 5, the last)
    sched = VAEScheduleConfig(warmup=0, early=10, early_until=2, mid=2, mid_until=100, late=0)
    return dataclasses.replace(tiny(), epochs=epochs, eval_every=2, sac_updates_per_epoch=4, vae_schedule=sched)


def row(vae, sac, ev, rest) -> PhaseTimes:
    """An epoch's typed phase times (what the loop gives the ETA)."""
    return PhaseTimes(rollout=rest, vae=vae, refresh=0.0, sac=sac, sampler=0.0, log=0.0, eval=ev)


def total(t: PhaseTimes) -> float:
    return sum(t.columns().values())


def test_units_of_each_epoch_come_from_the_config():
    eta = EpochEta(eta_config())
    assert [eta.units(e)["vae"] for e in range(1, 6)] == [10, 10, 2, 2, 2]
    assert [eta.units(e)["eval"] for e in range(1, 6)] == [0, 1, 0, 1, 1]
    assert all(eta.units(e)["sac"] == 4 and eta.units(e)["epoch"] == 1 for e in range(1, 6))


def test_seconds_left_price_the_units_to_come_at_the_measured_rates():
    eta = EpochEta(eta_config())
    assert eta.seconds_left(0) is None
    # epoch 1: 10 VAE batches in 5 s (0.5 s each), 4 updates in 2 s (0.5 s each), no evaluation, 1 s else
    eta.observe(1, row(5.0, 2.0, 0.0, 1.0))
    # left: epochs 2-5: VAE 10 + 2 + 2 + 2 = 16 batches x 0.5 = 8; SAC 16 x 0.5 = 8; evaluation not
    # seen yet (0); 4 epochs x 1 s = 4
    assert eta.seconds_left(1) == pytest.approx(20.0)
    # epoch 2: 10 batches in 3 s (now 8 s / 20 = 0.4 each), 4 updates in 2 s, an evaluation of 6 s, 1 s
    eta.observe(2, row(3.0, 2.0, 6.0, 1.0))
    # left: epochs 3-5: VAE 6 x 0.4 = 2.4; SAC 12 x 0.5 = 6; evaluations at 4 and 5: 2 x 6 = 12; 3 x 1 = 3
    assert eta.seconds_left(2) == pytest.approx(23.4)
    assert eta.seconds_left(5) == 0.0


def test_an_eta_from_mean_epoch_seconds_would_be_wrong_where_this_one_is_exact():
    """Epochs whose costs follow the model: after epoch 1 the phase-priced ETA is the true rest,
    where the mean-epoch one (tqdm's) is 80% too high (expensive early VAE epochs)."""
    cfg = eta_config(epochs=10)
    cfg.eval_every = 100  # evaluation only at the last epoch: priced 0 until then
    eta = EpochEta(cfg)
    truth = [row(0.5 * eta.units(e)["vae"], 2.0, 0.0, 1.0) for e in range(1, 11)]
    eta.observe(1, truth[0])
    rest = sum(total(r) for r in truth[1:])
    assert eta.seconds_left(1) == pytest.approx(rest)
    mean_epoch = 9 * total(truth[0])
    # by hand: epoch 1 costs 5 + 2 + 1 = 8 s (10 VAE batches at 0.5 s), so the mean-epoch ETA says 9 x 8;
    # the truth is epoch 2's 8 s and eight epochs of 1 + 2 + 1 s (2 VAE batches): 40 s, 80% less
    assert mean_epoch == pytest.approx(72.0) and rest == pytest.approx(40.0)


def test_clock():
    assert clock(125) == "02:05" and clock(3725) == "1:02:05" and clock(0.4) == "00:00"
