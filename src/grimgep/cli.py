"""The ``grimgep`` command line: one entry point, subcommands.

``grimgep train quick --sampler.name countbased --sampler.alpha -0.5 --run-dir runs/cb``
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import sys
from collections.abc import Callable
from typing import Annotated, Literal, NamedTuple

import tyro

from grimgep.suite import experiments, rollout
from grimgep.training import config as config_mod


@dataclasses.dataclass
class TrainCommand:
    """Train one IMGEP agent; writes config.json, metrics.csv and checkpoint.pt into the run folder."""

    config: Annotated[config_mod.TrainConfig, tyro.conf.arg(name="")]
    run_dir: pathlib.Path | None = None
    """Run folder (default: a new runs/<preset>-<sampler>-seed<seed>[-k])."""
    resume: bool = False
    """Continue an existing run folder from its last checkpoint."""
    overwrite: bool = False
    """Delete an existing run folder and start again."""


def fresh_dir(base: pathlib.Path) -> pathlib.Path:
    """``base``, or ``base-2``, ``base-3``... whichever does not exist yet (default run folders only)."""
    path, k = base, 2
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def user_errors(*extra: type[BaseException]) -> tuple[type[BaseException], ...]:
    """Exceptions that are the user's to fix: printed as one message, no traceback
    (``GRIMGEP_TRACEBACK=1`` shows it anyway)."""
    from grimgep.extras import MissingExtraError
    from grimgep.training.runs import DiskFullError, RunLockedError

    if os.environ.get("GRIMGEP_TRACEBACK") == "1":
        return ()
    return (ValueError, FileExistsError, FileNotFoundError, RunLockedError, MissingExtraError, DiskFullError, *extra)


def typed_config_fields(default: TrainCommand, argv: list[str]) -> set[str]:
    """The dotted ``TrainConfig`` fields (``sampler.name``, ``tensorboard``) that the options in
    ``argv`` set, negated flags (``--no-tensorboard``) and ``--opt=value`` included, read from the
    option table of tyro's own parser for ``grimgep train``."""
    import warnings

    with warnings.catch_warnings():  # get_parser is tyro's one public route to its option table
        warnings.simplefilter("ignore", DeprecationWarning)
        parser = tyro.extras.get_parser(TrainCommand, default=default)
    dest = {opt: a.dest for a in parser._actions for opt in a.option_strings if a.dest.startswith("config.")}
    names = {dest.get(tok.split("=", 1)[0]) for tok in argv if tok.startswith("--")}
    return {n.removeprefix("config.").replace("-", "_") for n in names if n is not None}


def train_main(argv: list[str]) -> None:
    presets = {
        name: (fn.__doc__.strip().splitlines()[0], TrainCommand(config=fn())) for name, fn in config_mod.PRESETS.items()
    }
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = [config_mod.DEFAULT_PRESET, *argv]
    cmd = tyro.extras.overridable_config_cli(presets, args=argv, prog="grimgep train")
    cfg = cmd.config
    preset = argv[0] if argv and argv[0] in presets else config_mod.DEFAULT_PRESET
    if cmd.resume and cmd.run_dir is None:
        raise ValueError("--resume needs the --run-dir of the run to continue")
    run_dir = cmd.run_dir or fresh_dir(pathlib.Path("runs") / f"{preset}-{cfg.sampler.name}-seed{cfg.seed}")
    print(
        f"grimgep train: {'resuming' if cmd.resume else 'preset ' + repr(preset) + ','} run folder {run_dir}",
        flush=True,
    )
    from grimgep.perf import tune_malloc
    from grimgep.training import runs
    from grimgep.training.lifecycle import train

    tune_malloc()  # process-wide allocator settings of the training process (grimgep.perf)
    if cmd.resume and (run_dir / runs.CONFIG).exists():
        # the options typed on this command line, over the stored config (train() refuses most changes)
        typed = typed_config_fields(presets[preset][1], argv[1:] if argv[0] in presets else argv)
        given = {k: v for k, v in config_mod.flatten(config_mod.to_dict(cfg)).items() if k in typed}
        stored = config_mod.load(run_dir / runs.CONFIG, validate=False)  # train() validates it
        cfg = config_mod.with_overrides(stored, given)
    result = train(cfg, run_dir, resume=cmd.resume, overwrite=cmd.overwrite)
    tests = ", ".join(f"{k} {v:.3f}" for k, v in result.last_test.items()) or "not evaluated"
    print(
        f"done: {result.epochs_done} epochs in {result.wall_time:.0f} s; test success: {tests}; run folder: {run_dir}"
    )


