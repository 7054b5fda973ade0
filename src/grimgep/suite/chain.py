"""The chain from stored states to exploration, link by link, from a run's logs: ``grimgep chain``.

    grimgep chain RUNS... [--window 150] [--start-room ROOM] [--out DIR]

GRIMGEP can lead an agent out of its start room only if every link holds: states outside are
stored (*supply*), some clusters hold mostly those states (*clustering*), the bandit weights those
clusters (*bandit*), goals are drawn outside (*goals*), an episode aimed outside goes there
(*reaching*), and learning progress on those clusters stands above what noise gives (*ALP
signal*). Per run and per window of epochs (``metrics.csv`` and ``clusters.jsonl`` only, no
checkpoint):

1. **supply**: the share of stored states outside the start room (``stored_outside_start``);
2. **clustering**: the share of the out-of-room states that sit in clusters whose majority is
   outside, and the highest share outside of any cluster (the most-outside cluster);
3. **bandit**: the bandit-weighted out-of-room share of the clusters, ``sum_k P(k) out_k``, and its
   ratio to the out-of-room share of the clustered states (1: the bandit leans neither way); ``P``
   includes a diagnostic ``--oracle-lean`` where the record has one;
4. **goals**: the share of exploration goals outside the start room (``goal_room_*``);
5. **reaching**: the probability that an episode leaves the start room given a goal outside it,
   and given a goal in it;
6. **ALP signal**: the mean ALP (the paper's) of TV clusters (at least 80% of their states show
   the active TV), other clusters of the start room and clusters outside, each against its
   shuffled-history null (``alp_shuffled``), over the clusters whose ALP is estimable.

Rooms of the clusters: exact from ``room_counts`` (every stored goal candidate, in the runs that
log it), else estimated from ``room_composition`` (the logger's 2,000-state composition sample)
times the cluster sizes, where a cluster with no sampled state is of unknown room and left out
(the column ``rooms`` says ``sample``; the archived runs of ``horizon-3d`` and ``perf-3d``).
Reaching: exact from ``left_start_goal_outside`` / ``left_start_goal_inside`` in the runs that log
them, else estimated from the epochs' aggregates (marked ``≈``, :func:`reaching_from_aggregates`).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.suite import analysis
from grimgep.suite.report import UNKNOWN, cluster_sides, runs_in_rooms
from grimgep.training import columns as C
from grimgep.training import runs
from grimgep.training.ground_truth import TV_CLUSTER_THRESHOLD

#: The metrics columns of the reaching link (runs that log them; else estimated).
LEFT_OUT, LEFT_IN = C.LEFT_GOAL_OUTSIDE.name(), C.LEFT_GOAL_INSIDE.name()


@dataclasses.dataclass(frozen=True)
class ClusterRooms:
    """One epoch's clusters against the start room."""

    out: np.ndarray  # (K,) stored states outside the start room in each cluster (estimated: from the sample)
    size: np.ndarray  # (K,) stored states in each cluster
    known: np.ndarray  # (K,) bool: the cluster's rooms are known (always, when exact)
    exact: bool  # from room_counts (every candidate), not the composition sample

    @property
    def share(self) -> np.ndarray:
        """(K,) each cluster's share of its states outside the start room (0 where empty or unknown)."""
        return np.divide(self.out, self.size, out=np.zeros(len(self.size)), where=(self.size > 0) & self.known)

    @property
    def majority(self) -> np.ndarray:
        """(K,) bool: known clusters more than half of whose states lie outside."""
        return self.known & (self.size > 0) & (self.share > 0.5)


def cluster_rooms(rec: ClusterRecord, start_room: str) -> ClusterRooms | None:
    """The record's clusters against ``start_room`` (None: a line without rooms)."""
    if rec.rooms is None or start_room not in rec.rooms:
        return None
    s = rec.rooms.index(start_room)
    if rec.room_counts is not None:
        counts = np.asarray(rec.room_counts, float)  # (K, R)
        size = counts.sum(1)
        return ClusterRooms(size - counts[:, s], size, np.ones(len(size), bool), True)
    if rec.room_composition is None:
        return None
    comp = np.asarray(rec.room_composition, float)  # (K, R) shares of the sampled states
    size = np.asarray(rec.sizes, float)  # (K,)
    known = cluster_sides(comp, s) != UNKNOWN
    return ClusterRooms(np.where(known, size * (1.0 - comp[:, s]), 0.0), size, known, False)


