"""Results from run folders only: loading, smoothing, Welch tests, IQM intervals, the paper's table.

Every function below reads what a run wrote (``config.json``, ``metrics.csv``) and
nothing else; methods and their references come from :func:`grimgep.suite.experiments.method_of`.
The math is pure numpy / scipy on arrays shaped ``(seeds, epochs)``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import warnings

import numpy as np
from scipy import stats

from grimgep.grim.config import ClusterSampling
from grimgep.suite import experiments
from grimgep.training import columns as C
from grimgep.training import config as config_mod
from grimgep.training import runs


@dataclasses.dataclass
class RunData:
    """One run folder's config and metrics columns."""

    path: pathlib.Path
    cfg: config_mod.TrainConfig
    method: experiments.Method
    epochs: np.ndarray  # (E,) int, 1-based
    columns: dict[str, np.ndarray]  # name -> (E,) float, NaN where not logged

    @property
    def test_sets(self) -> tuple[str, ...]:
        """The test sets the run evaluated, the headline first: its ``test_<set>`` columns, in order."""
        return tuple(C.TEST.parts(c)["set"] for c in C.TEST.of(self.columns) if c != C.TEST_SUCCESS.name())

    def column(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise KeyError(f"{self.path}/{runs.METRICS} has no column {name!r}; it has {sorted(self.columns)}")
        return self.columns[name]


def load_run(path: pathlib.Path, notes: list[str] | None = None) -> RunData:
    """A run folder's config and complete metrics rows. A last row still being written is left
    out, and said in ``notes`` when given."""
    path = pathlib.Path(path)
    for f in (runs.CONFIG, runs.METRICS):
        if not runs.has_log(path / f):
            raise FileNotFoundError(f"{path} is not a run folder: it has no {f}")
    cfg = config_mod.load(path / runs.CONFIG)
    rows, partial = runs.read_complete_metrics(path / runs.METRICS)
    if partial and notes is not None:
        notes.append(f"{path}: left out its last row of {runs.METRICS}, still being written")
    names = list(rows[0]) if rows else []
    cols = {n: np.array([float(r[n]) if r[n] not in ("", None) else np.nan for r in rows]) for n in names}
    epochs = cols.pop("epoch", np.zeros(0)).astype(np.int64)
    return RunData(path, cfg, experiments.method_of(cfg), epochs, cols)


def find_runs(paths: list[pathlib.Path] | tuple[pathlib.Path, ...], notes: list[str] | None = None) -> list[RunData]:
    """Every run folder at or below ``paths`` (sweep folders, method folders or run folders),
    read as far as it is complete, so that a sweep still running can be read: a run folder being
    created (no ``metrics.csv`` yet, or a ``config.json`` not yet whole) or with no row yet is
    skipped, a row still being written is left out; each is said in ``notes`` when given."""
    found: list[pathlib.Path] = []
    for p in map(pathlib.Path, paths):
        if not p.exists():
            raise FileNotFoundError(f"{p} does not exist; give sweep folders or run folders")
        if (p / runs.CONFIG).exists():
            found.append(p)
        else:
            found += sorted(c.parent for c in p.rglob(runs.CONFIG))
    notes = [] if notes is None else notes
    out = []
    for p in dict.fromkeys(found):
        if not runs.has_log(p / runs.METRICS):
            notes.append(f"{p}: skipped, no {runs.METRICS} yet (a run being created)")
            continue
        try:
            r = load_run(p, notes)
        except ValueError as e:  # a config.json being written, or damaged
            notes.append(f"{p}: skipped, {e}")
            continue
        if not len(r.epochs):
            notes.append(f"{p}: skipped, no epoch logged yet")
            continue
        out.append(r)
    if not out:
        raise FileNotFoundError(
            f"no run folder with metrics under {[str(p) for p in paths]}" + "".join(f"; {n}" for n in notes)
        )
    return out


def method_order(m: experiments.Method) -> tuple:
    """Sort key: each underlying method, then its GRIM-LP and GRIM-UNI versions next to it; the
    probe's ceilings last."""
    names = list(experiments.SAMPLER_NAMES)
    rank = names.index(m.underlying) if m.underlying in names else len(names)
    return (
        m.probe,
        rank,
        m.underlying,
        -m.alpha,
        m.grim,
        m.cluster_sampling is ClusterSampling.uni,
        m.alp_estimator != "paper",
        m.fair_start,
    )


def group_by_method(data: list[RunData]) -> dict[experiments.Method, list[RunData]]:
    """Runs of each method (seeds sorted), methods ordered by :func:`method_order`."""
    groups: dict[experiments.Method, list[RunData]] = {}
    for r in data:
        groups.setdefault(r.method, []).append(r)
    for rs in groups.values():
        rs.sort(key=lambda r: r.cfg.seed)
    return {m: groups[m] for m in sorted(groups, key=method_order)}


def stack(group: list[RunData], column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(epochs (E,), values (S, E))`` over the epochs every run of the group has logged."""
    n = min(len(r.epochs) for r in group)
    epochs = group[0].epochs[:n]
    for r in group:
        if not np.array_equal(r.epochs[:n], epochs):
            raise ValueError(f"{r.path}: its epochs do not line up with {group[0].path}'s")
    return epochs, np.stack([r.column(column)[:n] for r in group])


# --------------------------------------------------------------------------- pure math


def smooth(values: np.ndarray, epochs: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` epochs, NaN-aware: ``out[s, j]`` is the mean of
    ``values[s, i]`` over ``epochs[j] - window < epochs[i] <= epochs[j]`` that are not NaN
    (NaN when there are none). ``values (S, E)``, ``epochs (E,)`` increasing. ``window=1``
    returns ``values`` (up to rounding: the sums are cumulative)."""
    if window < 1:
        raise ValueError(f"smoothing window must be >= 1 epoch, got {window}")
    v = np.asarray(values, float)
    ok = ~np.isnan(v)
    csum = np.concatenate([np.zeros((v.shape[0], 1)), np.cumsum(np.where(ok, v, 0.0), axis=1)], axis=1)
    ccnt = np.concatenate([np.zeros((v.shape[0], 1)), np.cumsum(ok, axis=1)], axis=1)
    lo = np.searchsorted(epochs, epochs - window, side="right")  # (E,) first index inside each window
    hi = np.arange(len(epochs)) + 1
    total, count = csum[:, hi] - csum[:, lo], ccnt[:, hi] - ccnt[:, lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def mean_sem(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over seeds (axis 0) of ``(S, E)``, NaN-aware (ddof=1)."""
    n = np.sum(~np.isnan(values), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nanmean(np.where(n > 0, values, 0.0), axis=0)
        mean = np.where(n > 0, mean, np.nan)
        sq = np.nansum((values - mean) ** 2, axis=0)
        sem = np.where(n > 1, np.sqrt(sq / np.maximum(n - 1, 1)) / np.sqrt(np.maximum(n, 1)), np.nan)
    return mean, sem


def welch_p(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two-sided Welch t-test p-values between seeds ``a (S1, E)`` and ``b (S2, E)`` per column.

    NaN where a side has fewer than 2 values or both sides are constant and equal."""
    a, b = np.atleast_2d(np.asarray(a, float).T).T, np.atleast_2d(np.asarray(b, float).T).T
    out = np.full(a.shape[1], np.nan)
    for j in range(a.shape[1]):
        x, y = a[:, j][~np.isnan(a[:, j])], b[:, j][~np.isnan(b[:, j])]
        if len(x) < 2 or len(y) < 2:
            continue
        if np.var(x) == 0 and np.var(y) == 0:
            out[j] = 1.0 if x[0] == y[0] else 0.0
            continue
        with warnings.catch_warnings():  # nearly equal samples: scipy warns, the p-value stands
            warnings.simplefilter("ignore", RuntimeWarning)
            out[j] = stats.ttest_ind(x, y, equal_var=False).pvalue
    return out


# --------------------------------------------------------------------------- table


def iqm(scores: np.ndarray) -> np.ndarray:
    """Interquartile mean over the last axis (rliable's IQM: ``scipy.stats.trim_mean(x, 0.25)``,
    ``floor(n / 4)`` entries cut from each end), batched over the leading axes. (..., n) -> (...)."""
    x = np.sort(np.asarray(scores, np.float64), axis=-1)
    n = x.shape[-1]
    if n == 0:
        raise ValueError("iqm of no scores")
    k = int(0.25 * n)
    return x[..., k : n - k].mean(-1)


def stratified_bootstrap_ci(
    scores: np.ndarray,  # (runs, tasks): each task's runs are resampled among themselves
    rng: np.random.Generator,
    reps: int = 2000,
    level: float = 0.95,
    statistic=iqm,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` (of the flattened runs x tasks scores) under the
    stratified bootstrap: each repetition draws, for every task, as many runs as it has, with
    replacement among that task's runs (rliable's ``StratifiedBootstrap``). Batched: one index
    array (reps, runs, tasks)."""
    scores = np.asarray(scores, np.float64)
    if scores.ndim == 1:
        scores = scores[:, None]
    if scores.ndim != 2 or scores.shape[0] == 0 or reps <= 0 or not 0 < level < 1:
        raise ValueError(f"need scores (runs, tasks), reps > 0, level in (0, 1); got {scores.shape}, {reps}, {level}")
    R, T = scores.shape
    idx = rng.integers(0, R, (reps, R, T))  # run drawn for (rep, slot, task)
    resampled = scores[idx, np.arange(T)[None, None, :]]  # (reps, R, T)
    values = statistic(resampled.reshape(reps, R * T))  # (reps,)
    lo, hi = np.quantile(values, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def iqm_bands(
    values: np.ndarray,  # (S, E): seeds x epochs
    rng: np.random.Generator,
    reps: int = 2000,
    level: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over seeds at every epoch, with its percentile bootstrap interval: ``(iqm (E,), lo (E,),
    hi (E,))``. One task per epoch, so the stratified bootstrap is the plain one over seeds; every
    repetition draws one set of seeds ``idx (reps, S)`` shared by all epochs, so the band is that
    of one resampled curve at a time. NaN cells (a seed that did not log that epoch) are left out of
    their epoch's IQM and of its resamples; an epoch with no value is NaN."""
    v = np.asarray(values, np.float64)
    if v.ndim != 2 or v.shape[0] == 0 or reps <= 0 or not 0 < level < 1:
        raise ValueError(f"need values (seeds, epochs), reps > 0, level in (0, 1); got {v.shape}, {reps}, {level}")
    S, E = v.shape
    center, lo, hi = np.full(E, np.nan), np.full(E, np.nan), np.full(E, np.nan)
    idx = rng.integers(0, S, (reps, S))  # seeds drawn per repetition
    full = ~np.isnan(v).any(axis=0)  # (E,) epochs every seed logged: one batched pass
    if full.any():
        x = v[:, full]  # (S, F)
        center[full] = iqm(x.T)
        boot = iqm(np.moveaxis(x[idx], 1, 2))  # (reps, S, F) -> (reps, F, S) -> (reps, F)
        lo[full], hi[full] = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2], axis=0)
    for j in np.flatnonzero(~full):  # epochs some seed did not log
        ok = ~np.isnan(v[:, j])
        if not ok.any():
            continue
        col = v[ok, j]
        center[j] = iqm(col)
        boot = iqm(col[rng.integers(0, len(col), (reps, len(col)))])
        lo[j], hi[j] = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return center, lo, hi


@dataclasses.dataclass
class TableRow:
    method: experiments.Method
    seeds: int
    perf: np.ndarray  # (S,) test performance at the epoch
    tv: np.ndarray  # (S,) fraction of all goals up to the epoch that show the active TV
    reference: experiments.Method | None
    p_perf: float
    p_tv: float
    iqm_perf: float = math.nan
    """Interquartile mean of ``perf`` over seeds."""
    iqm_ci: tuple[float, float] = (math.nan, math.nan)
    """Its 95% stratified-bootstrap interval (2,000 repetitions, generator seeded 0)."""


#: Share of goals showing the active TV: every goal in which the TV is on and visible
#: (``goal_share_*``, multi-label); logs of older runs only have the exclusive category.
TV_COLUMN = C.GOAL_SHARE.name(label="tv_on")
TV_COLUMN_EXCLUSIVE = C.GOAL_FRAC.name(category="tv_on")


def tv_column(columns) -> str:
    """The TV-on column a run logged: :data:`TV_COLUMN`, else the exclusive one of older runs."""
    return TV_COLUMN if TV_COLUMN in columns else TV_COLUMN_EXCLUSIVE


def perf_column(test_set: str | None) -> str:
    """Metrics column of a test set's performance (None: the run's first test set)."""
    return C.TEST_SUCCESS.name() if test_set is None else C.TEST.name(set=test_set)


def check_test_set(groups: dict[experiments.Method, list[RunData]], test_set: str | None) -> None:
    """``ValueError`` unless every run evaluated ``test_set`` (None: each run's first)."""
    if test_set is None:
        return
    for rs in groups.values():
        for r in rs:
            if test_set not in r.test_sets:
                raise ValueError(
                    f"unknown test set {test_set!r}: {r.path} evaluated "
                    f"{', '.join(map(repr, r.test_sets))} (--test-set)"
                )


def table_epoch(groups: dict[experiments.Method, list[RunData]], test_set: str | None = None) -> int:
    """The last epoch at which every run has a test performance."""
    check_test_set(groups, test_set)
    common = None
    col = perf_column(test_set)
    for rs in groups.values():
        for r in rs:
            have = set(r.epochs[~np.isnan(r.column(col))].tolist())
            common = have if common is None else common & have
    if not common:
        raise ValueError("the runs share no evaluated epoch; pass --epoch, or let the runs evaluate (eval_every)")
    return max(common)


def table_rows(
    groups: dict[experiments.Method, list[RunData]], epoch: int, test_set: str | None = None
) -> list[TableRow]:
    """Per method: performance at ``epoch`` (on ``test_set``, default each run's first) and the
    TV-on share of the goals of epochs 1..epoch."""
    check_test_set(groups, test_set)
    values: dict[experiments.Method, tuple[np.ndarray, np.ndarray]] = {}
    col = perf_column(test_set)
    for m, rs in groups.items():
        perf, tv = [], []
        for r in rs:
            at = np.nonzero(r.epochs == epoch)[0]
            if not len(at) or np.isnan(r.column(col)[at[0]]):
                raise ValueError(
                    f"{r.path} has no test performance at epoch {epoch}; pick an epoch every run "
                    "evaluated (a multiple of eval_every, or the last)"
                )
            perf.append(r.column(col)[at[0]])
            # equal goals per epoch, so the mean of per-epoch fractions is the fraction of all goals
            tv.append(float(np.mean(r.column(tv_column(r.columns))[r.epochs <= epoch])))
        values[m] = (np.array(perf), np.array(tv))
    rows = []
    for m, (perf, tv) in values.items():
        ref = m.reference if m.reference in values else None
        p_perf = p_tv = math.nan
        if ref is not None:
            p_perf = float(welch_p(perf[:, None], values[ref][0][:, None])[0])
            p_tv = float(welch_p(tv[:, None], values[ref][1][:, None])[0])
        ci = stratified_bootstrap_ci(perf, np.random.default_rng(0))
        rows.append(TableRow(m, len(perf), perf, tv, ref, p_perf, p_tv, float(iqm(perf)), ci))
    return rows


#: Where the agent went (logged every epoch; :meth:`grimgep.training.ground_truth.StoredGroundTruth.where_stored`).
WHERE_COLUMNS = (C.STORED_OUTSIDE.name(), C.STORED_EPISODES_LEFT.name())


def measure_digits(column: str) -> int:
    """Decimals of a finer measure in a table: 2 for the distance (m) and heading (degrees), 3 else."""
    return 2 if column.endswith(("_distance", "_heading_deg")) else 3


@dataclasses.dataclass
class MeasureRow:
    """One method's finer measures at the table's epoch: column -> (S,) values over seeds, and
    the Welch p of each against the reference method."""

    method: experiments.Method
    values: dict[str, np.ndarray]
    p: dict[str, float]


def measure_columns(groups: dict[experiments.Method, list[RunData]], test_set: str) -> list[str]:
    """The finer columns every run logged: score by goal room, share ending in the goal's room,
    distance and heading error of ``test_set``, and where the agent went."""
    shared = None
    for rs in groups.values():
        for r in rs:
            shared = set(r.columns) if shared is None else shared & set(r.columns)
    shared = shared or set()
    rooms = sorted(c for c in shared if C.EVAL_ROOM.matches(c) and C.EVAL_ROOM.parts(c)["set"] == test_set)
    named = (C.EVAL_IN_GOAL_ROOM, C.EVAL_DISTANCE, C.EVAL_HEADING)
    outcomes = [c.name(set=test_set) for c in named if c.name(set=test_set) in shared]
    return rooms + outcomes + [c for c in WHERE_COLUMNS if c in shared]


def measure_rows(groups: dict[experiments.Method, list[RunData]], epoch: int, columns: list[str]) -> list[MeasureRow]:
    """Per method: each of ``columns`` at ``epoch`` over its seeds, Welch p against its reference."""
    values = {
        m: {c: np.array([r.column(c)[np.nonzero(r.epochs == epoch)[0][0]] for r in rs]) for c in columns}
        for m, rs in groups.items()
    }
    rows = []
    for m, v in values.items():
        ref = values.get(m.reference) if m.reference is not None else None
        p = {c: float(welch_p(v[c][:, None], ref[c][:, None])[0]) if ref else math.nan for c in columns}
        rows.append(MeasureRow(m, v, p))
    return rows


def floors_for(groups: dict[experiments.Method, list[RunData]], test_set: str):
    """The floors of ``test_set`` computed from the env (``grimgep.envs.explore3d_floors``) when every
    run evaluated it on the env, image size and test set they were computed for; else None."""
    cfgs = [r.cfg for rs in groups.values() for r in rs]
    if not cfgs or any(c.env_id != "grimgep/Explore3D-v1" for c in cfgs):
        return None
    from grimgep.envs.explore3d_floors import load_floors

    floors = load_floors()
    if floors.test_set != test_set or any((c.image_size, c.image_size) != tuple(floors.obs_shape) for c in cfgs):
        return None
    return floors


def measures_markdown(rows: list[MeasureRow], epoch: int, alpha: float = 0.05) -> str:
    """The finer measures as a Markdown table: mean ± std, and p against the reference."""
    if not rows or not rows[0].values:
        return ""
    columns = list(rows[0].values)
    head = [c.removeprefix("eval_") for c in columns]
    lines = [
        f"| Approach (epoch {epoch}) | " + " | ".join(head) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    for r in rows:
        cells = []
        for c in columns:
            m, sd = _pm(r.values[c], measure_digits(c))
            p = r.p[c]
            cells.append(f"{m} ± {sd}" + ("" if math.isnan(p) else f" (p {_p(p)}{' *' * (p < alpha)})"))
        lines.append(f"| {r.method.label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "room_R: mean score of the goals lying in room R; in_goal_room: share of test episodes ending in "
        "their goal's room; distance (m) and heading_deg: from each final pose to its goal's; "
        "stored_outside_start / stored_episodes_left_start: share of stored states outside the start room, "
        "and of stored episodes that left it. p: Welch against the method in the table's `vs`.",
    ]
    return "\n".join(lines) + "\n"


def floors_markdown(floors) -> str:
    """One paragraph: the floors of the test set, over all goals and by goal room."""
    from grimgep.envs.explore3d_floors import FLOOR_NAMES

    labels = {"start": "the start pose", "best_single_pose": "the best single final pose (goal ignored)"}
    parts = []
    for name in FLOOR_NAMES:
        label = labels.get(name, f"the best pose per goal within {name.removeprefix('best_in_')}")
        rooms = ", ".join(f"{g} {v:.3f}" for g, v in floors.by_goal_room[name].items())
        parts.append(f"{label} {floors.floors[name]:.3f} ({rooms})")
    return (
        f"Floors of `{floors.test_set}`, computed from the env without training (docs/environments.md; "
        "by goal room in brackets): " + "; ".join(parts) + ". A policy that never leaves the start room "
        f"ends {floors.in_start_room_share:.2f} of the test episodes in their goal's room (in_goal_room).\n"
    )


def _pm(x: np.ndarray, digits: int = 3) -> tuple[str, str]:
    mean = float(np.mean(x))
    std = float(np.std(x, ddof=1)) if len(x) > 1 else math.nan
    return f"{mean:.{digits}f}", "n/a" if math.isnan(std) else f"{std:.{digits}f}"


def _p(p: float) -> str:
    return "" if math.isnan(p) else (f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}")


def to_markdown(rows: list[TableRow], epoch: int, alpha: float = 0.05, test_set: str | None = None) -> str:
    where = f" ({test_set})" if test_set else ""
    lines = [
        f"| Approach | seeds | Performance{where} at epoch {epoch} | IQM [95% CI] | Goals with the active TV | vs "
        "| p (perf) | p (TV) |",
        "|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        (pm, ps), (tm, ts) = _pm(r.perf), _pm(r.tv)
        star = lambda p: " *" if not math.isnan(p) and p < alpha else ""  # noqa: E731
        lines.append(
            f"| {r.method.label} | {r.seeds} | {pm} ± {ps} | {r.iqm_perf:.3f} [{r.iqm_ci[0]:.3f}, {r.iqm_ci[1]:.3f}] "
            f"| {tm} ± {ts} | "
            f"{r.reference.label if r.reference else ''} | {_p(r.p_perf)}{star(r.p_perf)} | "
            f"{_p(r.p_tv)}{star(r.p_tv)} |"
        )
    lines += [
        "",
        "mean ± std over seeds (ddof=1); IQM: interquartile mean over seeds with its 95% stratified-bootstrap "
        "interval (rliable's convention; 2,000 repetitions); "
        f"p: two-sided Welch t-test against the method in `vs`; "
        f"* p < {alpha}. TV column: fraction of all goals sampled in epochs 1..{epoch} that show the active TV.",
    ]
    return "\n".join(lines) + "\n"


def to_latex(rows: list[TableRow], epoch: int, alpha: float = 0.05) -> str:
    def tex(s: str) -> str:
        return s.replace("α", r"$\alpha$")

    lines = [
        r"\begin{table}",
        r"\centering",
        rf"\caption{{Performance and the fraction of all sampled goals depicting the activated TV at epoch {epoch}"
        rf" (mean $\pm$ std over seeds). Bold: significantly different from its counterpart (Welch's t-test, "
        rf"p={alpha}).}}",
        r"\begin{tabular}{lcc}",
        r"\toprule",
        r"Approach & Performance & Goals with the active TV \\ \midrule",
    ]
    for r in rows:
        (pm, ps), (tm, ts) = _pm(r.perf), _pm(r.tv)
        perf = f"{pm} \\pm {ps}"
        tv = f"{tm} \\pm {ts}"
        if not math.isnan(r.p_perf) and r.p_perf < alpha:
            perf = rf"\mathbf{{{perf}}}"
        if not math.isnan(r.p_tv) and r.p_tv < alpha:
            tv = rf"\mathbf{{{tv}}}"
        lines.append(f"{tex(r.method.label)} & ${perf}$ & ${tv}$ \\\\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"
