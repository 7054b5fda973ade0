"""The clusters.jsonl record as a type (grimgep.grim.records.ClusterRecord): a GRIM run's lines read
back as records and write back the same JSON; older lines lack fields; a line of something else is refused."""

import json

import pytest

from grimgep.grim.records import ClusterRecord
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train


@pytest.mark.integration
def test_a_grim_runs_lines_round_trip_through_the_type(tmp_path):
    cfg = config_mod.tiny()
    cfg.sampler.name, cfg.epochs = "grim-countbased", 3
    train(cfg, tmp_path / "r", progress=False)
    lines = [json.loads(x) for x in (tmp_path / "r" / runs.CLUSTERS).read_text().splitlines()]
    records, partial = runs.read_cluster_records(tmp_path / "r" / runs.CLUSTERS)
    assert not partial and [r.epoch for r in records] == [1, 2, 3]
    for d, r in zip(lines, records, strict=True):
        assert json.dumps(r.to_json()) == json.dumps(d)  # every key has a field and comes back as written, in order
        assert len(r.alp) == len(r.probs) == len(r.sizes) == r.n_clusters
        assert r.categories and r.composition is not None and len(r.composition) == r.n_clusters
        assert r.embedder and all(not k.startswith("embedder_") for k in r.embedder)


def test_older_lines_and_foreign_lines():
    old = {"epoch": 4, "n_clusters": 2, "alp": [0.1, 0.0], "probs": [0.9, 0.1], "sizes": [10, 3]}
    r = ClusterRecord.from_json(old)
    assert r.alp_noise is None and r.composition is None and r.categories is None and r.to_json() == old
    with pytest.raises(ValueError, match=r"keys no ClusterRecord field holds: \['surprise'\]"):
        ClusterRecord.from_json({**old, "surprise": 1})
    with pytest.raises(ValueError, match=r"lacks \['probs'\]"):
        ClusterRecord.from_json({k: v for k, v in old.items() if k != "probs"})
    gt = r.with_ground_truth(["a", "b"], {"composition": [[1.0, 0.0], [0.5, 0.5]]})
    assert gt.categories == ["a", "b"] and gt.to_json()["composition"] == [[1.0, 0.0], [0.5, 0.5]]


def test_a_damaged_clusters_file_names_itself(tmp_path):
    p = tmp_path / runs.CLUSTERS
    p.write_text(json.dumps({"epoch": 1, "hello": 2}) + "\n")
    with pytest.raises(runs.RunFileError, match="clusters.jsonl: a clusters.jsonl line has keys no"):
        runs.read_cluster_records(p)