@dataclasses.dataclass(frozen=True)
class ClusterLinks:
    """Links 2, 3 and 6 of one epoch (NaN where the epoch cannot say)."""

    held: float  # share of the out-of-room states in majority-outside clusters
    top: float  # the highest share outside of any known cluster
    majority: int  # clusters whose majority lies outside
    weighted: float  # sum_k P(k) out_k over the known clusters (P renormalised over them)
    clustered: float  # out-of-room share of the known clusters' states
    alp: dict[str, list[tuple[float, float]]]  # class -> (ALP, shuffled null) of its estimable clusters
    exact: bool


#: The ALP signal's classes of clusters, in the table's order.
ALP_CLASSES = ("tv", "start", "outside")


def cluster_links(rec: ClusterRecord, start_room: str) -> ClusterLinks | None:
    """Links 2, 3 and 6 of one ``clusters.jsonl`` record (None: no rooms in it)."""
    cr = cluster_rooms(rec, start_room)
    if cr is None:
        return None
    total_out = float(cr.out[cr.known].sum())
    probs = np.asarray(rec.probs, float)  # (K,) the bandit's, plus a diagnostic lean where one was set
    if rec.lean is not None:
        k, share = int(rec.lean[0]), float(rec.lean[1])
        probs = (1.0 - share) * probs
        probs[k] += share
    p_known = probs[cr.known].sum()
    states = float(cr.size[cr.known].sum())
    alp: dict[str, list[tuple[float, float]]] = {c: [] for c in ALP_CLASSES}
    if rec.alp_paper is not None and rec.alp_shuffled is not None and rec.history_lengths is not None:
        tv = np.asarray(rec.tv_on_fraction, float) >= TV_CLUSTER_THRESHOLD if rec.tv_on_fraction else None
        for k in np.flatnonzero(cr.known & (np.asarray(rec.history_lengths) >= 2)):
            cls = "tv" if tv is not None and tv[k] else ("outside" if cr.majority[k] else "start")
            alp[cls].append((float(rec.alp_paper[k]), float(rec.alp_shuffled[k])))
    return ClusterLinks(
        held=float(cr.out[cr.majority].sum() / total_out) if total_out > 0 else math.nan,
        top=float(cr.share[cr.known & (cr.size > 0)].max()) if (cr.known & (cr.size > 0)).any() else math.nan,
        majority=int(cr.majority.sum()),
        weighted=float(probs[cr.known] @ cr.share[cr.known] / p_known) if p_known > 0 else math.nan,
        clustered=total_out / states if states > 0 else math.nan,
        alp=alp,
        exact=cr.exact,
    )


def reaching_from_aggregates(left: np.ndarray, out: np.ndarray) -> tuple[float, float]:
    """(P(left | goal outside), P(left | goal inside)) estimated from per-epoch shares: ``left`` (E,),
    the epoch's episodes that left the start room, and ``out`` (E,), its goals outside it (each epoch
    the same number of episodes). P(left | inside) is the mean of ``left`` over the epochs with no
    goal outside; P(left | outside) is what the other epochs' departures leave once the inside goals
    take that rate: ``(sum left - P_in sum (1 - out)) / sum out``, clipped to [0, 1]. NaN where
    there are no epochs to say it."""
    ok = ~(np.isnan(left) | np.isnan(out))
    left, out = left[ok], out[ok]
    none_out = out == 0
    if not none_out.any():
        return math.nan, math.nan
    p_in = float(left[none_out].mean())
    if out.sum() == 0:
        return math.nan, p_in
    p_out = (left.sum() - p_in * (1.0 - out).sum()) / out.sum()
    return float(np.clip(p_out, 0.0, 1.0)), p_in


def pooled(share: np.ndarray, weight: np.ndarray) -> float:
    """Mean of the per-epoch ``share`` (E,) weighted by each epoch's ``weight`` (E,) (goals of that kind;
    NaN shares, epochs without one, carry no weight)."""
    ok = ~np.isnan(share) & ~np.isnan(weight) & (weight > 0)
    return float(share[ok] @ weight[ok] / weight[ok].sum()) if ok.any() else math.nan


