"""studies/cluster_study.py: candidate clusterings of rare out-of-room states, on hand-built features."""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import numpy as np
import pytest

from grimgep.grim.config import ClusteringConfig
from grimgep.imgep.config import SamplerConfig
from grimgep.training import config as config_mod
from grimgep.training import runs


@functools.cache
def _study():
    import bench_modules

    return bench_modules.load("cluster_study", "studies")


#: Five start-room blobs of 594 states (the second shows the TV) and a rare blob of 30 outside (1%), far apart.
COUNTS = (594, 594, 594, 594, 594, 30)
#: Five blobs, so the design's k = 5 has no component to spare for the rare one; fit on 500 of 3,000 states.
DESIGN = ClusteringConfig(embedder="pretrained", n_clusters=5, fit_max_states=500, pca_dim=8)


def _buffer(seed: int = 0):
    study, rng = _study(), np.random.default_rng(seed)
    centres = np.zeros((6, 8))
    for i in range(5):
        centres[i, i] = 12.0  # the start-room blobs, 12 * sqrt(2) apart
    centres[5] = -20.0  # the rare blob, far from all of them
    blob = np.repeat(np.arange(6), COUNTS)  # (N,)
    x = (centres[blob] + rng.normal(size=(len(blob), 8))).astype(np.float32)  # (N, 8)
    rooms = (blob == 5).astype(np.int64)  # 0: the start room, 1: gallery
    novelty = np.where(blob == 5, 100.0, 1.0)  # the rare blob's states are the rarest
    return study.Buffer(
        name="blobs",
        images=np.zeros((len(blob), 1, 1, 3), np.uint8),
        features=x,
        latents=x[:, :4].copy(),
        novelty=novelty / novelty.sum(),
        rooms=rooms,
        vectors=np.zeros((len(blob), 4), np.float32),
        room_names=("tv_room", "gallery"),
        start=0,
        tv_rows=np.arange(len(blob)),
        tv_on=blob == 1,
        looks_out=np.zeros(len(blob), bool),
    )


def test_the_paper_fit_merges_the_rare_blob_into_a_start_room_cluster() -> None:
    study, buf = _study(), _buffer()
    labels = study.gmm_fit(buf, DESIGN, np.random.default_rng(0))
    s = study.score(labels, buf, 0.0, 0.0)
    assert s.held == 0.0 and s.out_sizes == [] and s.clusters == 5
    assert s.tv_isolation == 1.0 and s.tv_clusters == 1  # the TV blob keeps its cluster
    assert len(np.unique(labels[buf.outside])) == 1  # all 30 in one cluster, whose majority is inside


@pytest.mark.parametrize(
    "name, fn",
    [
        ("more components, on every state", lambda s: functools.partial(s.gmm_fit, k=6, fit=0)),
        ("a novelty-weighted fit sample", lambda s: functools.partial(s.gmm_fit, weighted=True)),
        ("a coverage fit sample", lambda s: s.coverage_fit),
        ("k by BIC", lambda s: functools.partial(s.ic_fit, grid=(3, 6, 9), criterion="bic")),
        ("the rarest states' cluster", lambda s: s.rare_fit),
        ("k-means++ with k = 6", lambda s: lambda b, d, r: s.kmeans_fit(b, dataclasses.replace(d, n_clusters=6), r)),
        ("a Dirichlet-process GMM", lambda s: functools.partial(s.dp_gmm_fit, upper=10)),
    ],
)
def test_candidates_meant_to_give_the_rare_blob_a_cluster_give_it_one(name: str, fn) -> None:
    study, buf = _study(), _buffer()
    at_k5 = "fit sample" in name  # k = 5, fit on 500: the sample alone gives the rare blob its component
    design = DESIGN if at_k5 or "rarest" in name else dataclasses.replace(DESIGN, fit_max_states=3000)
    candidate = fn(study)
    a, b = (candidate(buf, design, np.random.default_rng(i)) for i in range(2))
    s = study.score(a, buf, 0.0, 0.0)
    assert s.held == 1.0 and s.out_sizes == [30], name
    assert study.kept(a, b, buf.outside) == (1, 1), name
    if at_k5:  # k = 5 still: the rare blob's component is taken from the start room, two blobs merge
        assert s.clusters == 5 and len(np.unique(a[~buf.outside])) == 4
    else:
        assert s.tv_isolation == 1.0, name


def test_the_oracle_started_component_holds_the_rare_blob_when_k_has_room_for_it() -> None:
    study, buf = _study(), _buffer()
    design = dataclasses.replace(DESIGN, n_clusters=6, fit_max_states=3000)  # room for the rare blob; fit on all
    s = study.score(study.oracle_init_fit(buf, design, np.random.default_rng(0)), buf, 0.0, 0.0)
    assert s.held == 1.0 and s.out_sizes == [30] and s.clusters == 6 and s.tv_isolation == 1.0


