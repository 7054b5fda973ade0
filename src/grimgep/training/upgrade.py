"""Upgrade the checkpoints of run folders written before version 0.2.

Those checkpoints pickled scikit-learn objects (the GMM, the PCA) and kept GRIMGEP's state
beside the sampler's. Loading a pickle can run code, so :func:`grimgep.training.runs.load_checkpoint`
refuses them; this module reads them only when the user says the folder is trusted, and rewrites
them in today's layout: tensors, arrays and plain values, GRIMGEP's state as the run's sampler
with the underlying sampler's inside. The old files are kept, renamed ``*.v01.pt``.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

from grimgep.training import config as config_mod
from grimgep.training import runs

#: Suffix of the kept pre-0.2 files: ``checkpoint.pt`` -> ``checkpoint.v01.pt``.
OLD_SUFFIX = ".v01.pt"


def convert(old: dict[str, Any]) -> dict[str, Any]:
    """A pre-0.2 checkpoint dict -> today's (:meth:`grimgep.training.loop.Trainer.state_dict`)."""
    from grimgep.grim.clustering import estimator_arrays

    if "grim" not in old:
        raise ValueError("is not a checkpoint of grimgep before 0.2 (it has no 'grim' entry)")
    new = {k: v for k, v in old.items() if k != "grim"}
    buffer = old["buffer"]
    n_stored = int(buffer["n_episodes"]) * int(buffer["obs"].shape[1])  # episodes x (T + 1) states
    sampler = {"n_stored": n_stored, **old["sampler"]}
    grim = old["grim"]
    if grim is not None:
        grim = dict(grim)
        grim["gmm"] = estimator_arrays(grim["gmm"])
        embedder = grim["embedder"]
        if isinstance(embedder, dict) and "pca" in embedder:  # the pretrained embedder
            grim["embedder"] = {**embedder, "pca": estimator_arrays(embedder["pca"])}
        sampler = {"inner": sampler, **grim}
    new["sampler"] = sampler
    return new


def upgrade_run(run_dir: pathlib.Path, trust: bool) -> list[pathlib.Path]:
    """Rewrite the pre-0.2 checkpoints of ``run_dir`` (``checkpoint.pt`` and ``checkpoint.prev.pt``)
    in today's layout; returns the files rewritten. ``trust`` must be True: the old files are
    unpickled, which runs whatever code they name."""
    import torch

    run_dir = pathlib.Path(run_dir)
    if not (run_dir / runs.CONFIG).exists():
        raise FileNotFoundError(f"{run_dir} holds no {runs.CONFIG}: give the folder of a grimgep run")
    config_mod.load(run_dir / runs.CONFIG)  # the run's config must still be readable
    if not trust:
        raise ValueError(
            f"upgrading {run_dir} unpickles its old checkpoints, which can run code: pass --trust if "
            "you or someone you trust wrote this run folder"
        )
    done = []
    with runs.RunLock(run_dir):
        for name in (runs.PREV_CHECKPOINT, runs.CHECKPOINT):
            path = run_dir / name
            if not path.exists():
                continue
            try:
                runs._read_checkpoint(path)
                continue  # already in today's layout
            except runs.PickledCheckpointError:
                pass
            kept = path.with_name(path.name.removesuffix(".pt") + OLD_SUFFIX)
            if kept.exists():
                raise FileExistsError(f"{kept} exists already: move it away before upgrading {path} again")
            old = torch.load(path, map_location="cpu", weights_only=False)
            try:
                new = convert(old)
            except (KeyError, ValueError, TypeError) as e:
                raise runs.RunFileError(path, f"cannot be upgraded ({type(e).__name__}: {e})", "") from None
            tmp = path.with_name(path.name + ".tmp")
            torch.save(runs.to_checkpoint(new), tmp)
            os.link(path, kept)  # the old file stays, under its new name, before the new one replaces it
            os.replace(tmp, path)
            done.append(path)
    return done