@dataclasses.dataclass(frozen=True)
class ChainRow:
    """One run's links over one window of epochs (NaN: not logged, or nothing to measure)."""

    first: int
    last: int
    supply: float
    held: float
    top: float
    majority: float  # majority-outside clusters per epoch (mean)
    weighted: float
    ratio: float  # weighted / the clustered states' out-of-room share (means over the window)
    goals: float
    reach_out: float
    reach_in: float
    reach_estimated: bool
    alp: dict[str, tuple[float, float, int]]  # class -> (mean ALP, mean null, cluster-epochs)
    rooms: str  # 'exact', 'sample' or '-' (no clusters)


def window_mean(values: np.ndarray) -> float:
    return float(np.nanmean(values)) if len(values) and not np.all(np.isnan(values)) else math.nan


def chain_row(r: analysis.RunData, links: dict[int, ClusterLinks], start_room: str, first: int, last: int) -> ChainRow:
    """The links of run ``r`` over epochs ``first .. last`` (``links``: its records' links by epoch)."""
    keep = (r.epochs >= first) & (r.epochs <= last)
    col = lambda c: r.columns[c][keep] if c in r.columns else np.full(int(keep.sum()), np.nan)
    goal_in = col(C.GOAL_ROOM.name(room=start_room))
    out = 1.0 - goal_in
    if LEFT_OUT in r.columns:
        reach_out, reach_in, estimated = pooled(col(LEFT_OUT), out), pooled(col(LEFT_IN), goal_in), False
    else:
        (reach_out, reach_in), estimated = reaching_from_aggregates(col(C.EPISODES_LEFT.name()), out), True
    ls = [links[e] for e in r.epochs[keep] if e in links]
    arr = lambda f: np.array([getattr(x, f) for x in ls], float)
    alp = {}
    for c in ALP_CLASSES:
        pairs = [p for x in ls for p in x.alp[c]]
        alp[c] = (
            (float(np.mean([a for a, _ in pairs])), float(np.mean([n for _, n in pairs])), len(pairs))
            if pairs
            else (math.nan, math.nan, 0)
        )
    weighted, clustered = window_mean(arr("weighted")), window_mean(arr("clustered"))
    return ChainRow(
        first=first,
        last=last,
        supply=window_mean(col(C.STORED_OUTSIDE.name())),
        held=window_mean(arr("held")),
        top=window_mean(arr("top")),
        majority=window_mean(arr("majority")),
        weighted=weighted,
        ratio=weighted / clustered if clustered > 0 else math.nan,
        goals=window_mean(out),
        reach_out=reach_out,
        reach_in=reach_in,
        reach_estimated=estimated,
        alp=alp,
        rooms=("exact" if all(x.exact for x in ls) else "sample") if ls else "-",
    )


def run_links(r: analysis.RunData, start_room: str) -> dict[int, ClusterLinks]:
    """Links 2, 3 and 6 of each epoch of ``r``'s ``clusters.jsonl`` (empty: not a GRIM run)."""
    path = r.path / runs.CLUSTERS
    if not runs.has_log(path):
        return {}
    out = {}
    for rec in runs.read_cluster_records(path)[0]:
        x = cluster_links(rec, start_room)
        if x is not None:
            out[rec.epoch] = x
    return out


def windows(last_epoch: int, window: int) -> list[tuple[int, int]]:
    """Epochs 1 .. ``last_epoch`` cut into windows of ``window`` epochs (the last one may be shorter)."""
    return [(a, min(a + window - 1, last_epoch)) for a in range(1, last_epoch + 1, window)]


def fmt(x: float, d: int = 3) -> str:
    return "-" if math.isnan(x) else f"{x:.{d}f}"


def alp_cell(v: tuple[float, float, int]) -> str:
    """'ALP / null (n)': the mean ALP of a class of clusters against its shuffled null, n cluster-epochs."""
    a, n, count = v
    return "-" if not count else f"{a:.3f} / {n:.3f} ({count})"


HEADER = (
    "| method | seed | epochs | 1 supply | 2 held | 2 top | majority-outside clusters | 3 weighted | 3 ratio "
    "| 4 goals | 5 P(leave \\| goal out) | 5 P(leave \\| goal in) | 6 ALP / null: TV | start room | outside | rooms |"
)


