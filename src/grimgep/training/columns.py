"""Every ``metrics.csv`` column the training loop writes, defined once, with its meaning.

A column is a :class:`Column`: a fixed name (``epoch``) or a family whose name has parts
(``goal_room_{room}``: one column per room). The loop's recorder names its columns through these
(:mod:`grimgep.training.record`, :func:`grimgep.training.collect.outcome_columns`), and the
readers (report, chain, plots, tables) parse them through the same objects; the docs' table of
columns (``docs/training.md``) is generated from :data:`LOOP_COLUMNS` when the site is built.

A goal sampler's metrics (``EpochReport.metrics``) are written beside them under their own names
(GRIMGEP's start with ``grim_``). None may take a loop column's name or fall in a loop family:
:func:`check_sampler_metrics` refuses it, so no sampler can overwrite what the loop measured.
"""

from __future__ import annotations

import dataclasses
import re


@dataclasses.dataclass(frozen=True)
class Column:
    """One ``metrics.csv`` column, or a family of them (``pattern`` with ``{part}`` fields)."""

    pattern: str
    """The name, or the family's pattern: ``goal_room_{room}``."""
    meaning: str
    """What the column holds (the docs' table)."""
    group: str = "loop"
    """The table's section: loop, goals, where, evaluation, learning, time."""

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(re.findall(r"{(\w+)}", self.pattern))

    @property
    def prefix(self) -> str:
        """The name up to its first part (the whole name of a fixed column)."""
        return self.pattern.split("{", 1)[0]

    def name(self, **parts: str) -> str:
        """The column's name: ``GOAL_ROOM.name(room="office")`` -> ``goal_room_office``."""
        return self.pattern.format(**parts)

    def _regex(self) -> re.Pattern:
        pieces = re.split(r"{\w+}", self.pattern)
        return re.compile("^" + "(.+)".join(re.escape(p) for p in pieces) + "$")

    def matches(self, column: str) -> bool:
        return self._regex().match(column) is not None

    def parts(self, column: str) -> dict[str, str]:
        """The parts of a column of this family: ``GOAL_ROOM.parts("goal_room_office")`` -> ``{"room": "office"}``."""
        m = self._regex().match(column)
        if m is None:
            raise ValueError(f"{column!r} is not a {self.pattern} column")
        return dict(zip(self.fields, m.groups(), strict=True))

    def of(self, columns) -> list[str]:
        """The columns of ``columns`` in this family, in their order."""
        return [c for c in columns if self.matches(c)]


EPOCH = Column("epoch", "the epoch, numbered from 1")
ENV_STEPS = Column("env_steps", "training env steps so far (evaluation not counted)")
WALL_TIME = Column("wall_time", "seconds the run has trained, over all its sessions", "time")
TEST_SUCCESS = Column("test_success", "the first test set's mean score (evaluation epochs)", "evaluation")
TEST = Column("test_{set}", "a test set's mean score: success in 2D, the F1 of visible objects in 3D", "evaluation")
EVAL_ROOM = Column("eval_{set}_room_{room}", "mean score of the test goals lying in that room", "evaluation")
EVAL_IN_GOAL_ROOM = Column(
    "eval_{set}_in_goal_room", "share of test episodes ending in their goal's room", "evaluation"
)
EVAL_DISTANCE = Column("eval_{set}_distance", "mean distance (metres) from final to goal position", "evaluation")
EVAL_HEADING = Column("eval_{set}_heading_deg", "mean heading error (degrees) at the episode's end", "evaluation")
GOAL_FRAC = Column(
    "goal_frac_{category}", "share of the epoch's goals of each exclusive ground-truth category", "goals"
)
GOAL_SHARE = Column(
    "goal_share_{label}", "share of the epoch's goals showing each label (a goal counts for each)", "goals"
)
GOAL_ROOM = Column("goal_room_{room}", "share of the epoch's goals whose state lies in that room", "goals")
STORED_OUTSIDE = Column("stored_outside_start", "share of the stored states outside the start room", "where")
STORED_EPISODES_LEFT = Column(
    "stored_episodes_left_start", "share of the stored episodes with any state outside the start room", "where"
)
EPISODES_LEFT = Column(
    "episodes_left_start", "share of the epoch's exploration episodes that left the start room", "where"
)
LEFT_GOAL_OUTSIDE = Column(
    "left_start_goal_outside",
    "of the epoch's episodes whose goal lies outside the start room, the share that left it",
    "where",
)
LEFT_GOAL_INSIDE = Column(
    "left_start_goal_inside",
    "of the epoch's episodes whose goal lies in the start room, the share that left it",
    "where",
)
VAE = Column("vae_{stat}", "the reward VAE's mean loss terms over the epoch's batches (loss, recon, kl)", "learning")
Q_LOSS = Column("q_loss", "SAC's critic loss (mean over the epoch's updates)", "learning")
POLICY_LOSS = Column("policy_loss", "SAC's policy loss", "learning")
ENTROPY_COEF = Column("entropy_coef", "SAC's entropy coefficient alpha", "learning")
ENTROPY = Column("entropy", "the policy's entropy estimate", "learning")
Q_MEAN = Column("q_mean", "mean Q value of the updates' batches", "learning")
TV_ISOLATION = Column(
    "grim_tv_isolation", "ground truth: share of TV-on states in clusters at least 80% TV-on (GRIM runs)", "goals"
)
ROOM_PURITY = Column("grim_room_purity", "ground truth: share of states in their cluster's majority room", "goals")
TV_CLUSTERS = Column("grim_tv_clusters", "ground truth: clusters at least 80% TV-on", "goals")
TIME = Column("time_{phase}", "seconds of each phase: rollout, vae, refresh, sac, sampler, log, eval", "time")

