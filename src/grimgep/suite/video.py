"""Videos of a run's episodes (``grimgep eval RUN --video``): its test episodes, or the goals its own
sampler sets itself (``--goals buffer:K``).

Test episodes are the evaluator's own (:func:`grimgep.suite.evaluation.evaluate_checkpoint`, which
keeps their frames): the same env seeds and deterministic policy, so each video's result is the
score ``grimgep eval`` prints and the run logged at that epoch. Buffer goals are the run's next
epoch as training would run it (:meth:`grimgep.training.epoch.EpochPhases.collect` on the restored
checkpoint: its generator, its sampler, the stochastic policy, training's env seeds): the first
``n_envs`` of them are exactly the goals and episodes the run's next epoch starts with.

Files go into a hidden folder of the output folder first and are moved into place only when every
one is written, so a failure leaves nothing half-written behind.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import tempfile
from collections.abc import Callable

import numpy as np

from grimgep.envs.adapters import EnvFactory
from grimgep.extras import require
from grimgep.training import episode_video as ev
from grimgep.training import runs
from grimgep.training.collect import EpisodeFrames, TestSetResult, episode_frames
from grimgep.training.episode_video import test_clips

#: Video formats ``--video-formats`` accepts: the MP4 to watch, the GIF or WebP for pages.
FORMATS = ("mp4", "webp", "gif")


@dataclasses.dataclass(frozen=True)
class GoalSource:
    """Where the videos' goals come from: the run's test sets, or ``k`` goals of its own sampler."""

    buffer: int | None = None
    """None: the test sets' goals; k: k goals drawn by the run's sampler from its buffer."""

    @classmethod
    def parse(cls, text: str) -> GoalSource:
        """``test`` or ``buffer:K`` (K >= 1)."""
        if text == "test":
            return cls()
        head, sep, k = text.partition(":")
        if head == "buffer" and sep and k.isdigit() and int(k) >= 1:
            return cls(int(k))
        raise ValueError(
            f"--goals {text!r}: give `test` (the run's test goals) or `buffer:K` (K >= 1 goals of its sampler)"
        )

    @property
    def name(self) -> str:
        return "test" if self.buffer is None else f"buffer{self.buffer}"


@dataclasses.dataclass
class VideoSet:
    """The videos of one test set (or of the buffer goals), as written."""

    name: str
    """The test set, or ``buffer``."""
    clips: list[ev.EpisodeClip]
    scores: list[float | None]
    """Each clip's score (the evaluator's; None for a buffer goal)."""
    files: list[dict[str, pathlib.Path]]
    """Each clip's file per format."""
    sheet: pathlib.Path
    index: pathlib.Path
    """The JSON index: every clip's goal, score, length, final distance and files."""


def _goal_description(truth, goal_idx: np.ndarray, i: int) -> str:
    """A buffer goal's ground truth in words (``tv_on``, the room), '' without any."""
    if truth is None or goal_idx[i] < 0:
        return ""
    words = [truth.categories[int(truth.categories_of(goal_idx[i : i + 1])[0])]]
    labels = truth.labels_of(goal_idx[i : i + 1])[0]
    words += [n for n, on in zip(truth.label_names, labels) if on and n not in words]
    if truth.room_names:
        room = truth.room_names[int(truth.rooms_of(goal_idx[i : i + 1])[0])]
        words += [f"room {room}"]
    return ", ".join(words)