@dataclasses.dataclass
class SweepCommand:
    """Run every (method, seed) of an experiment, one run folder each; re-run to resume."""

    experiment: Annotated[str, tyro.conf.Positional]
    """Experiment preset (the built-in ones below, or one registered by a module of --imports)."""
    imports: tuple[str, ...] = ()
    """Python modules imported first, by this command and by every run's worker: they register experiments
    (`grimgep.suite.experiments.register_experiment`), goal samplers and envs."""
    out: pathlib.Path | None = None
    """Sweep folder (default sweeps/<experiment>); re-running skips finished runs and resumes the others."""
    seeds: int | None = None
    """Seeds per method (default: the experiment's: 15 in 3D, 10 in 2D)."""
    epochs: int | None = None
    """Epochs per run (default: the experiment's config)."""
    methods: tuple[str, ...] = ()
    """Only these of the experiment's methods, by folder key (e.g. `countbased-a1 grim-countbased-a1`); default all."""
    backend: Literal["ray", "local"] = "ray"
    """`ray`: one Ray task per run (this machine, or --address); `local`: a process pool, no Ray."""
    address: str | None = None
    """Address of an existing Ray cluster (e.g. `auto` or `ray://head:10001`); the sweep folder must be shared."""
    jobs: int = 0
    """Runs at once on this machine (0: CPU cores / torch threads per run)."""
    retries: int = 2
    """Further attempts for a failing run, each resuming from its checkpoint."""
    tensorboard: bool = False
    """Every run also writes TensorBoard events into its tb/ (`tensorboard --logdir` the sweep folder compares
    them all); may be turned on or off when a sweep is resumed."""
    tb_videos: int = 0
    """With --tensorboard: each evaluation also writes its first N episodes of each test set as a video
    (`grimgep train --tb-videos`); may change when a sweep is resumed."""


SweepCommand.__doc__ = (
    (SweepCommand.__doc__ or "")
    + " Experiments: "
    + "; ".join(f"{e.name}: {e.description} ({e.seeds} seeds)" for e in experiments.EXPERIMENTS.values())
    + "."
)


def sweep_main(argv: list[str]) -> None:
    from grimgep.suite import sweep

    cmd = tyro.cli(SweepCommand, args=argv, prog="grimgep sweep")
    from grimgep.envs import import_modules

    import_modules(cmd.imports)
    exp = experiments.get(cmd.experiment)
    out = cmd.out or pathlib.Path("sweeps") / exp.name
    result = sweep.run_sweep(
        exp,
        out,
        seeds=cmd.seeds,
        epochs=cmd.epochs,
        backend=cmd.backend,
        address=cmd.address,
        jobs=cmd.jobs,
        retries=cmd.retries,
        imports=cmd.imports,
        tensorboard=cmd.tensorboard,
        methods=cmd.methods,
        tb_videos=cmd.tb_videos,
    )
    n = len(result.done) + len(result.failed) + len(result.locked)
    print(
        f"sweep {exp.name}: {len(result.done)}/{n} runs complete ({len(result.skipped)} were already), "
        f"{len(result.failed)} failed"
        + (f", {len(result.locked)} skipped (in use)" if result.locked else "")
        + f", {result.wall_time:.0f} s; folder: {out}"
    )
    if result.failed or result.locked:
        for name, err in result.failed.items():
            print(f"  failed: {name}: {err}", file=sys.stderr)
        for name, err in result.locked.items():
            print(f"  skipped: {name}: {err}", file=sys.stderr)
        print(f"re-run the same command to retry them (details in {out / sweep.MANIFEST})", file=sys.stderr)
        raise SystemExit(1)


