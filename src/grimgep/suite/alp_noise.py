"""The ALP signal against its noise, per cluster and epoch, from GRIMGEP runs' ``clusters.jsonl``.

    python -m grimgep.suite.alp_noise RUN_DIR [RUN_DIR ...] --out docs/alp-noise

Each epoch's line of a ``grim-*`` run holds, per cluster: the paper's ALP (``alp_paper``), the ALP
its history would give from noise alone (``alp_noise``, from the within-half spread,
:func:`grimgep.grim.alp.alp_noise_from_histories`), the mean ALP of the same history with its
epochs shuffled (``alp_shuffled``), the bandit's probability, the cluster's size and its share of
TV-on states (``tv_on_fraction``, ground truth, logging only). From these this module computes,
reading the logs only:

* per cluster kind (TV-on clusters: at least 50% TV-on states; the others by their majority
  room), the mean ALP, the mean noise, the share of (cluster, epoch) points with histories of at
  least 4 entries whose ALP exceeds its noise estimate;
* the bandit's mass on TV-on clusters as the run had it (the paper's ALP) and as the
  noise-aware ALP (``max(ALP - noise, 0)``) would have set it from the same logged values
  (a counterfactual of one epoch's bandit, not a run with the option);

and writes ``alp_noise.png`` and ``table.md``.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from grimgep.grim import alp as alp_math
from grimgep.grim import bandit
from grimgep.grim.config import ClusterSampling
from grimgep.training import runs

#: A cluster is a TV-on cluster when at least this share of its logged states shows the active TV.
TV_CLUSTER = 0.5
#: Histories this long or longer (halves of 2+ entries) have a within-half spread; shorter ones
#: (2 or 3 entries) get a noise of sqrt(2 / pi) ALP by construction, always below their ALP.
LONG = 4


def points(run_dir: pathlib.Path) -> list[dict]:
    """One dict per (epoch, cluster) with a history of at least 2 entries: epoch, alp, noise,
    shuffled, prob, prob_denoised, size, tv (TV-on share). Raises if the run logged no noise."""
    path = pathlib.Path(run_dir) / runs.CLUSTERS
    if not runs.has_log(path):
        raise FileNotFoundError(f"{path} not found: the ALP noise needs a grim-* run folder")
    cfg = json.loads((pathlib.Path(run_dir) / runs.CONFIG).read_text())
    T, u = cfg["grim"]["temperature"], cfg["grim"]["uniform_share"]
    mode = ClusterSampling(cfg.get("cluster_sampling", "lp"))
    out = []
    records = runs.read_cluster_records(path)[0]
    if not any(r.alp_noise is not None for r in records):
        raise ValueError(f"{path} has no alp_noise: the run was made before the noise was logged; re-run it")
    for r in records:
        if r.alp_noise is None or r.tv_on_fraction is None:
            continue
        alp, noise = np.asarray(r.alp_paper), np.asarray(r.alp_noise)
        sizes = np.asarray(r.sizes)
        den = bandit.cluster_probabilities(alp_math.denoised_alp(alp, noise), sizes > 0, T, u, mode)
        for c in range(len(alp)):
            if r.history_lengths[c] < 2:
                continue
            room = "?"
            if r.rooms and r.room_composition is not None and sum(r.room_composition[c]) > 0:
                room = r.rooms[int(np.argmax(r.room_composition[c]))]
            out.append(
                {
                    "epoch": r.epoch,
                    "length": int(r.history_lengths[c]),
                    "room": room,
                    "alp": alp[c],
                    "noise": noise[c],
                    "shuffled": r.alp_shuffled[c],
                    "prob": r.probs[c],
                    "prob_denoised": float(den[c]),
                    "size": int(sizes[c]),
                    "tv": r.tv_on_fraction[c],
                }
            )
    return out


def summary(groups: dict[str, list[pathlib.Path]]) -> list[str]:
    """Markdown table lines: per group of runs and cluster kind."""
    lines = [
        "| runs | clusters | (cluster, epoch) points | mean ALP | mean noise (within halves) "
        f"| mean ALP, epochs shuffled | share with ALP > noise, histories of >= {LONG} entries (points) "
        "| mean bandit mass per epoch, paper ALP "
        "| mean bandit mass per epoch, noise-aware ALP |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, dirs in groups.items():
        per_run = {d: points(d) for d in dirs}  # each run's log read once
        pts = [p for ps in per_run.values() for p in ps]
        n_epochs = {(str(d), p["epoch"]) for d, ps in per_run.items() for p in ps}
        rooms = sorted({p["room"] for p in pts if p["tv"] < TV_CLUSTER})
        kinds = [("TV-on", lambda p: p["tv"] >= TV_CLUSTER)]
        kinds += [(f"other, {room}", lambda p, room=room: p["tv"] < TV_CLUSTER and p["room"] == room) for room in rooms]
        for kind, keep in kinds:
            sel = [p for p in pts if keep(p)]
            if not sel:
                continue
            a = np.array([p["alp"] for p in sel])
            nz = np.array([p["noise"] for p in sel])
            sh = np.array([p["shuffled"] for p in sel])
            mass = sum(p["prob"] for p in sel) / len(n_epochs)
            mass_d = sum(p["prob_denoised"] for p in sel) / len(n_epochs)
            long = np.array([p["length"] >= LONG for p in sel])
            above = f"{np.mean(a[long] > nz[long]):.2f} ({long.sum()})" if long.any() else "-"
            lines.append(
                f"| {name} ({len(dirs)} runs) | {kind} | {len(sel)} | {a.mean():.4f} | {nz.mean():.4f} "
                f"| {sh.mean():.4f} | {above} | {mass:.3f} | {mass_d:.3f} |"
            )
    return lines


def figure(groups: dict[str, list[pathlib.Path]], out: pathlib.Path) -> pathlib.Path:
    from grimgep.suite.plots import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(2, len(groups), figsize=(4.8 * len(groups), 7.0), squeeze=False)
    for j, (name, dirs) in enumerate(groups.items()):
        per_run = [points(d) for d in dirs]  # each run's log read once
        pts = [p for ps in per_run for p in ps if p["length"] >= LONG]
        a = np.array([p["alp"] for p in pts])
        nz = np.array([p["noise"] for p in pts])
        tv = np.array([p["tv"] for p in pts])
        ax = axes[0, j]
        sc = ax.scatter(nz, a, c=tv, cmap="coolwarm", vmin=0, vmax=1, s=6, alpha=0.6, lw=0)
        top = max(a.max(), nz.max()) * 1.05 if len(a) else 1
        ax.plot([0, top], [0, top], "k--", lw=0.8, label="ALP = noise")
        ax.set_xlabel("ALP from noise alone (within-half spread)")
        ax.set_ylabel("ALP (paper)")
        ax.set_title(f"{name}\n(cluster, epoch) points, histories of >= {LONG} entries", fontsize=8)
        ax.legend(fontsize=7)
        fig.colorbar(sc, ax=ax, label="share of TV-on states")
        ax = axes[1, j]
        epochs = sorted({p["epoch"] for p in pts})
        for key, label, style in (("prob", "paper ALP (as run)", "-"), ("prob_denoised", "noise-aware ALP", "--")):
            mass = []
            for ps in per_run:
                by = {}
                for p in ps:
                    if p["tv"] >= TV_CLUSTER:
                        by[p["epoch"]] = by.get(p["epoch"], 0.0) + p[key]
                mass.append([by.get(e, 0.0) for e in epochs])
            ax.plot(epochs, np.mean(mass, 0), style, label=label)
        ax.set_xlabel("epoch")
        ax.set_ylabel(f"bandit mass on TV-on clusters (>= {TV_CLUSTER:.0%} TV-on)")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("GRIMGEP's ALP against its noise (mean over runs below)", fontsize=10)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "alp_noise.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="grim-* run folders; NAME=DIR,DIR groups them under NAME")
    p.add_argument("--out", required=True, help="folder for alp_noise.png and table.md")
    args = p.parse_args(argv)
    groups: dict[str, list[pathlib.Path]] = {}
    for item in args.runs:
        name, _, dirs = item.rpartition("=")
        paths = [pathlib.Path(d) for d in dirs.split(",")]
        groups.setdefault(name or paths[0].name, []).extend(paths)
    out = pathlib.Path(args.out)
    fig = figure(groups, out)
    lines = summary(groups)
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {fig} and {out / 'table.md'}")


if __name__ == "__main__":
    main()
