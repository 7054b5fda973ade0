"""The paper's figures from run folders: curves over epochs, mean ± s.e. over seeds.

* ``performance``: test performance and the percentage of sampled goals that show the
  active TV, smoothed over ``smooth`` epochs (25, as in the paper's 2D figures);
* ``categories``: one panel per ground-truth goal category (room / object), the
  per-object and per-room sampling panels of the ablation figures;
* ``rooms``: one panel per room, the share of goals whose state lies in it (runs that log
  ``goal_room_*``);
* ``cluster_quality`` (GRIM methods): how well the clusters isolate the active TV and the
  rooms (:mod:`grimgep.training.ground_truth`), and how many clusters there are;
* :func:`bandit_figure` (one run, ``grimgep bandit``): each cluster's ALP and bandit
  probability per epoch, coloured by its majority ground-truth category.

``stat="iqm"`` draws, instead of mean ± s.e., the interquartile mean over seeds with its 95%
bootstrap band (rliable's convention; :func:`~grimgep.suite.analysis.iqm_bands`).

Dots along the bottom of a panel mark the epochs where a Welch t-test (p < ``p``)
separates a method from its reference (GRIM from its unwrapped counterpart, GRIM-UNI
from GRIM-LP), one row of dots per compared method, in its colour.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.suite import analysis, experiments
from grimgep.training import columns as C
from grimgep.training import runs
from grimgep.training.ground_truth import TV_CLUSTER_THRESHOLD

FORMATS = ("png", "pdf")
#: ``metrics.csv`` columns of the goals' rooms (``goal_room_<room>``), drawn as ``rooms.{png,pdf}``.
ROOM_PREFIX = C.GOAL_ROOM.prefix
#: What a curve's line and band show: ``mean`` ± s.e. over seeds, or ``iqm`` with a 95% bootstrap band.
STATS = ("mean", "iqm")
#: Bootstrap repetitions of the IQM bands (generator seeded 0: a figure is the same each time).
IQM_REPS = 2000


def _pyplot():
    from grimgep.extras import require

    matplotlib = require("matplotlib", "plots")

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def curve(group: list[analysis.RunData], column: str, window: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(epochs (E',), smoothed values (S, E'))``, keeping epochs where some seed logged a value."""
    epochs, v = analysis.stack(group, column)
    keep = ~np.all(np.isnan(v), axis=0)
    return epochs[keep], analysis.smooth(v[:, keep], epochs[keep], window) * scale


def panel(
    ax,
    groups: dict[experiments.Method, list[analysis.RunData]],
    column: str,
    title: str,
    window: int,
    p: float,
    colors: dict,
    scale: float = 1.0,
    ylabel: str = "",
    stat: str = "mean",
) -> None:
    """One panel: a band per method (mean ± s.e., or IQM with its 95% bootstrap interval),
    significance dots against references."""
    import matplotlib.transforms as mtransforms

    curves = {m: curve(rs, column, window, scale) for m, rs in groups.items()}
    for m, (ep, v) in curves.items():
        if stat == "iqm":
            line, lo, hi = analysis.iqm_bands(v, np.random.default_rng(0), IQM_REPS)
        else:
            line, sem = analysis.mean_sem(v)
            lo, hi = line - np.nan_to_num(sem), line + np.nan_to_num(sem)
        ax.plot(ep, line, color=colors[m], label=f"{m.label} ({v.shape[0]})", lw=1.5)
        ax.fill_between(ep, lo, hi, color=colors[m], alpha=0.2, lw=0, rasterized=True)  # the PDFs stay small
    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    row = 0
    for m, (ep, v) in curves.items():
        ref = m.reference
        if ref not in curves:
            continue
        ep_r, v_r = curves[ref]
        common, i, j = np.intersect1d(ep, ep_r, return_indices=True)
        pv = analysis.welch_p(v[:, i], v_r[:, j])
        sig = common[pv < p]
        ax.scatter(
            sig, np.full(len(sig), 0.02 + 0.035 * row), s=6, color=colors[m], transform=trans, clip_on=False, zorder=3
        )
        row += 1
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("epoch")
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _colors(methods) -> dict:
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")
    return {m: cmap(i % 10) for i, m in enumerate(methods)}


