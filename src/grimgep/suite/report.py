"""The paper's statements, checked on a sweep's run folders: ``grimgep report``.

    grimgep report SWEEP [--start-room ROOM] [--room ROOM ...] [--last 20] [--out DOCS]

Reads run folders only (``metrics.csv``, ``config.json``; a sweep still running is read as far as
it is complete, and what was skipped is said). For each method, mean ± std over seeds and the
two-sided Welch p against its reference (GRIM-X against X; GRIM-UNI-X and the fair start against GRIM-X), of:

* the share of goals showing the active TV, over all epochs and over the last ``--last`` epochs
  (the paper: the TV share falls);
* the share of goals whose state lies outside the start room (``goal_room_*`` columns, runs
  from 0.4.1 on), same windows (the paper: ALP moves exploration out of the start room), and,
  for each ``--room``, the share of goals in that room (in 2D the TV room is outside the start
  room too, so the Object room's share is the one that says whether goals went where there is
  something to learn);
* test performance on each test set at the last epoch every run evaluated, the mean of its last
  ``--recent`` evaluations (one evaluation of 20 test goals is noisy: in `horizon-3d`'s runs the
  F1 of consecutive evaluations differs by up to 0.17), and the best over its evaluations (the
  paper: performance rises), with the interquartile mean and its 95% stratified-bootstrap
  interval at the last epoch (:func:`grimgep.suite.analysis.stratified_bootstrap_ci`);
* the clusters' TV isolation and room purity (GRIM runs; means over epochs);
* where the agent went, when the runs logged it (runs from 0.4.2 on): the shares of stored states
  and of stored episodes outside the start room at the table epoch.

Then the same per seed, and per run the finer measures of the first test set (score by goal
room, the test episodes ending in their goal's room, distance and heading error) beside where
the agent went; per GRIM run, its clusters of states outside the start room (``clusters.jsonl``):
in how many epochs one exists, whether it is still there the epoch after, and whether the next
epoch drew one of its goals while its ALP could not be estimated (the fair start's premise).
``--out`` writes ``statements.md`` there (refusing to replace it unless
``--overwrite``); the text is always printed.

``--start-room``: the room every episode starts in; default from the env: ``tv_room`` for
Explore3D (the agent starts at (3.0, 4.2), in the TV room), ``start`` for PlaygroundRGB.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.suite import analysis
from grimgep.training import columns as C
from grimgep.training import runs

#: The room a run's episodes start in, by the env id's name (``grimgep/Explore3D-v1`` -> Explore3D).
START_ROOMS = {"Explore3D": "tv_room", "PlaygroundRGB": "start"}


def start_room_of(env_id: str) -> str | None:
    name = env_id.split("/")[-1].split("-")[0]
    return START_ROOMS.get(name)


def window_mean(values: np.ndarray, epochs: np.ndarray, last: int | None) -> float:
    """Mean of ``values (E,)`` over all epochs, or the last ``last`` logged ones (epochs sorted)."""
    keep = np.ones(len(epochs), bool) if last is None else epochs > epochs.max() - last
    kept = values[keep]
    return math.nan if np.all(np.isnan(kept)) else float(np.nanmean(kept))  # all NaN: a measure not logged


def room_share(r: analysis.RunData, room: str, option: str = "--start-room") -> np.ndarray:
    """(E,) share of each epoch's goals whose state lies in ``room``; NaN for a probe run that logged
    no goal rooms (a run from before the probe logged them: `horizon-probe`'s, at `704cae7`)."""
    col = C.GOAL_ROOM.name(room=room)
    rooms = sorted(C.GOAL_ROOM.parts(c)["room"] for c in C.GOAL_ROOM.of(r.columns))
    if r.method.probe and not rooms:
        return np.full(len(r.epochs), np.nan)
    if col not in r.columns:
        raise ValueError(
            f"{r.path} logs no {col} (its rooms: {rooms or 'none; runs before 0.4.1'}); give {option} one of them"
        )
    return r.column(col)


def outside_share(r: analysis.RunData, start_room: str) -> np.ndarray:
    """(E,) share of each epoch's goals whose state lies outside ``start_room``."""
    return 1.0 - room_share(r, start_room)


def outside_clusters(groups: dict, start_room: str) -> list[str]:
    """Per GRIM run (``clusters.jsonl``): the epochs with a cluster most of whose logged states lie
    outside ``start_room``, those clusters' sizes and bandit probabilities, how many of those epochs
    the next epoch has such a cluster too, and of those clusters whose ALP could not be estimated
    yet (fewer than two epochs of history), how many got one of the next epoch's exploration goals;
    beside them, the clusters of unknown room (none of their states in the composition sample)."""
    return room_clusters(groups, start_room, outside=True)


#: A cluster's side of a room, from the states of the logger's composition sample that it holds
#: (:func:`cluster_sides`): more than half of them outside the room, more than half in it, exactly
#: half, or none of its states in the sample (its row of ``room_composition`` is all zeros).
OUTSIDE, INSIDE, TIED, UNKNOWN = 1, 0, 2, -1


def cluster_sides(room_composition: np.ndarray, room: int) -> np.ndarray:
    """(K,) side of each cluster against room index ``room``: :data:`OUTSIDE`, :data:`INSIDE`,
    :data:`TIED` or :data:`UNKNOWN`. ``room_composition`` (K, R): each cluster's share of its sampled
    states in each room, a row of zeros for a cluster with no sampled state. Such a cluster is of
    unknown room, never outside: its share in ``room`` is 0 only because nothing of it was seen."""
    comp = np.asarray(room_composition, float)  # (K, R)
    inside = comp[:, room]  # (K,)
    seen = comp.sum(1) > 0  # (K,)
    side = np.where(inside > 0.5, INSIDE, np.where(inside < 0.5, OUTSIDE, TIED))
    return np.where(seen, side, UNKNOWN)


@dataclasses.dataclass
class RoomClusters:
    """One GRIM run's clusters most of whose logged states lie in (or outside) a room, over its epochs."""

    records: int  # clusters.jsonl lines read
    epochs: list[int] = dataclasses.field(default_factory=list)  # the epochs with such a cluster
    sizes: list[int] = dataclasses.field(default_factory=list)  # their sizes, every epoch's
    probs: list[float] = dataclasses.field(default_factory=list)  # their bandit probabilities
    mass: list[float] = dataclasses.field(default_factory=list)  # per epoch: their summed probability
    k_share: list[float] = dataclasses.field(default_factory=list)  # per epoch: their share of the clusters
    n_share: list[float] = dataclasses.field(default_factory=list)  # per epoch: their share of the states
    unknown: list[int] = dataclasses.field(default_factory=list)  # per epoch: clusters of unknown room
    unknown_sizes: list[int] = dataclasses.field(default_factory=list)  # their sizes, every epoch's
    unestimated: int = 0  # such clusters whose ALP is not estimable yet (history < 2 epochs), with a next epoch
    unestimated_drawn: int = 0  # of those, the ones among the next epoch's exploration goals
    unknown_unestimated: int = 0  # the same two counts for the clusters of unknown room
    unknown_drawn: int = 0

    @property
    def kept(self) -> int:
        """The epochs whose next epoch has such a cluster too."""
        with_one = set(self.epochs)
        return sum(e + 1 in with_one for e in self.epochs)


def room_cluster_counts(records: list[ClusterRecord], room: str, outside: bool = False) -> RoomClusters:
    """:class:`RoomClusters` of a run's ``clusters.jsonl`` records (lines without ground truth skipped).
    A cluster counts when :func:`cluster_sides` puts it :data:`OUTSIDE` (``outside``) or :data:`INSIDE`
    the room; clusters of :data:`UNKNOWN` room are counted apart, tied ones in neither."""
    c = RoomClusters(records=len(records))
    after = {rec.epoch - 1: rec for rec in records}  # the record of the epoch after each epoch
    for rec in records:
        if rec.room_composition is None:
            continue
        side = cluster_sides(rec.room_composition, rec.rooms.index(room))  # (K,)
        sizes = np.asarray(rec.sizes, float)  # (K,)
        out = np.flatnonzero(side == (OUTSIDE if outside else INSIDE))
        unknown = side == UNKNOWN
        c.mass.append(float(np.sum(np.asarray(rec.probs, float)[out])))
        c.k_share.append(len(out) / len(side))
        c.n_share.append(float(np.sum(sizes[out]) / max(np.sum(sizes), 1)))
        c.unknown.append(int(unknown.sum()))
        c.unknown_sizes += [rec.sizes[k] for k in np.flatnonzero(unknown)]
        if len(out):
            c.epochs.append(rec.epoch)
            c.sizes += [rec.sizes[k] for k in out]
            c.probs += [rec.probs[k] for k in out]
        nxt = after.get(rec.epoch)
        if rec.history_lengths is not None and nxt is not None and nxt.exploration_clusters is not None:
            # the next epoch's goals were drawn among this epoch's clusters (its indices)
            unestimated = [k for k in out if rec.history_lengths[k] < 2]
            c.unestimated += len(unestimated)
            c.unestimated_drawn += int(np.isin(unestimated, nxt.exploration_clusters).sum())
            unknown_new = [k for k in np.flatnonzero(unknown) if rec.history_lengths[k] < 2]
            c.unknown_unestimated += len(unknown_new)
            c.unknown_drawn += int(np.isin(unknown_new, nxt.exploration_clusters).sum())
    return c


def room_clusters(groups: dict, room: str, outside: bool = False) -> list[str]:
    """Per GRIM run (``clusters.jsonl``): the epochs with a cluster most of whose logged states lie
    in ``room`` (``outside``: outside it), those clusters' sizes and bandit probabilities; outside,
    also the epochs whose next epoch has one too and how many of the not-yet-estimable ones the
    next epoch drew; in a room, the means over epochs of the bandit's probability summed over
    those clusters, of their share of the clusters (what a uniform cluster choice would give them)
    and of their share of the clustered states (0 in an epoch with none). Both end with the
    clusters of unknown room: the epochs with one, their sizes, and how many of the not-yet-estimable
    ones the next epoch drew."""
    lines = []
    for m, rs in groups.items():
        for r in rs:
            path = r.path / runs.CLUSTERS
            if not runs.has_log(path):
                continue
            c = room_cluster_counts(runs.read_cluster_records(path)[0], room, outside)
            if not lines:
                lines += [
                    "",
                    f"GRIM runs: clusters most of whose logged states lie {'outside' if outside else 'in'} `{room}` "
                    "(clusters.jsonl); a cluster none of whose states is in the composition sample is of unknown "
                    "room, counted in the last three columns only:",
                    "",
                    "| method | seed | epochs with one | first | their sizes (states) | their bandit probability |"
                    + (
                        " epochs whose next has one | ALP not estimable: drawn the next epoch |"
                        if outside
                        else " summed probability (mean) | share of clusters (mean) | share of states (mean) |"
                    )
                    + " unknown room: epochs with one | their sizes (states) |"
                    + " ALP not estimable: drawn the next epoch |",
                    "|---|---:|---:|---:|---|---|" + ("---:|---:|" if outside else "---:|---:|---:|") + "---:|" * 3,
                ]
            span = lambda v, d: f"{min(v):.{d}f} to {max(v):.{d}f}" if v else "-"
            of = lambda a, b: f"{a} of {b}" if b else "-"
            mean = lambda v: f"{np.mean(v):.3f}" if v else "-"
            lines.append(
                f"| {m.row_key} | {r.cfg.seed} | {len(c.epochs)} of {c.records} | {c.epochs[0] if c.epochs else '-'} "
                f"| {span(c.sizes, 0)} | {span(c.probs, 3)} |"
                + (
                    f" {c.kept} | {of(c.unestimated_drawn, c.unestimated)} |"
                    if outside
                    else f" {mean(c.mass)} | {mean(c.k_share)} | {mean(c.n_share)} |"
                )
                + f" {sum(n > 0 for n in c.unknown)} | {span(c.unknown_sizes, 0)} |"
                + f" {of(c.unknown_drawn, c.unknown_unestimated)} |"
            )
    return lines


def fmt(x: np.ndarray, digits: int = 3) -> str:
    x = np.asarray(x, float)
    if np.all(np.isnan(x)):
        return "-"
    if len(x) < 2:  # one seed: no spread
        return f"{np.nanmean(x):.{digits}f}"
    return f"{np.nanmean(x):.{digits}f} ± {float(np.std(x, ddof=1)):.{digits}f}"


def fmt_p(p: float) -> str:
    return "" if math.isnan(p) else (f"{p:.2g}" + (" *" if p < 0.05 else ""))


def run_measures(
    r: analysis.RunData, epoch: int, start_room: str, last: int, rooms: tuple[str, ...], recent: int = 10
) -> dict:
    """One run's measures of the report (the keys of :func:`measure_names`), at the table ``epoch``."""
    tv = r.column(analysis.tv_column(r.columns))
    out = outside_share(r, start_room)
    at = np.nonzero(r.epochs == epoch)[0][0]
    upto = r.epochs <= epoch
    row: dict = {"seed": r.cfg.seed, "epochs": int(r.epochs.max()), "wall": float(r.column("wall_time")[-1])}
    for ts in r.test_sets:
        curve = r.column(analysis.perf_column(ts))
        row[f"perf_{ts}"], row[f"best_{ts}"] = float(curve[at]), float(np.nanmax(curve[upto]))
        evaluated = curve[upto][~np.isnan(curve[upto])]  # (n_evaluations,) up to the table epoch
        row[f"recent_{ts}"] = float(evaluated[-recent:].mean())
    for room in rooms:
        share = room_share(r, room, "--room")
        row[f"in_{room}_all"] = window_mean(share[upto], r.epochs[upto], None)
        row[f"in_{room}_last"] = window_mean(share[upto], r.epochs[upto], last)
    for k, series in (("tv", tv), ("out", out)):  # over all epochs up to the table's, and the last `last`
        row[f"{k}_all"] = window_mean(series[upto], r.epochs[upto], None)
        row[f"{k}_last"] = window_mean(series[upto], r.epochs[upto], last)
    for k, c in (("iso", "grim_tv_isolation"), ("purity", "grim_room_purity")):
        row[k] = float(np.nanmean(r.columns[c])) if c in r.columns else math.nan
    for k in (C.STORED_OUTSIDE.name(), C.STORED_EPISODES_LEFT.name()):
        row[k] = float(r.columns[k][at]) if k in r.columns else math.nan
    return row


def measure_names(
    sets, epoch: int, last: int, start_room: str, rooms: tuple[str, ...], recent: int = 10
) -> list[tuple[str, str]]:
    """(key, what it is) of every measure of the summary table, in its order."""
    return [
        *[(f"perf_{ts}", f"performance ({ts}), epoch {epoch}") for ts in sets],
        *[(f"recent_{ts}", f"performance ({ts}), the last {recent} evaluations' mean to epoch {epoch}") for ts in sets],
        *[(f"best_{ts}", f"best performance ({ts}) over the evaluations") for ts in sets],
        ("tv_all", f"goals with the active TV, epochs 1-{epoch}"),
        ("tv_last", f"goals with the active TV, last {last} epochs"),
        ("out_all", f"goals outside the start room ({start_room}), epochs 1-{epoch}"),
        ("out_last", f"goals outside the start room, last {last} epochs"),
        *[(f"in_{room}_all", f"goals in the {room} room, epochs 1-{epoch}") for room in rooms],
        *[(f"in_{room}_last", f"goals in the {room} room, last {last} epochs") for room in rooms],
        ("stored_outside_start", f"stored states outside the start room, epoch {epoch}"),
        ("stored_episodes_left_start", f"stored episodes that left the start room, epoch {epoch}"),
        ("iso", "TV isolation of the clusters (mean over epochs)"),
        ("purity", "room purity of the clusters (mean over epochs)"),
    ]


def seeds_label(n: int) -> str:
    """'1 seed', '4 seeds': a method's number of runs, as the table headers give it."""
    return f"{n} seed" if n == 1 else f"{n} seeds"


def summary_lines(per_run: dict, keys: list[tuple[str, str]]) -> list[str]:
    """The table of every measure: mean ± std per method, Welch p against the method's reference, and
    against its unwrapped sampler too where that is not its reference (GRIM-UNI, the fair start)."""
    lines = [
        "| measure | " + " | ".join(f"{m.label} ({seeds_label(len(per_run[m]))})" for m in per_run) + " |",
        "|---|" + "---:|" * len(per_run),
    ]
    for k, name in keys:
        cols = {m: np.array([row[k] for row in rows]) for m, rows in per_run.items()}
        if all(np.all(np.isnan(x)) for x in cols.values()):
            continue  # a measure these runs did not log
        cells = []
        for m, x in cols.items():
            cell = fmt(x)
            ps = []
            for ref in dict.fromkeys([m.reference, m.baseline]):  # the baseline once, if not the reference
                if ref in per_run and cell != "-":
                    p = float(analysis.welch_p(x[:, None], cols[ref][:, None])[0])
                    against = "" if ref == m.reference else f" against {ref.label}"
                    ps += [] if math.isnan(p) else [f"p {fmt_p(p)}{against}"]
            cells.append(cell + (f" ({'; '.join(ps)})" if ps else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def iqm_lines(per_run: dict, sets, epoch: int) -> list[str]:
    lines = []
    for ts in sets:
        lines += [
            "",
            f"Interquartile mean of the performance ({ts}) at epoch {epoch}, 95% stratified-bootstrap interval "
            "(2,000 repetitions, generator seeded 0):",
            "",
        ]
        for m, rows in per_run.items():
            x = np.array([row[f"perf_{ts}"] for row in rows])
            lo, hi = analysis.stratified_bootstrap_ci(x, np.random.default_rng(0))
            lines.append(f"- {m.label}: IQM {float(analysis.iqm(x)):.3f} [{lo:.3f}, {hi:.3f}]")
    return lines


def per_seed_lines(per_run: dict, sets) -> list[str]:
    extra = "".join(f" | perf ({ts}) | recent ({ts}) | best ({ts})" for ts in sets[1:])
    perf = [k for ts in sets for k in (f"perf_{ts}", f"recent_{ts}", f"best_{ts}")]
    cols = ["tv_all", "tv_last", "out_all", "out_last", *perf]
    lines = [
        "",
        f"| method | seed | epochs | TV, all | TV, last | outside start room, all | last | perf | recent | best{extra} "
        "| TV isolation | room purity | wall time (s) |",
        "|---|---:|---:|" + "---:|" * (len(cols) + 3),
    ]
    for m, rows in per_run.items():
        for row in rows:
            v = [f"{row[k]:.3f}" if not math.isnan(row[k]) else "-" for k in (*cols, "iso", "purity")]
            cells = " | ".join(v)
            lines.append(f"| {m.row_key} | {row['seed']} | {row['epochs']} | {cells} | {row['wall']:.0f} |")
    return lines


def per_seed_measure_lines(groups: dict, epoch: int, test_set: str) -> list[str]:
    """Per run at ``epoch``: the finer measures of ``test_set`` (score by goal room, where its test
    episodes ended, distance and heading error) and where the agent went, the columns of
    :func:`grimgep.suite.analysis.measure_columns` (`grimgep table`'s second part, there over seeds)."""
    columns = analysis.measure_columns(groups, test_set)
    if not columns:
        return []
    rows = analysis.measure_rows(groups, epoch, columns)
    lines = [
        "",
        f"Per run at epoch {epoch}: the finer measures of the test set `{test_set}` and where the agent went "
        "(`grimgep table` gives them over seeds):",
        "",
        "| method | seed | " + " | ".join(c.removeprefix(f"eval_{test_set}_") for c in columns) + " |",
        "|---|---:|" + "---:|" * len(columns),
    ]
    for row in rows:
        for i, r in enumerate(groups[row.method]):  # the seeds in measure_rows' order
            v = [f"{row.values[c][i]:.{analysis.measure_digits(c)}f}" for c in columns]
            lines.append(f"| {row.method.row_key} | {r.cfg.seed} | " + " | ".join(v) + " |")
    return lines


def runs_in_rooms(paths, start_room: str | None, notes: list[str]) -> tuple[dict, str]:
    """The runs under ``paths`` by method, and the room their episodes start in (``start_room``, else the
    env's: :data:`START_ROOMS`); what a reader of their rooms starts from (the report, the chain)."""
    groups = analysis.group_by_method(analysis.find_runs(paths, notes))
    first = next(iter(groups.values()))[0]
    start_room = start_room or start_room_of(first.cfg.env_id)
    if start_room is None:
        raise ValueError(f"no start room known for {first.cfg.env_id}; give --start-room")
    return groups, start_room


def report(
    paths: list[pathlib.Path], start_room: str | None, last: int, rooms: tuple[str, ...] = (), recent: int = 10
) -> str:
    """The statements' measures of the runs under ``paths`` (module docstring), as Markdown."""
    if last <= 0:
        raise ValueError(f"--last must be > 0, got {last}")
    if recent <= 0:
        raise ValueError(f"--recent must be > 0, got {recent}")
    notes: list[str] = []
    groups, start_room = runs_in_rooms(paths, start_room, notes)
    first = next(iter(groups.values()))[0]
    epoch = analysis.table_epoch(groups)
    sets = first.test_sets  # every test set, the table's (the first) included
    per_run = {m: [run_measures(r, epoch, start_room, last, rooms, recent) for r in rs] for m, rs in groups.items()}
    lines = [
        f"Runs: {sum(len(v) for v in per_run.values())} under {', '.join(map(str, paths))}; table epoch {epoch}; "
        f"start room `{start_room}`. mean ± std over seeds (ddof=1); p: two-sided Welch test against the "
        "method's reference (GRIM-X against X; GRIM-UNI-X and the fair start against GRIM-X); * p < 0.05.",
        "",
        *summary_lines(per_run, measure_names(sets, epoch, last, start_room, rooms, recent)),
        *iqm_lines(per_run, sets, epoch),
        *per_seed_lines(per_run, sets),
        *per_seed_measure_lines(groups, epoch, sets[0]),
        *outside_clusters(groups, start_room),
    ]
    for room in rooms:
        lines += room_clusters(groups, room)
    if notes:
        lines += ["", "Skipped or cut (a sweep still running):", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"
