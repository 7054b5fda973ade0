"""Cluster gallery of a GRIMGEP checkpoint: one row per GMM cluster.

Each row shows random member states of the cluster, its size, its absolute learning
progress, its bandit probability and its ground-truth composition (the largest
categories, from the run's ``clusters.jsonl`` record of the checkpoint's epoch), so the
cluster that holds the active TV stands out at a glance.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.snapshot import Snapshot


@dataclasses.dataclass
class ClusterRow:
    cluster: int
    size: int
    alp: float
    prob: float
    composition: dict[str, float]  # category -> share of the cluster's states (largest first)
    members: np.ndarray  # (k, H, W, 3) uint8 sample states


def cluster_rows(run_dir: pathlib.Path, per_cluster: int = 8, seed: int = 0) -> tuple[int, list[ClusterRow]]:
    """``(epoch, rows)`` of a run's checkpoint; members drawn with ``np.random.default_rng(seed)``."""
    run_dir = pathlib.Path(run_dir)
    if not (run_dir / runs.CHECKPOINT).exists():
        raise FileNotFoundError(f"{run_dir} has no {runs.CHECKPOINT}: train (or resume) the run first")
    cfg, name = config_mod.load_named(run_dir / runs.CONFIG)  # the sampler name parsed once, by validate()
    if not name.grim:
        raise ValueError(f"{run_dir} is a {cfg.sampler.name!r} run: only grim-* runs have clusters")
    snap = Snapshot.from_dict(runs.load_checkpoint(run_dir, "cpu"))
    grim = snap.clusters  # a grim-* run's sampler is its Grimgep
    if grim is None or not grim.fitted:
        raise ValueError(f"{run_dir}: the checkpoint (epoch {snap.epoch}) precedes the first clustering")
    epoch = snap.epoch
    images = snap.stored_images  # (N, H, W, 3) flat stored states
    labels = grim.labels[: len(images)]
    record = None
    if runs.has_log(run_dir / runs.CLUSTERS):
        record = next((r for r in runs.read_cluster_records(run_dir / runs.CLUSTERS)[0] if r.epoch == epoch), None)
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(len(grim.sizes)):
        members = np.flatnonzero(labels == k)
        pick = np.sort(rng.choice(members, min(per_cluster, len(members)), replace=False)) if len(members) else members
        comp: dict[str, float] = {}
        if record is not None and record.composition is not None and k < len(record.composition):
            shares = np.asarray(record.composition[k])
            order = np.argsort(-shares, kind="stable")
            comp = {record.categories[i]: float(shares[i]) for i in order if shares[i] > 0}
        rows.append(ClusterRow(k, int(len(members)), float(grim.alp[k]), float(grim.probs[k]), comp, images[pick]))
    return epoch, rows


def draw(rows: list[ClusterRow], epoch: int, out: pathlib.Path, per_cluster: int, title: str = "") -> None:
    from grimgep.extras import require

    require("matplotlib", "plots").use("Agg")
    import matplotlib.pyplot as plt

    ncol = per_cluster + 1
    fig, axes = plt.subplots(
        len(rows),
        ncol,
        figsize=(1.1 * per_cluster + 3.2, 1.15 * len(rows) + 0.5),
        squeeze=False,
        gridspec_kw={"width_ratios": [1] * per_cluster + [3.0]},
    )
    for r, row in enumerate(rows):
        for c in range(per_cluster):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(row.members):
                ax.imshow(row.members[c], interpolation="nearest")
        ax = axes[r, -1]
        ax.axis("off")
        comp = ", ".join(f"{k} {100 * v:.0f}%" for k, v in list(row.composition.items())[:3]) or "composition n/a"
        ax.text(
            0.0,
            0.5,
            f"cluster {row.cluster}: {row.size} states\nALP {row.alp:.4f}, p {row.prob:.3f}\n{comp}",
            va="center",
            ha="left",
            fontsize=7,
            transform=ax.transAxes,
        )
    fig.suptitle(title or f"GMM clusters at epoch {epoch}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
