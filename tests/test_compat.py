"""grimgep.training.compat: older versions' checkpoints read in the current layout, by hand values."""

import numpy as np

from grimgep.training import compat
from grimgep.training.snapshot import Snapshot


def test_checkpoints_of_older_versions_read_in_the_current_layout():
    cats = np.array([[0, 1], [2, 2]], np.int8)  # 2 episodes of 2 states
    gt = np.arange(8, dtype=np.float32).reshape(2, 2, 2)
    grim_03 = {"labels": np.array([0, 1, 1, -1]), "inner": {}, "sizes": np.array([1, 2]), "sampled": [1, 1, 0, 1]}
    old = {"buffer": {"obs": np.zeros(1), "categories": cats, "gt": gt}, "sampler": grim_03}
    new = compat.upgrade_checkpoint(old)
    assert set(new["buffer"]) == {"obs"} and "categories" in old["buffer"]  # the input is left as it was
    np.testing.assert_array_equal(new["truth"]["categories"], [0, 1, 2, 2])
    np.testing.assert_array_equal(new["truth"]["vectors"], gt.reshape(4, 2))
    assert new["truth"]["n_states"] == 4
    s = new["sampler"]
    np.testing.assert_array_equal(s["sampled_counts"], [1, 3])  # before 0.4: every draw; now their counts
    assert "sampled" not in s and s["n_stored"] == 3 and s["history_lengths"].tolist() == [2, 2]
    assert s["gmm_warm"] == {}
    current = {"buffer": {"obs": 1}, "sampler": {"n_stored": 0, "alpha": 1.0}}  # not GRIMGEP: untouched
    assert compat.upgrade_checkpoint(current) == current


def test_snapshot_reads_through_compat():
    d = {
        "epoch": 3, "env_steps": 10, "wall_time": 1.0, "rng": {}, "vae": {}, "sac": {}, "sampler_gen": None,
        "buffer": {"obs": np.zeros((1, 2, 4, 4, 3), np.uint8), "categories": np.zeros((1, 2), np.int8),
                   "gt": np.zeros((1, 2, 1), np.float32)},
        "sampler": {"n_stored": 2},
    }  # fmt: skip
    snap = Snapshot.from_dict(d)
    assert snap.truth["n_states"] == 2 and "categories" not in snap.buffer and snap.clusters is None
