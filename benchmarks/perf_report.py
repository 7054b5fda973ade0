"""The paper's statements, checked on a performance sweep's run folders (issue 21's `perf-2d` / `perf-3d`).

    python benchmarks/perf_report.py SWEEP [--start-room ROOM] [--room ROOM ...] [--last 20] [--out DOCS]

Reads run folders only (``metrics.csv``, ``config.json``; a sweep still running is read as far as
it is complete, and what was skipped is said). For each method, mean ± std over seeds and the
two-sided Welch p against its reference (GRIM-X against X), of:

* the share of goals showing the active TV, over all epochs and over the last ``--last`` epochs
  (the paper: the TV share falls);
* the share of goals whose state lies outside the start room (``goal_room_*`` columns, runs
  from 0.4.1 on), same windows (the paper: ALP moves exploration out of the start room), and,
  for each ``--room``, the share of goals in that room (in 2D the TV room is outside the start
  room too, so the Object room's share is the one that says whether goals went where there is
  something to learn);
* test performance on each test set at the last epoch every run evaluated, and the best over
  its evaluations (the paper: performance rises), with the interquartile mean and its 95% stratified-bootstrap
  interval at the last epoch (:func:`grimgep.suite.analysis.stratified_bootstrap_ci`);
* the clusters' TV isolation and room purity (GRIM runs; means over epochs).

Then the same per seed. ``--out`` writes ``statements.md`` there (refusing to replace it unless
``--overwrite``); the text is always printed.

``--start-room``: the room every episode starts in; default from the env: ``tv_room`` for
Explore3D (the agent starts at (3.0, 4.2), in the TV room), ``start`` for PlaygroundRGB.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

from grimgep.suite import analysis
from grimgep.training import runs

#: The room a run's episodes start in, by the env id's name (``grimgep/Explore3D-v1`` -> Explore3D).
START_ROOMS = {"Explore3D": "tv_room", "PlaygroundRGB": "start"}


def start_room_of(env_id: str) -> str | None:
    name = env_id.split("/")[-1].split("-")[0]
    return START_ROOMS.get(name)


def window_mean(values: np.ndarray, epochs: np.ndarray, last: int | None) -> float:
    """Mean of ``values (E,)`` over all epochs, or the last ``last`` logged ones (epochs sorted)."""
    keep = np.ones(len(epochs), bool) if last is None else epochs > epochs.max() - last
    return float(np.nanmean(values[keep]))


def room_share(r: analysis.RunData, room: str, option: str = "--start-room") -> np.ndarray:
    """(E,) share of each epoch's goals whose state lies in ``room``."""
    col = f"goal_room_{room}"
    rooms = sorted(c[len("goal_room_") :] for c in r.columns if c.startswith("goal_room_"))
    if col not in r.columns:
        raise SystemExit(
            f"perf_report: {r.path} logs no {col} (its rooms: {rooms or 'none; runs before 0.4.1'}); "
            f"give {option} one of them"
        )
    return r.column(col)


def outside_share(r: analysis.RunData, start_room: str) -> np.ndarray:
    """(E,) share of each epoch's goals whose state lies outside ``start_room``."""
    return 1.0 - room_share(r, start_room)


def outside_clusters(groups: dict, start_room: str) -> list[str]:
    """Per GRIM run (``clusters.jsonl``): the epochs with a cluster most of whose logged states lie
    outside ``start_room``, those clusters' sizes and bandit probabilities."""
    return room_clusters(groups, start_room, outside=True)


