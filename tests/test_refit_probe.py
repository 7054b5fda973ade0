"""studies/refit_sample_probe.py: the clusters outside the start room of a refit, on hand-built features."""

from __future__ import annotations

import numpy as np
import pytest

from grimgep.grim.config import ClusteringConfig


def _probe():
    import bench_modules

    return bench_modules.load("refit_sample_probe", "studies")


def _blobs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Three far-apart groups of 8-dim features (200, 200 and 30 states); the third lies outside."""
    centres = np.array([[0.0] * 8, [10.0] * 8, [-10.0] * 4 + [10.0] * 4])
    counts = (200, 200, 30)
    x = np.concatenate([c + rng.normal(size=(n, 8)) for c, n in zip(centres, counts, strict=True)])
    outside = np.repeat([False, False, True], counts)
    return x.astype(np.float32), outside


def test_a_refit_on_every_state_holds_the_rare_group_and_keeps_it() -> None:
    probe, rng = _probe(), np.random.default_rng(0)
    x, outside = _blobs(rng)
    cfg = ClusteringConfig(embedder="pretrained", n_clusters=3, pca_dim=3)
    a, b = (probe.refit(x, outside, 0, cfg, rng) for _ in range(2))
    assert a.sizes == [30] and a.held_share == 1.0 and a.held.sum() == 30
    assert a.top_share == 1.0 and a.top_size == 30
    assert probe.kept_share(a, b) == 1.0


def test_kept_share_by_hand() -> None:
    probe = _probe()
    held = lambda *i: np.isin(np.arange(6), i)  # noqa: E731
    refit = lambda h: probe.Refit(sizes=[], held=h, held_share=0.0, top_share=0.0, top_size=0, seconds=0.0)  # noqa: E731
    assert probe.kept_share(refit(held(0, 1, 2, 3)), refit(held(1, 3, 5))) == pytest.approx(0.5)  # 2 of 4 kept
    assert np.isnan(probe.kept_share(refit(held()), refit(held(1))))  # nothing held before
