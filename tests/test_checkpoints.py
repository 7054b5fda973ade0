"""Checkpoints hold tensors, arrays and plain values only: they load with weights_only=True."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
from sklearn.decomposition import PCA
from sklearn.mixture import GaussianMixture

from grimgep.grim.clustering import estimator_arrays, estimator_from_arrays
from grimgep.training import runs


def test_arrays_round_trip_exactly_through_a_weights_only_file(tmp_path):
    rng = np.random.default_rng(0)
    state = {
        "u8": rng.integers(0, 255, (3, 4, 4, 3), dtype=np.uint8),
        "b": np.array([True, False]),
        "i8": np.array([-1, 3], np.int8),
        "f64": rng.normal(size=5),
        "empty": np.zeros((2, 0), np.float32),
        "fortran": np.asfortranarray(rng.normal(size=(3, 4))),  # layout kept: BLAS gives the same bits
        "scalar": np.float64(2.5),
        "rng": rng.bit_generator.state,  # 128-bit Python ints
        "nested": [{"t": torch.arange(3)}, (np.arange(2), None, "x")],
    }
    runs.save_checkpoint(tmp_path, state)
    raw = torch.load(tmp_path / runs.CHECKPOINT, weights_only=True)  # no pickled objects inside
    back = runs.from_checkpoint(raw)
    assert back["fortran"].flags.f_contiguous and not back["fortran"].flags.c_contiguous
    for k in ("u8", "b", "i8", "f64", "empty", "fortran"):
        assert back[k].dtype == state[k].dtype and back[k].shape == state[k].shape
        np.testing.assert_array_equal(back[k], state[k])
    assert back["scalar"] == 2.5 and type(back["scalar"]) is float
    assert back["rng"] == state["rng"]
    assert torch.equal(back["nested"][0]["t"], torch.arange(3)) and back["nested"][1][1:] == (None, "x")
    np.testing.assert_array_equal(back["nested"][1][0], np.arange(2))


def test_objects_are_refused_when_saving_and_when_loading(tmp_path):
    with pytest.raises(TypeError, match="arrays and plain values only, not GaussianMixture"):
        runs.to_checkpoint({"gmm": GaussianMixture(2)})
    torch.save({k: 0 for k in runs.CHECKPOINT_KEYS} | {"gmm": GaussianMixture(2)}, tmp_path / runs.CHECKPOINT)
    with pytest.raises(runs.RunFileError, match="holds pickled objects"):
        runs.load_checkpoint(tmp_path)


def test_fitted_gmm_and_pca_as_arrays_predict_exactly_as_before():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(size=(100, 3)), rng.normal(5, 1, size=(100, 3))])
    gmm = GaussianMixture(2, covariance_type="full", random_state=0).fit(x)
    pca = PCA(2, random_state=0).fit(x)
    d = runs.from_checkpoint(runs.to_checkpoint({"gmm": estimator_arrays(gmm), "pca": estimator_arrays(pca)}))
    gmm2, pca2 = estimator_from_arrays(GaussianMixture, d["gmm"]), estimator_from_arrays(PCA, d["pca"])
    probe = rng.normal(2.5, 3, size=(500, 3))
    np.testing.assert_array_equal(gmm2.predict(probe), gmm.predict(probe))
    np.testing.assert_array_equal(gmm2.predict_proba(probe), gmm.predict_proba(probe))
    np.testing.assert_array_equal(pca2.transform(probe), pca.transform(probe))
    assert estimator_arrays(None) is None and estimator_from_arrays(PCA, None) is None


def same(a, b, path="") -> None:
    """Deep equality of checkpoint dicts (arrays and tensors by value, dtype and shape)."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True), path
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def pre_02_layout(d: dict) -> dict:
    """The layout grimgep wrote before 0.2 (what ``grimgep upgrade`` reads): GRIMGEP's state
    beside the sampler's, no ``n_stored``, scikit-learn objects pickled."""
    d = copy.deepcopy(d)
    old = {k: v for k, v in d.items() if k != "sampler"}
    grim = d["sampler"]
    inner = grim.pop("inner")
    inner.pop("n_stored")
    grim["gmm"] = estimator_from_arrays(GaussianMixture, grim["gmm"])
    grim["embedder"] = {**grim["embedder"], "pca": estimator_from_arrays(PCA, grim["embedder"]["pca"])}
    old.update(sampler=inner, grim=grim)
    return old


@pytest.mark.integration
def test_a_pre_02_checkpoint_is_refused_then_upgraded_and_resumed(tmp_path, capsys):
    from grimgep import cli
    from grimgep.training import config as config_mod
    from grimgep.training import upgrade
    from grimgep.training.lifecycle import train

    cfg = config_mod.tiny()
    cfg.sampler.name = "grim-countbased"
    cfg.grim.clustering.embedder, cfg.grim.clustering.n_clusters, cfg.grim.clustering.pca_dim = "pretrained", 3, 5
    run = tmp_path / "run"
    train(cfg, run, progress=False)
    today = runs.load_checkpoint(run)
    torch.save(pre_02_layout(today), run / runs.CHECKPOINT)  # pickled objects inside
    with pytest.raises(runs.PickledCheckpointError, match=f"grimgep upgrade {run} --trust"):
        runs.load_checkpoint(run)
    with pytest.raises(ValueError, match="pass --trust"):
        upgrade.upgrade_run(run, trust=False)
    assert not (run / "checkpoint.v01.pt").exists()
    with pytest.raises(SystemExit):  # the CLI refuses without --trust too
        cli.main(["upgrade", str(run)])
    cli.main(["upgrade", str(tmp_path), "--trust"])  # a sweep-like parent folder: every run under it
    assert "checkpoint.pt upgraded" in capsys.readouterr().out
    same(runs.load_checkpoint(run), today)
    assert (run / "checkpoint.v01.pt").exists()  # the old file is kept
    assert upgrade.upgrade_run(run, trust=True) == []  # nothing left to upgrade
    (run / runs.DONE).unlink()
    result = train(dataclasses.replace(cfg, epochs=3), run, resume=True, progress=False)
    assert result.epochs_done == 3