def buffer_clips(
    run_dir: pathlib.Path,
    k: int,
    device: str | None = None,
    progress: bool = True,
    env: EnvFactory | None = None,
    before: Callable[[int], None] | None = None,
) -> tuple[int, list[ev.EpisodeClip]]:
    """``(epoch, clips)``: ``k`` goals drawn by the run's own sampler at its checkpoint and the
    episodes towards them, as the run's next epochs would collect them (see the module's doc);
    ``env``: the factory of a user's env the run was trained with in Python; ``before(epoch)``: called
    once the checkpoint is read, before any env starts (to refuse early)."""
    from tqdm import tqdm

    from grimgep.training import config as config_mod
    from grimgep.training.loop import Trainer
    from grimgep.training.resolve import resolve

    run_dir = check_run_dir(run_dir)
    cfg = config_mod.load(run_dir / runs.CONFIG, validate=False)
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    checkpoint = runs.load_checkpoint(run_dir, "cpu")  # before any env starts
    if before is not None:
        before(int(checkpoint["epoch"]))
    run = resolve(cfg, env)
    try:
        with Trainer(run, run_dir) as tr:
            tr.load_state_dict(checkpoint)
            del checkpoint
            ph, clips = tr.phases, []
            epoch = ph.epoch
            with tqdm(total=k, desc="buffer goals", unit="goal", disable=not progress) as bar:
                while len(clips) < k:
                    ph.begin_epoch(ph.epoch + 1)
                    got = ph.collect()  # the next epoch's goals and episodes, as training collects them
                    frames = episode_frames(got.episodes, ph.encode(got.goal_images), len(got.goal_images))
                    for i in range(min(len(frames), k - len(clips))):
                        clips.append(buffer_clip(len(clips), got.goal_idx, got.goal_images, frames, i, tr.parts.truth))
                        bar.update(1)
            return epoch, clips
    finally:
        run.close()


def buffer_clip(n: int, goal_idx, goal_images, frames: EpisodeFrames, i: int, truth) -> ev.EpisodeClip:
    """Clip ``n`` of the buffer goals: batch entry ``i``, titled by its stored state and ground truth."""
    what = _goal_description(truth, goal_idx, i)
    state = f"state {int(goal_idx[i])}" if goal_idx[i] >= 0 else "probe goal"
    title = f"buffer goal {n} ({state}{', ' + what if what else ''})"
    d = frames.distances[i]
    result = f"final distance {d[frames.lengths[i]]:.2f} (start {d[0]:.2f})"
    return ev.EpisodeClip(title, goal_images[i], frames.obs[i], int(frames.lengths[i]), d, result, None)


def check_run_dir(run_dir: pathlib.Path) -> pathlib.Path:
    """A run folder (:func:`grimgep.suite.evaluation.run_folder`) that holds a checkpoint, or a clear
    error saying what to do."""
    from grimgep.suite.evaluation import run_folder

    run_dir = run_folder(run_dir)
    if not (run_dir / runs.CHECKPOINT).exists():
        raise FileNotFoundError(
            f"{run_dir} has no {runs.CHECKPOINT}: a video needs the trained agent; train (or resume) the run "
            "until its first checkpoint (--checkpoint-every)"
        )
    return run_dir


def check_formats(formats: tuple[str, ...]) -> tuple[str, ...]:
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"--video-formats {' '.join(formats) or '(none)'}: choose among {', '.join(FORMATS)}")
    if "mp4" in formats:
        require("av", "video")  # before any episode runs
    return tuple(dict.fromkeys(formats))


def planned_files(out: pathlib.Path, stem: str, n: int, formats: tuple[str, ...]) -> list[pathlib.Path]:
    """Every file one set's videos will write: its clips', the contact sheet, the index."""
    clips = [out / f"{stem}-goal{i:03d}.{f}" for i in range(n) for f in formats]
    return [*clips, out / f"{stem}-sheet.png", out / f"{stem}-videos.json"]