def test_rare_cluster_moves_the_top_share_by_novelty_to_a_new_cluster() -> None:
    study = _study()
    labels = np.array([0, 0, 1, 1, 1, 0, 1, 0, 1, 0])
    novelty = np.array([0.1, 0.2, 0.05, 0.3, 0.1, 0.05, 0.05, 0.05, 0.05, 0.05])
    out = study.rare_cluster(labels, novelty, 0.2)  # 2 of 10: rows 3 and 1
    assert out.tolist() == [0, 2, 1, 2, 1, 0, 1, 0, 1, 0]
    assert labels.tolist() == [0, 0, 1, 1, 1, 0, 1, 0, 1, 0]  # not changed in place


def test_held_share_and_kept_by_hand() -> None:
    study = _study()
    outside = np.array([1, 1, 1, 1, 0, 0, 1, 0, 0, 0], bool)  # 5 outside
    a = np.array([0, 0, 0, 1, 1, 2, 2, 2, 3, 3])  # 0: 3/3 outside, 1: 1/2 (not a majority), 2: 1/3, 3: 0/2
    assert study.mostly_outside(a, outside).tolist() == [True, False, False, False]
    assert study.held_share(a, outside) == pytest.approx(3 / 5)
    # b: cluster 5 holds 2 of cluster 0's 3 states and is 2/2 outside: kept
    b = np.array([5, 5, 1, 1, 1, 1, 1, 1, 1, 1])
    assert study.kept(a, b, outside) == (1, 1)
    # exactly half of cluster 0's (4 states) in a cluster mostly outside still counts
    a4 = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    assert study.kept(a4, np.array([2, 2, 0, 0, 0, 0, 1, 1, 1, 1]), outside) == (1, 1)
    # 1 of its 3 in d's cluster 0 (mostly outside), 2 of 3 in d's cluster 1 (4/9 outside): not kept
    d = np.array([0, 1, 1, 1, 1, 1, 1, 1, 1, 1])
    assert study.kept(a, d, outside) == (0, 1)
    assert study.kept(np.zeros(10, np.int64), a, outside) == (0, 0)  # no cluster outside to keep
    assert np.isnan(study.held_share(a, np.zeros(10, bool)))


def test_mix_rows_give_exactly_the_asked_mix_without_repeats() -> None:
    study, rng = _study(), np.random.default_rng(0)
    inside, outside = np.arange(0, 1000), np.arange(1000, 1100)
    for share, n_out in ((0.01, 5), (0.05, 25)):
        rows = study.mix_rows(inside, outside, 500, share, rng)
        assert len(rows) == len(np.unique(rows)) == 500 and np.all(np.diff(rows) > 0)
        assert int(np.sum(rows >= 1000)) == n_out
    with pytest.raises(ValueError, match="needs 1045 inside and 55 outside"):
        study.mix_rows(inside, outside, 1100, 0.05, rng)
    size = study.largest_mix(83_000, 14_000, 0.01, 98_000)
    assert size == 83_838  # 838 outside, 83,000 inside: one more would need a start-room state twice
    assert study.largest_mix(83_000, 500, 0.05, 98_000) == 10_010  # 500 outside (round(500.5) = 500), 9,510 inside
    assert study.largest_mix(83_000, 14_000, 0.01, 50_000) == 50_000


def test_farthest_points_take_one_point_of_each_far_group_first() -> None:
    x = np.array([[0.0], [0.1], [10.0], [10.1], [20.0], [20.2]])
    for seed in range(4):
        rows = _study().farthest_points(x, 3, np.random.default_rng(seed))
        assert sorted(np.round(x[rows, 0] / 10).astype(int).tolist()) == [0, 1, 2]
    assert _study().farthest_points(x, 9, np.random.default_rng(0)).tolist() == [0, 1, 2, 3, 4, 5]


def test_candidate_rows_skip_reset_frames_and_padding() -> None:
    assert _study().candidate_rows(np.array([2, 3]), 4).tolist() == [1, 2, 5, 6, 7]


def test_novelty_weights_are_countbased_goal_probs() -> None:
    images = np.zeros((4, 6, 6, 3), np.uint8)
    images[3] = 255  # a cell of its own; the other three share one
    w = _study().novelty_weights(images, SamplerConfig())
    assert w == pytest.approx([1 / 6, 1 / 6, 1 / 6, 1 / 2])


def test_the_cli_refuses_a_folder_without_checkpoint_another_env_and_an_existing_out(tmp_path: pathlib.Path) -> None:
    study = _study()
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(SystemExit, match="not a run folder"):
        study.main([str(run)])
    config_mod.save(config_mod.tiny(), run / runs.CONFIG)
    with pytest.raises(SystemExit, match="has no checkpoint.pt"):
        study.main([str(run)])
    (run / runs.CHECKPOINT).write_bytes(b"")
    cfg = config_mod.tiny()
    if cfg.env_id.split("/")[-1].startswith("Explore3D"):
        cfg = dataclasses.replace(cfg, env_id="grimgep/PlaygroundRGB-v0")
    config_mod.save(cfg, run / runs.CONFIG)
    with pytest.raises(SystemExit, match="not of Explore3D"):
        study.main([str(run)])
    out = tmp_path / "out.md"
    out.write_text("kept")
    with pytest.raises(SystemExit, match="--overwrite"):
        study.main([str(run), "--out", str(out)])
    assert out.read_text() == "kept"