def room_clusters(groups: dict, room: str, outside: bool = False) -> list[str]:
    """Per GRIM run (``clusters.jsonl``): the epochs with a cluster most of whose logged states lie
    in ``room`` (``outside``: outside it), those clusters' sizes and bandit probabilities; for a
    room (not ``outside``), also the means over epochs of the bandit's probability summed over
    those clusters, of their share of the clusters (what a uniform cluster choice would give them)
    and of their share of the clustered states (0 in an epoch with none)."""
    lines = []
    for m, rs in groups.items():
        for r in rs:
            path = r.path / runs.CLUSTERS
            if not path.exists():
                continue
            records, _ = runs.read_complete_jsonl(path)
            epochs, sizes, probs = [], [], []
            mass, k_share, n_share = [], [], []  # per epoch: summed probability, share of clusters, of states
            for rec in records:
                if "room_composition" not in rec:
                    continue
                inside = np.asarray(rec["room_composition"], float)[:, rec["rooms"].index(room)]  # (K,)
                out = np.flatnonzero(inside < 0.5 if outside else inside > 0.5)
                mass.append(float(np.sum(np.asarray(rec["probs"], float)[out])))
                k_share.append(len(out) / len(inside))
                n_share.append(float(np.sum(np.asarray(rec["sizes"], float)[out]) / max(np.sum(rec["sizes"]), 1)))
                if len(out):
                    epochs.append(rec["epoch"])
                    sizes += [rec["sizes"][k] for k in out]
                    probs += [rec["probs"][k] for k in out]
            if not lines:
                lines += [
                    "",
                    f"GRIM runs: clusters most of whose logged states lie {'outside' if outside else 'in'} `{room}` "
                    "(clusters.jsonl):",
                    "",
                    "| method | seed | epochs with one | first | their sizes (states) | their bandit probability |"
                    + (
                        ""
                        if outside
                        else " summed probability (mean) | share of clusters (mean) | share of states (mean) |"
                    ),
                    "|---|---:|---:|---:|---|---|" + ("" if outside else "---:|---:|---:|"),
                ]
            span = lambda v, d: f"{min(v):.{d}f} to {max(v):.{d}f}" if v else "-"
            lines.append(
                f"| {m.key} | {r.cfg.seed} | {len(epochs)} of {len(records)} | {epochs[0] if epochs else '-'} "
                f"| {span(sizes, 0)} | {span(probs, 3)} |"
                + ("" if outside else f" {np.mean(mass):.3f} | {np.mean(k_share):.3f} | {np.mean(n_share):.3f} |")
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


def report(paths: list[pathlib.Path], start_room: str | None, last: int, rooms: tuple[str, ...] = ()) -> str:
    notes: list[str] = []
    groups = analysis.group_by_method(analysis.find_runs(paths, notes))
    first = next(iter(groups.values()))[0]
    start_room = start_room or start_room_of(first.cfg.env_id)
    if start_room is None:
        raise SystemExit(f"perf_report: no start room known for {first.cfg.env_id}; give --start-room")
    epoch = analysis.table_epoch(groups)
    sets = first.test_sets  # every test set, the table's (the first) included
    perf_keys = [(f"perf_{ts}", f"best_{ts}") for ts in sets]  # per set: (at the table epoch, best up to it)

    per_run: dict = {}  # method -> list of dicts, seed order
    for m, rs in groups.items():
        rows = []
        for r in rs:
            tv = r.column(analysis.tv_column(r.columns))
            out = outside_share(r, start_room)
            at = np.nonzero(r.epochs == epoch)[0][0]
            upto = r.epochs <= epoch
            perf = {}
            for ts, (k_perf, k_best) in zip(sets, perf_keys):
                curve = r.column(analysis.perf_column(ts))
                perf[k_perf], perf[k_best] = float(curve[at]), float(np.nanmax(curve[upto]))
            shares = {}
            for room in rooms:
                share = room_share(r, room, "--room")
                shares[f"in_{room}_all"] = window_mean(share[upto], r.epochs[upto], None)
                shares[f"in_{room}_last"] = window_mean(share[upto], r.epochs[upto], last)
            rows.append(
                {
                    **perf,
                    **shares,
                    "seed": r.cfg.seed,
                    "epochs": int(r.epochs.max()),
                    "tv_all": window_mean(tv[upto], r.epochs[upto], None),
                    "tv_last": window_mean(tv[upto], r.epochs[upto], last),
                    "out_all": window_mean(out[upto], r.epochs[upto], None),
                    "out_last": window_mean(out[upto], r.epochs[upto], last),
                    "iso": float(np.nanmean(r.columns["grim_tv_isolation"]))
                    if "grim_tv_isolation" in r.columns
                    else math.nan,
                    "purity": float(np.nanmean(r.columns["grim_room_purity"]))
                    if "grim_room_purity" in r.columns
                    else math.nan,
                    "wall": float(r.column("wall_time")[-1]),
                }
            )
        per_run[m] = rows

    def col(m, k):
        return np.array([row[k] for row in per_run[m]])

    keys = [
        *[(k, f"performance ({ts}), epoch {epoch}") for ts, (k, _) in zip(sets, perf_keys)],
        *[(k, f"best performance ({ts}) over the evaluations") for ts, (_, k) in zip(sets, perf_keys)],
        ("tv_all", f"goals with the active TV, epochs 1-{epoch}"),
        ("tv_last", f"goals with the active TV, last {last} epochs"),
        ("out_all", f"goals outside the start room ({start_room}), epochs 1-{epoch}"),
        ("out_last", f"goals outside the start room, last {last} epochs"),
        *[(f"in_{room}_all", f"goals in the {room} room, epochs 1-{epoch}") for room in rooms],
        *[(f"in_{room}_last", f"goals in the {room} room, last {last} epochs") for room in rooms],
        ("iso", "TV isolation of the clusters (mean over epochs)"),
        ("purity", "room purity of the clusters (mean over epochs)"),
    ]
    lines = [
        f"Runs: {sum(len(v) for v in per_run.values())} under {', '.join(map(str, paths))}; table epoch {epoch}; "
        f"start room `{start_room}`. mean ± std over seeds (ddof=1); p: two-sided Welch test against the "
        "method's reference (GRIM-X against X); * p < 0.05.",
        "",
        "| measure | " + " | ".join(f"{m.label} ({len(per_run[m])} seeds)" for m in per_run) + " |",
        "|---|" + "---:|" * len(per_run),
    ]
    for k, name in keys:
        cells = []
        for m in per_run:
            x = col(m, k)
            cell = fmt(x)
            ref = m.reference if m.reference in per_run else None
            p = float(analysis.welch_p(x[:, None], col(ref, k)[:, None])[0]) if ref is not None else math.nan
            if cell != "-" and not math.isnan(p):
                cell += f" (p {fmt_p(p)})"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for ts, (k, _) in zip(sets, perf_keys):
        lines += [
            "",
            f"Interquartile mean of the performance ({ts}) at epoch {epoch}, 95% stratified-bootstrap interval "
            "(2,000 repetitions, generator seeded 0):",
            "",
        ]
        for m in per_run:
            x = col(m, k)
            lo, hi = analysis.stratified_bootstrap_ci(x, np.random.default_rng(0))
            lines.append(f"- {m.label}: IQM {float(analysis.iqm(x)):.3f} [{lo:.3f}, {hi:.3f}]")
    extra = "".join(f" | perf ({ts}) | best ({ts})" for ts in sets[1:])
    cols = ["tv_all", "tv_last", "out_all", "out_last", *[k for pair in perf_keys for k in pair]]
    lines += [
        "",
        f"| method | seed | epochs | TV, all | TV, last | outside start room, all | last | perf | best{extra} "
        "| TV isolation | room purity | wall time (s) |",
        "|---|---:|---:|" + "---:|" * (len(cols) + 3),
    ]
    for m, rows in per_run.items():
        for row in rows:
            v = [f"{row[k]:.3f}" if not math.isnan(row[k]) else "-" for k in (*cols, "iso", "purity")]
            lines.append(f"| {m.key} | {row['seed']} | {row['epochs']} | " + " | ".join(v) + f" | {row['wall']:.0f} |")
    lines += outside_clusters(groups, start_room)
    for room in rooms:
        lines += room_clusters(groups, room)
    if notes:
        lines += ["", "Skipped or cut (a sweep still running):", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", type=pathlib.Path, help="sweep, method or run folders")
    ap.add_argument("--start-room", default=None, help="room the episodes start in (default: from the env)")
    ap.add_argument("--room", action="append", default=[], help="also the share of goals in this room (repeatable)")
    ap.add_argument("--last", type=int, default=20, help="epochs of the late window (default 20)")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="write statements.md into this folder")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing statements.md")
    a = ap.parse_args(argv)
    if a.last <= 0:
        raise SystemExit(f"perf_report: --last must be > 0, got {a.last}")
    text = report(a.paths, a.start_room, a.last, tuple(a.room))
    sys.stdout.write(text)
    if a.out is not None:
        target = a.out / "statements.md"
        runs.refuse_existing([target], a.overwrite)
        a.out.mkdir(parents=True, exist_ok=True)
        target.write_text(text)


if __name__ == "__main__":
    main()