def categories_of(groups: dict[experiments.Method, list[analysis.RunData]]) -> tuple[str, list[str]]:
    """(column prefix, names) of the per-category goal shares: ``goal_share_`` (a goal counts for
    every object it shows) when logged, else the exclusive ``goal_frac_`` of older runs."""
    first = next(iter(groups.values()))[0]
    prefix = C.GOAL_SHARE.prefix if C.GOAL_SHARE.of(first.columns) else C.GOAL_FRAC.prefix
    return prefix, [c[len(prefix) :] for c in first.columns if c.startswith(prefix)]


def _legend(fig, ax) -> None:
    """One legend for the figure, below the panels (method label and its number of seeds)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        ncol=min(len(labels), 4),
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )  # below the figure; savefig(bbox_inches="tight") keeps it


def _finish(fig, first_ax, title: str, out: pathlib.Path, stem: str, overwrite: bool) -> list[pathlib.Path]:
    """Legend below the panels, title, layout, then ``save`` and close."""
    _legend(fig, first_ax)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    paths = save(fig, out, stem, overwrite)
    _pyplot().close(fig)
    return paths


def save(fig, out: pathlib.Path, stem: str, overwrite: bool) -> list[pathlib.Path]:
    paths = [out / f"{stem}.{fmt}" for fmt in FORMATS]
    runs.refuse_existing(paths, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    return paths


def plot_all(
    groups: dict[experiments.Method, list[analysis.RunData]],
    out: pathlib.Path,
    *,
    window: int = 25,
    p: float = 0.05,
    overwrite: bool = False,
    title: str = "",
    stat: str = "mean",
) -> list[pathlib.Path]:
    """Write ``performance.{png,pdf}``, ``categories.{png,pdf}``, ``rooms.{png,pdf}`` where the runs
    logged their goals' rooms and, for GRIMGEP runs,
    ``cluster_quality.{png,pdf}`` into ``out``; ``stat``: one of :data:`STATS`."""
    if stat not in STATS:
        raise ValueError(f"stat must be one of {STATS}, got {stat!r}")
    fig_args = _FigureArgs(groups, out, window, p, overwrite, stat, _colors(groups))
    first = next(iter(groups.values()))[0]
    headline = first.test_sets[0] if first.test_sets else ""
    floors = analysis.floors_for(groups, headline)
    written = performance_figure(fig_args, title, floors)
    written += measures_figure(groups, headline, floors, out, window, p, fig_args.colors, stat, overwrite)
    written += share_figures(fig_args)
    written += cluster_quality_figure(fig_args)
    return written


@dataclasses.dataclass(frozen=True)
class _FigureArgs:
    """What every figure of :func:`plot_all` is drawn from and how."""

    groups: dict
    out: pathlib.Path
    window: int
    p: float
    overwrite: bool
    stat: str
    colors: dict

    @property
    def band(self) -> str:
        return "mean ± s.e." if self.stat == "mean" else "IQM, 95% bootstrap band,"


def performance_figure(a: _FigureArgs, title: str, floors) -> list[pathlib.Path]:
    """``performance``: each test set's score (the floors on the headline's) and the TV share."""
    first = next(iter(a.groups.values()))[0]
    headline = first.test_sets[0] if first.test_sets else ""
    cols = [(C.TEST_SUCCESS.name(), f"test performance ({headline})", 1.0, "success")]
    cols += [(C.TEST.name(set=t), f"test performance ({t})", 1.0, "success") for t in first.test_sets[1:]]
    tv_col = analysis.tv_column(first.columns)
    if tv_col in first.columns:
        cols.append((tv_col, "sampled goals showing the active TV", 100.0, "% of goals"))
    fig, axes = _pyplot().subplots(1, len(cols), figsize=(4.2 * len(cols), 3.4), squeeze=False)
    for ax, (c, t, s, yl) in zip(axes[0], cols, strict=True):
        panel(ax, a.groups, c, t, a.window, a.p, a.colors, s, yl, a.stat)
        if c == C.TEST_SUCCESS.name() and floors is not None:
            floor_lines(ax, floors)
    caption = title or f"{a.band} over seeds, {a.window}-epoch smoothing; dots: Welch p < {a.p} vs reference"
    return _finish(fig, axes[0, 0], caption, a.out, "performance", a.overwrite)


def logged_groups(groups: dict, columns: list[str]) -> tuple[dict, list[str]]:
    """The groups whose every run logged all of ``columns``, and the labels of those left out (a
    probe run from before the probe logged its goals' rooms, for one: `horizon-probe`'s at `704cae7`)."""
    kept = {m: rs for m, rs in groups.items() if all(c in r.columns for r in rs for c in columns)}
    return kept, [m.label for m in groups if m not in kept]


def share_figures(a: _FigureArgs) -> list[pathlib.Path]:
    """``categories`` (and ``rooms`` where runs logged them): the share of goals in each, a panel
    each, over the groups that logged those columns (the caption names any left out)."""
    prefix, cats = categories_of(a.groups)
    shares = [("categories", prefix, cats, "goals", "showing each category")]
    logged = dict.fromkeys(c for rs in a.groups.values() for r in rs for c in r.columns if c.startswith(ROOM_PREFIX))
    rooms = [c[len(ROOM_PREFIX) :] for c in logged]  # in the order the runs logged them
    if rooms:
        shares.append(("rooms", ROOM_PREFIX, rooms, "goals in room", "by the room the goal's agent stands in"))
    written = []
    for stem, col_prefix, names, label, what in shares:
        groups, left_out = logged_groups(a.groups, [f"{col_prefix}{c}" for c in names])
        if not groups:
            continue
        ncol = min(4, len(names))
        nrow = -(-len(names) // ncol)
        fig, axes = _pyplot().subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
        for k, c in enumerate(names):
            ylabel = "% of goals" if k % ncol == 0 else ""
            panel(
                axes[k // ncol, k % ncol], groups, f"{col_prefix}{c}", f"{label}: {c}", a.window, a.p, a.colors,
                100.0, ylabel, a.stat,
            )  # fmt: skip
        for k in range(len(names), nrow * ncol):
            axes[k // ncol, k % ncol].axis("off")
        caption = f"percentage of sampled goals {what}; {a.band} {a.window}-epoch smoothing; "
        caption += f"dots: Welch p < {a.p} vs reference"
        caption += f"; not logged by: {', '.join(left_out)}" if left_out else ""
        written += _finish(fig, axes[0, 0], caption, a.out, stem, a.overwrite)
    return written


def cluster_quality_figure(a: _FigureArgs) -> list[pathlib.Path]:
    """``cluster_quality`` of the GRIMGEP runs (none without them): TV isolation, room purity, clusters."""
    grim_groups = {m: rs for m, rs in a.groups.items() if "grim_tv_isolation" in rs[0].columns}
    if not grim_groups:
        return []
    cols = [
        ("grim_tv_isolation", f"TV-on states in clusters ≥{TV_CLUSTER_THRESHOLD:.0%} TV-on", "share"),
        ("grim_room_purity", "room purity of the clusters", "share"),
        ("grim_n_clusters", "clusters", ""),
    ]
    fig, axes = _pyplot().subplots(1, len(cols), figsize=(4.2 * len(cols), 3.4), squeeze=False)
    for ax, (c, t, yl) in zip(axes[0], cols, strict=True):
        panel(ax, grim_groups, c, t, a.window, a.p, a.colors, 1.0, yl, a.stat)
    caption = (
        f"GRIMGEP's clusters against the ground truth (logging only); {a.band} over seeds, {a.window}-epoch smoothing"
    )
    return _finish(fig, axes[0, 0], caption, a.out, "cluster_quality", a.overwrite)


#: Floors drawn on performance panels (dashed, grey): (floor name, label).
FLOOR_LINES = (
    ("start", "start pose"),
    ("best_single_pose", "best single pose"),
    ("best_in_tv_room", "best in TV room"),
)


def floor_lines(ax, floors, goal_room: str | None = None) -> None:
    """The test set's floors (:func:`grimgep.suite.analysis.floors_for`) as labelled dashed lines."""
    for k, (name, label) in enumerate(FLOOR_LINES):
        y = floors.floor(name, goal_room)
        ax.axhline(y, color="0.4", ls=(0, (2 + 2 * k, 2)), lw=0.8, zorder=1)
        ax.annotate(label, (1.0, y), xycoords=("axes fraction", "data"), ha="right", va="bottom", fontsize=6)


