"""GRIMGEP's two readings of "only the last l epochs" of a cluster's history, on a hand-built history."""

from __future__ import annotations

import numpy as np
import pytest
from test_fair_start import Brightness, _images

from grimgep.grim.clustering import ClusteringConfig
from grimgep.grim.config import GrimConfig, HistoryReading
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.config import SamplerConfig
from grimgep.imgep.samplers import GoalSpace, OnlineRIG
from grimgep.training import compat

ENCODE = lambda x: x.reshape(len(x), -1)[:, :1].astype(np.float32)  # noqa: E731


def grimgep(reading: HistoryReading) -> tuple[Grimgep, np.ndarray]:
    """Window l = 4. Dark goals attempted in epochs 1, 2, 9 and 10, grey ones in every epoch 1-10; each
    epoch's last state drifts from its goal by the epoch number (a trend: the performance falls)."""
    images = _images()
    space = GoalSpace(len(images), np.ones(len(images), bool), start_exploration=0)
    clustering = ClusteringConfig(n_clusters=3, fit_max_states=len(images))
    cfg = GrimConfig(window=4, history_reading=reading, clustering=clustering)
    g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(8, 8, 3), seed=0, embedder=Brightness(64))
    g.add_states(np.arange(len(images)), images)
    for epoch in range(1, 11):
        goals = np.array([0, 30] if epoch in (1, 2, 9, 10) else [30])  # dark (0) and grey (30) states
        lasts = np.clip(images[goals].astype(np.int64) + epoch, 0, 255).astype(np.uint8)
        g.history.add(images[goals], lasts, epoch, None)
    return g, images


@pytest.mark.parametrize("reading", list(HistoryReading))
def test_the_two_readings_by_hand(reading) -> None:
    g, images = grimgep(reading)
    record = g.update(images, ENCODE, np.random.default_rng(1), epoch=10)
    dark, grey = int(g.labels[0]), int(g.labels[30])
    lengths = record.history_lengths
    # grey: attempted in every epoch, its last 4 epochs either way; dark: its last 4 attempted epochs
    # are 1, 2, 9, 10 (reaching back 10 epochs), its calendar window 7-10 holds epochs 9 and 10 only
    assert lengths[grey] == 4
    assert lengths[dark] == (2 if reading is HistoryReading.calendar else 4)
    # performance -|z(last) - z(goal)| = -epoch (the first pixel drifts by the epoch): ALP by hand
    want_dark = abs(np.mean([-9]) - np.mean([-10])) if reading is HistoryReading.calendar else abs(-1.5 - -9.5)
    assert record.alp_paper[dark] == pytest.approx(want_dark)
    assert record.alp_paper[grey] == pytest.approx(abs(np.mean([-7, -8]) - np.mean([-9, -10])))


def test_the_calendar_reading_is_the_default_and_old_runs_keep_theirs() -> None:
    assert GrimConfig().history_reading is HistoryReading.calendar
    assert compat.LEGACY_DEFAULTS["GrimConfig"]["history_reading"] == "attempts"  # configs written before it
    with pytest.raises(ValueError, match="history_reading must be one of"):
        GrimConfig(history_reading="weekly").validate()