#: Every column the loop writes, in the docs' order.
LOOP_COLUMNS: tuple[Column, ...] = (
    EPOCH, ENV_STEPS, WALL_TIME, TEST_SUCCESS, TEST, EVAL_ROOM, EVAL_IN_GOAL_ROOM, EVAL_DISTANCE, EVAL_HEADING,
    GOAL_FRAC, GOAL_SHARE, GOAL_ROOM, TV_ISOLATION, ROOM_PURITY, TV_CLUSTERS,
    STORED_OUTSIDE, STORED_EPISODES_LEFT, EPISODES_LEFT, LEFT_GOAL_OUTSIDE, LEFT_GOAL_INSIDE,
    VAE, Q_LOSS, POLICY_LOSS, ENTROPY_COEF, ENTROPY, Q_MEAN, TIME,
)  # fmt: skip

#: The loop's own names for a sampler's statistics it also logs: SAC's attribute -> its column.
SAC_COLUMNS = {
    "q_loss": Q_LOSS,
    "policy_loss": POLICY_LOSS,
    "alpha": ENTROPY_COEF,
    "entropy": ENTROPY,
    "q_mean": Q_MEAN,
}


def loop_column(name: str) -> Column | None:
    """The loop column (or family) ``name`` belongs to, None for a sampler's own."""
    return next((c for c in LOOP_COLUMNS if c.matches(name)), None)


def is_timing(name: str) -> bool:
    """Whether a column measures time, not a result (``wall_time``, ``time_*``)."""
    return name == WALL_TIME.pattern or TIME.matches(name)


def check_sampler_metrics(metrics, sampler: str) -> None:
    """Refuse a goal sampler's metric whose name is a loop column's (or falls in a loop family):
    written into the same row, it would overwrite what the loop measured."""
    taken = {k: loop_column(k) for k in metrics}
    bad = {k: c for k, c in taken.items() if c is not None}
    if bad:
        names = ", ".join(f"{k!r} (the loop's {c.pattern})" for k, c in bad.items())
        raise ValueError(
            f"the goal sampler {sampler} reports metrics named as the training loop's columns: {names}; "
            "rename them (a prefix of the sampler's own, as GRIMGEP's grim_*)"
        )


def markdown_table() -> str:
    """The docs' table of :data:`LOOP_COLUMNS`: column (pattern), what it holds, by group."""
    lines = ["| column | what it holds |", "|---|---|"]
    for group in ("loop", "evaluation", "goals", "where", "learning", "time"):
        lines += [f"| `{c.pattern}` | {c.meaning} |" for c in LOOP_COLUMNS if c.group == group]
    return "\n".join(lines)


__all__ = [name for name, v in globals().items() if isinstance(v, Column)] + [
    "LOOP_COLUMNS",
    "SAC_COLUMNS",
    "Column",
    "check_sampler_metrics",
    "is_timing",
    "loop_column",
    "markdown_table",
]