def write_set(
    name: str,
    clips: list[ev.EpisodeClip],
    scores: list[float | None],
    out: pathlib.Path,
    stem: str,
    formats: tuple[str, ...],
    progress: bool = True,
    overwrite: bool = False,
) -> VideoSet:
    """Write one set's clips (each format), contact sheet and JSON index into ``out``, all or none."""
    from tqdm import tqdm

    runs.refuse_existing(planned_files(out, stem, len(clips), formats), overwrite)
    out.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{stem}-", dir=out))
    try:
        files: list[dict[str, pathlib.Path]] = []
        for i, clip in enumerate(tqdm(clips, desc=f"videos {name}", unit="video", disable=not progress)):
            frames = ev.video_frames(clip)
            paths = {}
            for f in formats:
                path = tmp / f"{stem}-goal{i:03d}.{f}"
                if f == "mp4":
                    ev.write_mp4(frames, path)
                else:  # the page's: every second frame, half size
                    ev.write_animation(frames, path, every=2, shrink=2)
                paths[f] = out / path.name
            files.append(paths)
        ev.contact_sheet(clips).save(tmp / f"{stem}-sheet.png")
        index = {
            "set": name,
            "clips": [
                {
                    "title": c.title,
                    "score": s,
                    "length": c.length,
                    "start_distance": float(c.distances[0]),
                    "final_distance": float(c.distances[c.length]),
                    "files": {f: p.name for f, p in fp.items()},
                }
                for c, s, fp in zip(clips, scores, files, strict=True)
            ],
        }
        (tmp / f"{stem}-videos.json").write_text(json.dumps(index, indent=1) + "\n")
        for p in sorted(tmp.iterdir()):  # every file is written: move them into place
            p.replace(out / p.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return VideoSet(name, clips, scores, files, out / f"{stem}-sheet.png", out / f"{stem}-videos.json")


def eval_videos(
    run_dir: pathlib.Path,
    out: pathlib.Path | None = None,
    goals: GoalSource = GoalSource(),
    first: int | None = None,
    test_sets: tuple[str, ...] = (),
    formats: tuple[str, ...] = ("mp4", "webp"),
    device: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    env: EnvFactory | None = None,
) -> tuple[int, list[VideoSet], list[TestSetResult]]:
    """Videos of a run's checkpoint into ``out`` (default: the run folder): of the first ``first``
    goals of each test set (default: all), or of ``goals.buffer`` goals its sampler draws. Returns
    ``(epoch, the sets written, the test sets' results)`` (no results for buffer goals). ``env``: the
    factory of a user's env the run was trained with in Python (default: the run's ``env_id``)."""
    from grimgep.suite import evaluation

    run_dir = check_run_dir(run_dir)
    formats = check_formats(formats)
    if first is not None and first < 1:
        raise ValueError(f"--first {first}: give at least 1 (or leave it out for every goal)")
    out = pathlib.Path(out or run_dir)
    if goals.buffer is not None:
        if test_sets:
            raise ValueError("--test-sets names test goals: leave it out with --goals buffer:K")

        def stem_of(epoch: int) -> str:
            return f"eval-epoch{epoch}-{goals.name}"

        def free(epoch: int) -> None:  # the files are free before any episode runs
            runs.refuse_existing(planned_files(out, stem_of(epoch), goals.buffer, formats), overwrite)

        epoch, clips = buffer_clips(run_dir, goals.buffer, device, progress, env, before=free)
        stem = stem_of(epoch)
        return epoch, [write_set("buffer", clips, [None] * len(clips), out, stem, formats, progress, overwrite)], []
    keep = 10**9 if first is None else first
    epoch, results = evaluation.evaluate_checkpoint(run_dir, test_sets, device, progress, keep=keep, env=env)
    stems = {res.name: f"eval-epoch{epoch}-{res.name}" for res in results}
    for res in results:  # every set's files are free before any is written
        runs.refuse_existing(planned_files(out, stems[res.name], len(res.episodes), formats), overwrite)
    sets = []
    for res in results:
        scores = [float(s) for s in res.success[: len(res.episodes)]]
        sets.append(write_set(res.name, test_clips(res), scores, out, stems[res.name], formats, progress, overwrite))
    return epoch, sets, results


__all__ = ["FORMATS", "GoalSource", "VideoSet", "buffer_clips", "eval_videos", "write_set"]