def row_line(key: str, seed: int, c: ChainRow) -> str:
    est = "≈" if c.reach_estimated and not math.isnan(c.reach_out) else ""
    cells = [
        f"{c.first}-{c.last}",
        fmt(c.supply, 4),
        fmt(c.held),
        fmt(c.top),
        fmt(c.majority, 2),
        fmt(c.weighted, 4),
        fmt(c.ratio, 2),
        fmt(c.goals),
        est + fmt(c.reach_out),
        est + fmt(c.reach_in),
        *[alp_cell(c.alp[k]) for k in ALP_CLASSES],
        c.rooms,
    ]
    return f"| {key} | {seed} | " + " | ".join(cells) + " |"


def chain(paths: list[pathlib.Path], window: int, start_room: str | None = None) -> str:
    """The chain's table for every run under ``paths``, per window of ``window`` epochs, as Markdown:
    per run, then the means over each method's seeds."""
    if window <= 0:
        raise ValueError(f"--window must be > 0, got {window}")
    notes: list[str] = []
    groups, start_room = runs_in_rooms(paths, start_room, notes)
    lines = [
        f"Runs under {', '.join(map(str, paths))}; start room `{start_room}`; windows of {window} epochs. "
        "Links: 1 stored states outside the start room; 2 the share of them in clusters whose majority is "
        "outside (held), the highest share outside of any cluster (top); 3 the bandit-weighted out-of-room "
        "share of the clusters and its ratio to the clustered states' (1: no lean); 4 goals outside; "
        "5 an episode leaving the start room given its goal's room (≈: estimated from the epochs' "
        "aggregates, for runs that did not log it); 6 mean ALP / mean shuffled-history null (cluster-epochs) of the "
        "estimable TV, start-room and outside clusters. Rooms of clusters: exact (every candidate) or "
        "from the 2,000-state composition sample (clusters of unknown room left out).",
        "",
        HEADER,
        "|---|---:|---|" + "---:|" * 13 + "---|",
    ]
    per_method: dict = {}
    for m, rs in groups.items():
        for r in rs:
            links = run_links(r, start_room)
            rows = [chain_row(r, links, start_room, a, b) for a, b in windows(int(r.epochs.max()), window)]
            per_method.setdefault(m, []).append(rows)
            lines += [row_line(m.row_key, r.cfg.seed, c) for c in rows]
    lines += ["", "Means over each method's seeds (each window):", "", HEADER.replace("| seed ", "| seeds "),
              "|---|---:|---|" + "---:|" * 13 + "---|"]  # fmt: skip
    for m, runs_rows in per_method.items():
        for w in range(min(len(rows) for rows in runs_rows)):
            lines.append(row_line(m.row_key, len(runs_rows), mean_row([rows[w] for rows in runs_rows])))
    if notes:
        lines += ["", "Skipped or cut (a run still training):", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def mean_row(rows: list[ChainRow]) -> ChainRow:
    """The seeds' mean of each link (NaN-aware); ALP signals pooled over the seeds' cluster-epochs."""
    m = lambda f: window_mean(np.array([getattr(c, f) for c in rows], float))
    alp = {}
    for k in ALP_CLASSES:
        n = sum(c.alp[k][2] for c in rows)
        alp[k] = (
            (sum(c.alp[k][0] * c.alp[k][2] for c in rows if c.alp[k][2]) / n,
             sum(c.alp[k][1] * c.alp[k][2] for c in rows if c.alp[k][2]) / n, n)
            if n else (math.nan, math.nan, 0)
        )  # fmt: skip
    return ChainRow(
        first=rows[0].first,
        last=rows[0].last,
        supply=m("supply"),
        held=m("held"),
        top=m("top"),
        majority=m("majority"),
        weighted=m("weighted"),
        ratio=m("ratio"),
        goals=m("goals"),
        reach_out=m("reach_out"),
        reach_in=m("reach_in"),
        reach_estimated=any(c.reach_estimated for c in rows),
        alp=alp,
        rooms="/".join(sorted({c.rooms for c in rows})),
    )


__all__ = [
    "ChainRow",
    "ClusterLinks",
    "ClusterRooms",
    "chain",
    "cluster_links",
    "cluster_rooms",
    "reaching_from_aggregates",
]