def measures_figure(groups, test_set, floors, out, window, p, colors, stat, overwrite) -> list[pathlib.Path]:
    """``measures.{png,pdf}``: the finer measures every run logged (:func:`analysis.measure_columns`),
    score by goal room with the floors of that room's goals, where the episodes ended, where the
    agent went; nothing when the runs logged none."""
    columns = analysis.measure_columns(groups, test_set)
    columns += [c for c in (C.EPISODES_LEFT.name(),) if all(c in r.columns for rs in groups.values() for r in rs)]
    if not columns:
        return []
    plt = _pyplot()
    ncol = min(4, len(columns))
    nrow = -(-len(columns) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
    room_prefix = C.EVAL_ROOM.name(set=test_set, room="")
    for k, c in enumerate(columns):
        ax = axes[k // ncol, k % ncol]
        panel(ax, groups, c, c.removeprefix("eval_"), window, p, colors, 1.0, "", stat)
        if floors is not None and c.startswith(room_prefix):
            floor_lines(ax, floors, c.removeprefix(room_prefix))
        if floors is not None and c == C.EVAL_IN_GOAL_ROOM.name(
            set=test_set
        ):  # the share a policy never leaving reaches
            ax.axhline(floors.in_start_room_share, color="0.4", ls=(0, (2, 2)), lw=0.8, zorder=1)
            ax.annotate(
                "never leaving the start room",
                (1.0, floors.in_start_room_share),
                xycoords=("axes fraction", "data"),
                ha="right",
                va="bottom",
                fontsize=6,
            )
    for k in range(len(columns), nrow * ncol):
        axes[k // ncol, k % ncol].axis("off")
    return _finish(
        fig,
        axes[0, 0],
        f"finer measures ({test_set}: by goal room, where test episodes ended) and where the agent went; "
        f"{window}-epoch smoothing; dashed: floors of the test set",
        out,
        "measures",
        overwrite,
    )


def _category_colors(categories: list[str]) -> dict[str, tuple]:
    """A fixed colour per ground-truth category; the active TV always red."""
    plt = _pyplot()
    cmap = plt.get_cmap("tab20")
    # tab20 without its reds and pinks (kept for the active TV) and its dark grey
    palette = [cmap(i) for i in (0, 2, 4, 8, 10, 16, 18, 1, 3, 5, 9, 11, 15, 17, 19)]
    others = [c for c in categories if c != "tv_on"]
    colors = {c: palette[i % len(palette)] for i, c in enumerate(others)}
    colors["tv_on"] = (0.85, 0.1, 0.1, 1.0)
    return colors


def probability_by_majority(records: list[ClusterRecord]) -> tuple[np.ndarray, np.ndarray]:
    """``(epochs (E,), probability (E, C + 1))``: per epoch record of ``clusters.jsonl``, the bandit's
    probability summed over the clusters whose majority ground-truth category is each category
    (column C: clusters none of the logged states fell in)."""
    n_cat = len(records[0].categories)
    summed = np.zeros((len(records), n_cat + 1))  # last column: clusters none of the logged sample fell in
    for i, r in enumerate(records):
        np.add.at(summed[i], majority(r.composition, n_cat), np.asarray(r.probs, float))
    return np.array([r.epoch for r in records]), summed


def majority(composition, n_categories: int) -> np.ndarray:
    """(K,) majority category of each cluster; ``n_categories`` for a cluster with no logged state."""
    comp = np.asarray(composition, float).reshape(-1, n_categories)  # (K, C)
    return np.where(comp.sum(1) > 0, comp.argmax(1), n_categories)


def run_label(run_dir: pathlib.Path | str) -> str:
    """A run folder as a figure names it: its last three path parts (``sweep/method/seed0``),
    never the absolute path of the machine that made the figure."""
    parts = pathlib.Path(run_dir).resolve().parts[1:]
    return "/".join(parts[-3:])


def _cluster_dots(ax_alp, ax_prob, r: ClusterRecord, categories: list[str], colors: dict) -> None:
    """One epoch's clusters as dots: ALP (with the noise-alone ALP as dashes) and bandit probability,
    area by cluster size, colour by the cluster's majority category (the last of ``categories``: none)."""
    sizes = np.asarray(r.sizes, float)
    major = majority(r.composition, len(categories) - 1)  # (K,)
    probs, alp = np.asarray(r.probs), np.asarray(r.alp)
    area = 4 + 60 * np.sqrt(sizes / max(sizes.sum(), 1))
    c = [colors[categories[k]] for k in major]
    # rasterized: a 750-epoch run draws ~40,000 dots, which as PDF vectors weigh 6.5 MB (axes and text stay vectors)
    ax_alp.scatter(np.full(len(alp), r.epoch), alp, s=area, c=c, alpha=0.7, lw=0, rasterized=True)
    if r.alp_noise is not None:  # the ALP each cluster's history gives from noise alone
        ax_alp.scatter(np.full(len(alp), r.epoch), r.alp_noise, s=40, c="k", marker="_", lw=0.8, rasterized=True)
    ax_prob.scatter(np.full(len(probs), r.epoch), probs, s=area, c=c, alpha=0.7, lw=0, rasterized=True)


def bandit_figure(
    run_dir: pathlib.Path, out: pathlib.Path, overwrite: bool = False, notes: list[str] | None = None
) -> list[pathlib.Path]:
    """``bandit.{png,pdf}`` of one GRIMGEP run, from its ``clusters.jsonl``: per epoch, every cluster's
    ALP and bandit probability (a dot each, area by cluster size, colour by the cluster's majority
    ground-truth category), and the bandit's probability summed by majority category."""
    path = pathlib.Path(run_dir) / runs.CLUSTERS
    if not runs.has_log(path):
        raise FileNotFoundError(f"{path} not found: the bandit figure needs a grim-* run folder")
    records, partial = runs.read_cluster_records(path)  # a run still training: its whole lines
    if partial and notes is not None:
        notes.append(f"{path}: left out its last line, still being written")
    if not records or records[0].composition is None:
        raise ValueError(f"{path} holds no per-cluster composition (written by grim-* runs)")
    categories = list(records[0].categories) + ["no logged state"]
    colors = _category_colors(categories)
    colors["no logged state"] = (0.6, 0.6, 0.6, 1.0)
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.4), sharex=True)
    epochs, summed = probability_by_majority(records)
    for r in records:
        _cluster_dots(axes[0], axes[1], r, categories, colors)
    present = [k for k in range(len(categories)) if summed[:, k].any()]
    axes[2].stackplot(
        epochs,
        summed[:, present].T,
        colors=[colors[categories[k]] for k in present],
        labels=[categories[k] for k in present],
        alpha=0.85,
    )
    axes[0].set_ylabel("ALP per cluster")
    if any(r.alp_noise is not None for r in records):
        axes[0].set_title("black dashes: each cluster's ALP from noise alone (within-half spread)", fontsize=8)
    axes[1].set_ylabel("bandit probability")
    axes[2].set_ylabel("probability by majority")
    axes[2].set_ylim(0, 1)
    axes[2].set_xlabel("epoch")
    for ax in axes:
        ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], marker="o", ls="", color=colors[categories[k]], label=categories[k]) for k in present]
    fig.legend(
        handles=handles,
        loc="upper center",
        ncol=min(len(handles), 6),
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    fig.suptitle(
        f"{run_label(run_dir)}: GRIMGEP's clusters per epoch "
        "(dot area: cluster size; colour: majority ground-truth category)",
        fontsize=8,
    )
    fig.tight_layout()
    written = save(fig, pathlib.Path(out), "bandit", overwrite)
    plt.close(fig)
    return written