def _say_skipped(command: str, notes: list[str]) -> None:
    """What a reader of run folders left out (a sweep still running), on stderr."""
    for n in notes:
        print(f"grimgep {command}: {n}", file=sys.stderr)


def _check_out(paths: list[pathlib.Path], overwrite: bool) -> None:
    from grimgep.training.runs import refuse_existing

    refuse_existing(paths, overwrite)  # FileExistsError: the user's to fix (main's wrapper prints it)


@dataclasses.dataclass
class PlotCommand:
    """Figures (PNG and PDF) from run folders: test performance and goal-category percentages over
    epochs, mean ± s.e. over seeds, with Welch-test dots against each method's reference."""

    paths: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Sweep folders, method folders or run folders (searched recursively)."""
    out: pathlib.Path | None = None
    """Output folder (default: <first path>/figures)."""
    smooth: int = 25
    """Trailing smoothing window in epochs (1: none)."""
    p: float = 0.05
    """Significance level of the Welch t-tests."""
    stat: Literal["mean", "iqm"] = "mean"
    """Curves and bands: `mean` ± standard error over seeds, or `iqm`: the interquartile mean over seeds
    with its 95% bootstrap band (rliable's convention)."""
    overwrite: bool = False
    """Replace existing figures."""


def plot_main(argv: list[str]) -> None:
    from grimgep.suite import analysis, plots

    cmd = tyro.cli(PlotCommand, args=argv, prog="grimgep plot")
    if not 0 < cmd.p < 1:
        raise ValueError(f"--p must be in (0, 1), got {cmd.p}")
    notes: list[str] = []
    groups = analysis.group_by_method(analysis.find_runs(cmd.paths, notes))
    _say_skipped("plot", notes)
    out = cmd.out or cmd.paths[0] / "figures"
    written = plots.plot_all(groups, out, window=cmd.smooth, p=cmd.p, overwrite=cmd.overwrite, stat=cmd.stat)
    n = sum(len(v) for v in groups.values())
    print(f"{n} runs of {len(groups)} methods; wrote " + ", ".join(map(str, written)))


@dataclasses.dataclass
class TableCommand:
    """The paper's Table 1 from run folders: performance at an epoch and the fraction of all goals
    up to it that show the active TV, mean ± std over seeds, Welch test against the reference."""

    paths: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Sweep folders, method folders or run folders (searched recursively)."""
    epoch: int | None = None
    """Epoch of the table (default: the last one every run evaluated)."""
    test_set: str | None = None
    """Test set of the performance column (default: each run's first, e.g. `object`)."""
    format: Literal["markdown", "latex", "both"] = "both"
    """What to print (and write with --out)."""
    p: float = 0.05
    """Significance level marked in the table."""
    out: pathlib.Path | None = None
    """Also write table.md / table.tex into this folder."""
    overwrite: bool = False
    """Replace existing table files."""


def table_main(argv: list[str]) -> None:
    from grimgep.suite import analysis

    cmd = tyro.cli(TableCommand, args=argv, prog="grimgep table")
    if not 0 < cmd.p < 1:
        raise ValueError(f"--p must be in (0, 1), got {cmd.p}")
    notes: list[str] = []
    groups = analysis.group_by_method(analysis.find_runs(cmd.paths, notes))
    _say_skipped("table", notes)
    epoch = cmd.epoch if cmd.epoch is not None else analysis.table_epoch(groups, cmd.test_set)
    rows = analysis.table_rows(groups, epoch, cmd.test_set)
    texts = {}
    if cmd.format in ("markdown", "both"):
        test_set = cmd.test_set or next(iter(groups.values()))[0].test_sets[0]
        md = analysis.to_markdown(rows, epoch, cmd.p, test_set)
        floors = analysis.floors_for(groups, test_set)
        if floors is not None:
            md += "\n" + analysis.floors_markdown(floors)
        columns = analysis.measure_columns(groups, test_set)
        if columns:
            md += "\n" + analysis.measures_markdown(analysis.measure_rows(groups, epoch, columns), epoch, cmd.p)
        texts["table.md"] = md
    if cmd.format in ("latex", "both"):
        texts["table.tex"] = analysis.to_latex(rows, epoch, cmd.p)
    print("\n".join(texts.values()), end="")
    if cmd.out is not None:
        _check_out([cmd.out / k for k in texts], cmd.overwrite)
        cmd.out.mkdir(parents=True, exist_ok=True)
        for k, v in texts.items():
            (cmd.out / k).write_text(v)
        print(f"wrote {', '.join(str(cmd.out / k) for k in texts)}")


@dataclasses.dataclass
class GalleryCommand:
    """PNG grid of a GRIMGEP checkpoint's GMM clusters: member states, size, ALP, ground-truth composition."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    """A grim-* run folder with a checkpoint."""
    per_cluster: int = 8
    """Member states shown per cluster."""
    seed: int = 0
    """Seed of the choice of members."""
    out: pathlib.Path | None = None
    """PNG path (default: <run_dir>/gallery-epoch<E>.png)."""
    overwrite: bool = False
    """Replace an existing PNG."""


def gallery_main(argv: list[str]) -> None:
    from grimgep.suite import gallery, plots

    cmd = tyro.cli(GalleryCommand, args=argv, prog="grimgep gallery")
    if cmd.per_cluster <= 0:
        raise ValueError("--per-cluster must be > 0")
    epoch, rows = gallery.cluster_rows(cmd.run_dir, cmd.per_cluster, cmd.seed)
    out = cmd.out or cmd.run_dir / f"gallery-epoch{epoch}.png"
    _check_out([out], cmd.overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    gallery.draw(
        rows, epoch, out, cmd.per_cluster, title=f"{plots.run_label(cmd.run_dir)}: GMM clusters at epoch {epoch}"
    )
    print(f"{len(rows)} clusters at epoch {epoch}; wrote {out}")


@dataclasses.dataclass
class BanditCommand:
    """Figure (PNG and PDF) of one GRIMGEP run's cluster bandit over time, from its clusters.jsonl:
    each cluster's ALP and probability per epoch, coloured by its majority ground-truth category."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    """A grim-* run folder."""
    out: pathlib.Path | None = None
    """Output folder of bandit.png / bandit.pdf (default: the run folder)."""
    overwrite: bool = False
    """Replace existing figures."""


def bandit_main(argv: list[str]) -> None:
    from grimgep.suite import plots

    cmd = tyro.cli(BanditCommand, args=argv, prog="grimgep bandit")
    notes: list[str] = []
    written = plots.bandit_figure(cmd.run_dir, cmd.out or cmd.run_dir, cmd.overwrite, notes)
    _say_skipped("bandit", notes)
    print("wrote " + ", ".join(map(str, written)))


@dataclasses.dataclass
class EvalCommand:
    """Evaluate a checkpoint on the env's test goals; save each final frame next to its goal image
    (PNG). With --video: a video of each episode (the goal beside the agent's view at each step),
    a contact sheet and a JSON index of the results."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    """A run folder with a checkpoint."""
    test_sets: tuple[str, ...] = ()
    """Test sets (default: the run's)."""
    device: str | None = None
    """Override the run's device (`cpu`, `cuda`, `auto`)."""
    out: pathlib.Path | None = None
    """Folder of the PNGs and videos (default: the run folder), named eval-epoch<E>-<set>*."""
    overwrite: bool = False
    """Replace existing PNGs and videos."""
    video: bool = False
    """Write a video of each test episode (or of the first --first): eval-epoch<E>-<set>-goal<i>.mp4 and
    .webp, a contact sheet eval-epoch<E>-<set>-sheet.png and eval-epoch<E>-<set>-videos.json (every
    episode's score, length and latent distances). Needs the `video` extra for MP4."""
    first: int | None = None
    """With --video: the first N goals of each test set only (default: all)."""
    goals: str = "test"
    """With --video: `test` (the test sets' goals), or `buffer:K`: K goals the run's own sampler draws at its
    checkpoint, with the episodes the run's next epoch would collect towards them (TV goals included)."""
    video_formats: tuple[str, ...] = ("mp4", "webp")
    """With --video: `mp4` (H.264), `webp` and/or `gif` (half size, every second step: for pages)."""


def eval_main(argv: list[str]) -> None:
    from grimgep.suite import evaluation

    cmd = tyro.cli(EvalCommand, args=argv, prog="grimgep eval")
    if cmd.video:
        return _eval_videos(cmd)
    if cmd.first is not None or cmd.goals != "test" or cmd.video_formats != ("mp4", "webp"):
        raise ValueError("--first, --goals and --video-formats choose videos: add --video")
    epoch, results = evaluation.evaluate_checkpoint(cmd.run_dir, cmd.test_sets, cmd.device)
    out = cmd.out or cmd.run_dir
    paths = [out / f"eval-epoch{epoch}-{r.name}.png" for r in results]
    _check_out(paths, cmd.overwrite)
    out.mkdir(parents=True, exist_ok=True)
    for r, path in zip(results, paths, strict=True):
        evaluation.pairs_image(r).save(path)
        score = f"{r.score_name} {r.success.mean():.3f}"
        print(f"{r.name}: {score} over {len(r.success)} goals (epoch {epoch}); wrote {path}")


def _eval_videos(cmd: EvalCommand) -> None:
    from grimgep.suite import video

    goals = video.GoalSource.parse(cmd.goals)  # the one place the option's text is read
    epoch, sets, results = video.eval_videos(
        cmd.run_dir, cmd.out, goals, cmd.first, cmd.test_sets, cmd.video_formats, cmd.device, overwrite=cmd.overwrite
    )
    for r in results:
        print(f"{r.name}: {r.score_name} {r.success.mean():.3f} over {len(r.success)} goals (epoch {epoch})")
    for vs in sets:
        print(f"{vs.name}: {len(vs.clips)} videos (epoch {epoch}); contact sheet {vs.sheet}; index {vs.index}")


@dataclasses.dataclass
class UpgradeCommand:
    """Rewrite the checkpoints of run folders written before grimgep 0.2 (pickled scikit-learn
    objects) as tensors and arrays, so they load again; the old files are kept as *.v01.pt."""

    run_dirs: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Run folders (or sweep folders: every run folder under them)."""
    trust: bool = False
    """Required: the old checkpoints are unpickled, which can run code. Pass it only for folders you trust."""


def upgrade_main(argv: list[str]) -> None:
    from grimgep.training import runs, upgrade

    cmd = tyro.cli(UpgradeCommand, args=argv, prog="grimgep upgrade")
    folders = []
    for p in cmd.run_dirs:
        found = [p] if (p / runs.CONFIG).exists() else sorted(c.parent for c in p.rglob(runs.CONFIG))
        if not found:
            raise FileNotFoundError(f"{p} holds no run folder (no {runs.CONFIG})")
        folders += found
    for run_dir in folders:
        done = upgrade.upgrade_run(run_dir, cmd.trust)
        print(f"{run_dir}: " + (", ".join(f"{d.name} upgraded" for d in done) if done else "nothing to upgrade"))


@dataclasses.dataclass
class ArchiveCommand:
    """Copy a sweep's finished runs without their checkpoints (config, metrics and cluster logs packed
    with xz, DONE) and its sweep.json into DEST, where they outlive the machine; with --restore, copy an
    archive back into a sweep folder, whose command then skips those runs; with --compact, pack an archive
    written with plain logs in place. Never overwrites a differing run file."""

    source: Annotated[pathlib.Path, tyro.conf.Positional]
    """The sweep folder (with --restore: the archive; with --compact: the archive to convert)."""
    dest: Annotated[pathlib.Path | None, tyro.conf.Positional] = None
    """The archive folder (with --restore: the sweep folder; none with --compact)."""
    restore: bool = False
    """Copy the archive SOURCE back into the sweep folder DEST, logs plain."""
    compact: bool = False
    """Convert the archive SOURCE, written with plain logs, to packed logs in place."""
    histories_every: int = 25
    """Keep clusters.jsonl's per-cluster ALP histories every this many epochs, and at the last (1: all)."""


def archive_main(argv: list[str]) -> None:
    from grimgep.suite import archive

    cmd = tyro.cli(ArchiveCommand, args=argv, prog="grimgep archive")
    if cmd.compact:
        if cmd.dest is not None or cmd.restore:
            raise ValueError("--compact converts the archive SOURCE in place: give no DEST and no --restore")
        print(archive.compact(cmd.source, cmd.histories_every).summary())
        return
    if cmd.dest is None:
        raise ValueError("give DEST: the archive folder (with --restore: the sweep folder)")
    if cmd.restore:
        rep = archive.restore(cmd.source, cmd.dest)
    else:
        rep = archive.archive(cmd.source, cmd.dest, cmd.histories_every)
    print(rep.summary())


@dataclasses.dataclass
class ReportCommand:
    """The paper's statements checked on a sweep's run folders: the TV share of goals, goals and stored
    states outside the start room, test performance (mean ± std, Welch p against each method's reference,
    IQM with its bootstrap interval), the clusters' TV isolation and room purity; then per seed."""

    paths: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Sweep folders, method folders or run folders (searched recursively)."""
    start_room: str | None = None
    """The room every episode starts in (default from the env: `tv_room` for Explore3D, `start` for PlaygroundRGB)."""
    room: tuple[str, ...] = ()
    """Also the share of goals in these rooms (e.g. `object tv` in 2D)."""
    last: int = 20
    """Epochs of the late window."""
    recent: int = 10
    """Evaluations averaged for the recent performance (the last ones up to the table epoch)."""
    out: pathlib.Path | None = None
    """Also write statements.md into this folder."""
    overwrite: bool = False
    """Replace an existing statements.md."""


def report_main(argv: list[str]) -> None:
    from grimgep.suite import report

    cmd = tyro.cli(ReportCommand, args=argv, prog="grimgep report")
    text = report.report(list(cmd.paths), cmd.start_room, cmd.last, cmd.room, cmd.recent)
    _print_and_write(text, cmd.out, "statements.md", cmd.overwrite)


def _print_and_write(text: str, out: pathlib.Path | None, name: str, overwrite: bool) -> None:
    """Print a report's Markdown, and write it as ``out/name`` when ``out`` is given (refused over a file
    unless ``overwrite``)."""
    print(text, end="")
    if out is not None:
        _check_out([out / name], overwrite)
        out.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
        print(f"wrote {out / name}")


@dataclasses.dataclass
class ChainCommand:
    """The chain from stored states to exploration, link by link, per run and window of epochs, from the
    logs alone: stored states outside the start room, the clusters that hold them, the bandit's weight on
    them, goals outside, episodes leaving given their goal's room, and the clusters' ALP against its null."""

    paths: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Sweep folders, method folders or run folders (searched recursively)."""
    window: int = 150
    """Epochs per window."""
    start_room: str | None = None
    """The room every episode starts in (default from the env: `tv_room` for Explore3D, `start` for PlaygroundRGB)."""
    out: pathlib.Path | None = None
    """Also write chain.md into this folder."""
    overwrite: bool = False
    """Replace an existing chain.md."""


def chain_main(argv: list[str]) -> None:
    from grimgep.suite import chain

    cmd = tyro.cli(ChainCommand, args=argv, prog="grimgep chain")
    _print_and_write(chain.chain(list(cmd.paths), cmd.window, cmd.start_room), cmd.out, "chain.md", cmd.overwrite)


@dataclasses.dataclass
class RoomsCommand:
    """Where each run's agent went: the rooms of the states in its replay buffer at its last checkpoint
    (states per room, stored episodes leaving the start room, and reaching each --room)."""

    paths: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    """Run folders with a checkpoint (a sweep's, not an archive's), or sweep folders holding them."""
    room: tuple[str, ...] = ()
    """Also the share of stored episodes reaching these rooms (e.g. `object` in 2D)."""
    out: pathlib.Path | None = None
    """Also write the table into this Markdown file."""
    overwrite: bool = False
    """Replace an existing --out file."""


def rooms_main(argv: list[str]) -> None:
    from grimgep.suite import rooms

    cmd = tyro.cli(RoomsCommand, args=argv, prog="grimgep rooms")
    text = rooms.rooms_table(rooms.checkpointed_runs(cmd.paths), cmd.room)
    print(text, end="")
    if cmd.out is not None:
        _check_out([cmd.out], cmd.overwrite)
        cmd.out.parent.mkdir(parents=True, exist_ok=True)
        cmd.out.write_text(text)
        print(f"wrote {cmd.out}")


def rollout_main(argv: list[str]) -> None:
    rollout.main(tyro.cli(rollout.RolloutConfig, args=argv, prog="grimgep rollout"))


class Subcommand(NamedTuple):
    """One ``grimgep`` subcommand: what the usage line says of it, the function that runs it on its
    arguments, and the exceptions besides :func:`user_errors` that are the user's to fix there."""

    help: str
    run: Callable[[list[str]], None]
    user_errors: tuple[type[BaseException], ...] = ()


def subcommands() -> dict[str, Subcommand]:
    """Every subcommand, in the order of the usage text (presets and experiments read when asked)."""
    return {
        "train": Subcommand("train one agent (presets: " + ", ".join(config_mod.PRESETS) + ")", train_main),
        "sweep": Subcommand(
            "an experiment's methods x seeds, on Ray or a local pool (" + ", ".join(experiments.EXPERIMENTS) + ")",
            sweep_main,
        ),
        "plot": Subcommand(
            "figures (PNG, PDF) from run folders, Welch-test dots against references", plot_main, (KeyError,)
        ),
        "table": Subcommand("the paper's Table 1 (Markdown, LaTeX) from run folders", table_main, (KeyError,)),
        "report": Subcommand(
            "the paper's statements checked on run folders (TV share, rooms, performance), per method and seed",
            report_main,
            (KeyError,),
        ),
        "chain": Subcommand(
            "the chain from stored states to exploration, link by link (supply, clusters, bandit, goals, "
            "reaching, ALP signal), per run and window of epochs",
            chain_main,
            (KeyError,),
        ),
        "rooms": Subcommand(
            "where each run's agent went: the rooms of its stored states, from its checkpoint", rooms_main
        ),
        "gallery": Subcommand("PNG grid of a GRIMGEP checkpoint's clusters", gallery_main),
        "bandit": Subcommand(
            "figure of a GRIMGEP run's cluster ALPs and bandit probabilities over epochs", bandit_main
        ),
        "eval": Subcommand(
            "evaluate a checkpoint on the test goals; final frames next to goals (PNG), --video: videos", eval_main
        ),
        "rollout": Subcommand("random-policy rollout: PNG strip and goal-category counts", rollout_main),
        "upgrade": Subcommand("rewrite the checkpoints of run folders from before grimgep 0.2 (--trust)", upgrade_main),
        "archive": Subcommand(
            "a sweep's finished runs without checkpoints, to keep elsewhere; --restore brings them back", archive_main
        ),
    }


def version() -> str:
    """``grimgep X.Y.Z``: the installed distribution's version (``importlib.metadata``)."""
    from importlib import metadata

    try:
        return f"grimgep {metadata.version('grimgep')}"
    except metadata.PackageNotFoundError:  # sources on sys.path without an install
        return "grimgep unknown (not installed: pip install -e .)"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ("--version", "-V"):
        print(version())
        return None
    table = subcommands()
    if argv and argv[0] in table:
        name, sub = argv[0], table[argv[0]]
        try:  # the one place a user's error becomes a one-line message (GRIMGEP_TRACEBACK=1: the traceback)
            return sub.run(argv[1:])
        except user_errors(*sub.user_errors) as e:
            raise SystemExit(f"grimgep {name}: error: {e}") from None
    print("usage: grimgep {" + ",".join(table) + "} [--help]\n       grimgep --version\n")
    for k, v in table.items():
        print(f"  {k:10s} {v.help}")
    if argv and argv[0] not in ("-h", "--help"):
        print(f"\nunknown command {argv[0]!r}", file=sys.stderr)
        raise SystemExit(2)


if __name__ == "__main__":
    main()
