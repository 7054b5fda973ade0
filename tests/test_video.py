"""Episode videos: the frames composed (hand-checked layout), the MP4 / WebP / GIF files read back,
the kept evaluation episodes, and ``grimgep eval --video`` on a tiny GRIMGEP run (its results are
``eval``'s and the logged metric; buffer goals are the run's next epoch; bad input is refused and
leaves nothing behind), and on a foreign env of the user's."""

from __future__ import annotations

import dataclasses
import io
import json
import pathlib
import shutil
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

from grimgep.suite import evaluation, video
from grimgep.training import config, runs
from grimgep.training import episode_video as ev
from grimgep.training.collect import Episodes, episode_frames
from grimgep.training.lifecycle import train
from grimgep.training.loop import Trainer
from grimgep.training.resolve import resolve

CLI = [sys.executable, "-m", "grimgep.cli"]


def clip(length: int = 5, T: int = 7, h: int = 16, passed: bool | None = True) -> ev.EpisodeClip:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (T + 1, h, h, 3), dtype=np.uint8)
    goal = np.full((h, h, 3), 17, np.uint8)
    return ev.EpisodeClip("goal 3", goal, frames, length, np.linspace(2.0, 0.5, T + 1), "score 1.00", passed)


# -- composing frames ------------------------------------------------------------------------------
def test_frames_show_the_goal_beside_each_step_then_hold_the_last():
    c = clip()
    s = ev.scale_for(16, 16)
    assert s == 12  # 16 px scaled to at least 192
    out = ev.video_frames(c, hold=3)
    assert out.shape[0] == c.length + 1 + 3 and out.dtype == np.uint8
    assert out.shape[1] % 2 == 0 and out.shape[2] % 2 == 0
    bar, gap = 36, 6  # the layout of video_frames: title bar, gap between panels
    view_x = 2 * gap + 16 * s
    for i, t in enumerate([0, 1, 2, 3, 4, 5, 5, 5, 5]):
        goal_panel = out[i, bar : bar + 16 * s, gap : gap + 16 * s]
        view = out[i, bar : bar + 16 * s, view_x : view_x + 16 * s]
        np.testing.assert_array_equal(goal_panel, c.goal.repeat(s, 0).repeat(s, 1))
        np.testing.assert_array_equal(view, c.frames[t].repeat(s, 0).repeat(s, 1))
    caption = slice(bar + 16 * s + 21, bar + 16 * s + 36)  # the result's line
    assert (out[: c.length, caption] == 255).all()  # no result before the last step
    assert (out[c.length :, caption] != 255).any(axis=(1, 2, 3)).all()  # then on every held frame
    green = np.all(out[c.length, caption] == ev.GREEN, axis=-1).sum()
    assert green > 20  # the result in green: it passed
    red = ev.video_frames(clip(passed=False), hold=0)[-1, caption]
    assert np.all(red == ev.RED, axis=-1).sum() > 20 and not np.all(red == ev.GREEN, axis=-1).any()


def test_the_step_and_distance_change_the_caption():
    out = ev.video_frames(clip(), hold=0)
    steps = out[:, 36 + 16 * 12 + 2 : 36 + 16 * 12 + 20]
    assert all((steps[t] != steps[t + 1]).any() for t in range(len(out) - 1))


def test_clip_refuses_frames_that_do_not_fit():
    with pytest.raises(ValueError, match="must be"):
        ev.EpisodeClip("x", np.zeros((8, 8, 3), np.uint8), np.zeros((4, 9, 8, 3), np.uint8), 2, np.zeros(4), "r")
    with pytest.raises(ValueError, match="must fit"):
        ev.EpisodeClip("x", np.zeros((8, 8, 3), np.uint8), np.zeros((4, 8, 8, 3), np.uint8), 4, np.zeros(4), "r")


# -- files read back -------------------------------------------------------------------------------
def test_mp4_is_h264_with_every_frame(tmp_path):
    frames = ev.video_frames(clip(), hold=2)
    path = tmp_path / "v.mp4"
    ev.write_mp4(frames, path)
    back, fps, codec = ev.read_mp4(path)
    assert codec == "h264" and fps == ev.FPS and back.shape == frames.shape
    err = np.abs(back.astype(int) - frames.astype(int)).mean(axis=(1, 2, 3))
    assert err.max() < 12  # lossy, but each decoded frame is its own (random frames differ by ~85)
    other = np.abs(back[1:].astype(int) - frames[:-1].astype(int)).mean(axis=(1, 2, 3))
    assert other[: clip().length].min() > 3 * err.max()
    with pytest.raises(ValueError, match="even"):
        ev.write_mp4(np.zeros((2, 9, 8, 3), np.uint8), tmp_path / "odd.mp4")


@pytest.mark.parametrize("suffix", [".webp", ".gif"])
def test_animations_keep_every_kth_frame_and_the_last(tmp_path, suffix):
    frames = ev.video_frames(clip(length=7), hold=0)  # 8 frames, each different (held ones repeat: merged)
    path = tmp_path / f"a{suffix}"
    ev.write_animation(frames, path, every=3, shrink=2)
    img = Image.open(path)
    assert img.n_frames == 4  # frames 0, 3, 6 and the last (7)
    assert img.size == (frames.shape[2] // 2, frames.shape[1] // 2)
    gif = Image.open(io.BytesIO(ev.gif_bytes(frames)))
    assert gif.n_frames == len(frames) and gif.size == (frames.shape[2], frames.shape[1])
    with pytest.raises(ValueError, match="gif or .webp"):
        ev.write_animation(frames, tmp_path / "a.png")


def test_contact_sheet_borders_each_clip_by_its_result():
    clips = [clip(passed=True), clip(passed=False), clip(passed=None)]
    sheet = np.asarray(ev.contact_sheet(clips, per_row=2, scale=2))
    cell_w, cell_h, pad = 2 * 32 + 12, 32 + 44, 8
    assert sheet.shape[:2] == (2 * (cell_h + pad) + pad, 2 * (cell_w + pad) + pad)
    for k, color in enumerate([ev.GREEN, ev.RED, ev.GREY]):
        r, c = divmod(k, 2)
        x, y = pad + c * (cell_w + pad), pad + r * (cell_h + pad)
        assert tuple(sheet[y + 1, x + 1]) == color
        np.testing.assert_array_equal(sheet[y + 4 : y + 36, x + 4 : x + 36], clips[k].goal.repeat(2, 0).repeat(2, 1))
        final = clips[k].frames[clips[k].length].repeat(2, 0).repeat(2, 1)
        np.testing.assert_array_equal(sheet[y + 4 : y + 36, x + 40 : x + 72], final)


def test_goal_source_parses_test_and_buffer_k():
    assert video.GoalSource.parse("test") == video.GoalSource()
    assert video.GoalSource.parse("buffer:12").buffer == 12
    for bad in ("buffer", "buffer:0", "buffer:x", "tests", "buffer:-1"):
        with pytest.raises(ValueError, match="buffer:K"):
            video.GoalSource.parse(bad)


def test_episode_frames_distances_equal_a_loop():
    rng = np.random.default_rng(1)
    n, T, L = 3, 4, 5
    lat = rng.normal(size=(n, T + 1, L)).astype(np.float32)
    z_goal = rng.normal(size=(n, L)).astype(np.float32)
    ep = Episodes(
        rng.integers(0, 255, (n, T + 1, 4, 4, 3), dtype=np.uint8),
        np.zeros((n, T, 2), np.float32),
        lat,
        np.array([4, 2, 4]),
        np.zeros(n, bool),
        None,
        None,
    )
    got = episode_frames(ep, z_goal, 2)
    assert len(got) == 2 and got.lengths.tolist() == [4, 2]
    for i in range(2):
        for t in range(T + 1):
            assert got.distances[i, t] == pytest.approx(float(np.sqrt(((lat[i, t] - z_goal[i]) ** 2).sum())), rel=1e-6)
    ep.latents = None
    with pytest.raises(ValueError, match="no latents"):
        episode_frames(ep, z_goal, 1)


# -- on a tiny GRIMGEP run -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def grim_run(tmp_path_factory) -> pathlib.Path:
    cfg = config.tiny()
    cfg = dataclasses.replace(cfg, epochs=3, sampler=dataclasses.replace(cfg.sampler, name="grim-countbased"))
    path = tmp_path_factory.mktemp("runs") / "grim"
    train(cfg, path, progress=False)
    return path


@pytest.mark.integration
def test_videos_results_are_evals_and_the_logged_metric(grim_run, tmp_path):
    last = runs.read_metrics(grim_run / runs.METRICS)[-1]
    epoch, results = evaluation.evaluate_checkpoint(grim_run, progress=False)
    assert sum(r.success.sum() for r in results) > 0, "the fixture run reaches no test goal: 0 = 0 proves little"
    got_epoch, sets, kept = video.eval_videos(grim_run, tmp_path, progress=False)
    assert got_epoch == epoch == 3 and [s.name for s in sets] == [r.name for r in results]
    for vs, res, again in zip(sets, results, kept):
        index = json.loads(vs.index.read_text())
        scores = [c["score"] for c in index["clips"]]
        assert scores == res.success.tolist() == vs.scores  # every goal's, in order
        assert np.mean(scores) == float(last[f"test_{res.name}"])  # the logged value, exactly
        np.testing.assert_array_equal(again.final_images, res.final_images)
        ep = again.episodes
        assert len(ep) == len(res.success)
        np.testing.assert_array_equal(ep.obs[np.arange(len(ep)), ep.lengths], res.final_images)  # the episodes scored
        assert Image.open(vs.sheet).size[0] > 5 * 2 * 48
        assert [c.result for c in vs.clips] == [ev.score_text(s, "success") for s in scores]  # the env's name
        for c, files in zip(index["clips"][:2], vs.files[:2]):  # two decoded in full
            frames, _, codec = ev.read_mp4(files["mp4"])
            assert codec == "h264" and len(frames) == c["length"] + 1 + round(ev.HOLD_SECONDS * ev.FPS)
            webp = Image.open(files["webp"])  # every second step, half size
            assert webp.n_frames > c["length"] // 4 and webp.size == (frames.shape[2] // 2, frames.shape[1] // 2)
        assert all(p.stat().st_size < 2_000_000 for fp in vs.files for p in fp.values())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


@pytest.mark.integration
def test_buffer_goals_are_the_runs_next_epoch(grim_run, tmp_path):
    """``--goals buffer:K`` with K = the run's envs: the goals and episodes of its next epoch, as a
    resumed run collects them; K past that: more batches, K clips."""
    run = tmp_path / "copy"
    shutil.copytree(grim_run, run, ignore=shutil.ignore_patterns(runs.LOCK))
    with Trainer(resolve(config.load(run / runs.CONFIG)), run) as tr:
        tr.load_state_dict(runs.load_checkpoint(run))
        n = tr.parts.collector.n
        tr.phases.begin_epoch(tr.phases.epoch + 1)
        got = tr.phases.collect()
    epoch, clips = video.buffer_clips(grim_run, n, progress=False)
    assert epoch == 3 and len(clips) == n
    for i, c in enumerate(clips):
        np.testing.assert_array_equal(c.goal, got.goal_images[i])
        np.testing.assert_array_equal(c.frames, got.episodes.obs[i])
        assert c.length == got.episodes.lengths[i] and c.passed is None
        assert f"state {got.goal_idx[i]}" in c.title
    _, more = video.buffer_clips(grim_run, n + 2, progress=False)
    assert len(more) == n + 2
    np.testing.assert_array_equal(more[0].frames, clips[0].frames)
    r = subprocess.run(
        [*CLI, "eval", str(grim_run), "--video", "--goals", "buffer:2", "--out", str(tmp_path / "v")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "buffer: 2 videos (epoch 3)" in r.stdout
    index = json.loads((tmp_path / "v" / "eval-epoch3-buffer2-videos.json").read_text())
    assert [c["score"] for c in index["clips"]] == [None, None]
    assert "buffer goals" in r.stderr  # the progress bars


@pytest.mark.integration
def test_bad_input_is_refused_and_leaves_nothing(grim_run, tmp_path, monkeypatch):
    def cli(*args):
        return subprocess.run([*CLI, "eval", *map(str, args)], capture_output=True, text=True)

    r = cli(tmp_path / "nope", "--video")
    assert r.returncode != 0 and "nope does not exist" in r.stderr
    no_ckpt = tmp_path / "no_ckpt"
    no_ckpt.mkdir()
    shutil.copy(grim_run / runs.CONFIG, no_ckpt / runs.CONFIG)
    r = cli(no_ckpt, "--video")
    assert r.returncode != 0 and "has no checkpoint.pt" in r.stderr and "needs the trained agent" in r.stderr
    no_env = tmp_path / "no_env"  # a run whose env cannot be made here (its package missing, say)
    shutil.copytree(grim_run, no_env, ignore=shutil.ignore_patterns(runs.LOCK))
    cfg = json.loads((no_env / runs.CONFIG).read_text())
    (no_env / runs.CONFIG).write_text(json.dumps({**cfg, "env_id": "NoSuchEnv-v0"}))
    for goals in ("test", "buffer:2"):
        r = cli(no_env, "--video", "--goals", goals, "--out", tmp_path / "e")
        assert r.returncode != 0 and "unknown env id 'NoSuchEnv-v0'" in r.stderr, r.stderr
    assert not (tmp_path / "e").exists()
    for args, says in [
        (("--video", "--goals", "buffer:0"), "buffer:K"),
        (("--video", "--first", "0"), "--first 0"),
        (("--first", "2"), "add --video"),
        (("--video", "--video-formats", "avi"), "choose among mp4, webp, gif"),
        (("--video", "--goals", "buffer:2", "--test-sets", "start"), "leave it out"),
    ]:
        r = cli(grim_run, *args, "--out", tmp_path / "o")
        assert r.returncode != 0 and says in r.stderr, (args, r.stderr)
    assert not (tmp_path / "o").exists()
    # a file in the way: refused before any is written, and kept as it was
    out = tmp_path / "taken"
    out.mkdir()
    (out / "eval-epoch3-start-goal001.mp4").write_text("mine")
    r = cli(grim_run, "--video", "--first", "2", "--test-sets", "start", "--out", out)
    assert r.returncode != 0 and "--overwrite" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["eval-epoch3-start-goal001.mp4"]
    assert (out / "eval-epoch3-start-goal001.mp4").read_text() == "mine"
    # a failure while writing: nothing half-written
    calls, real = [], ev.write_mp4

    def failing(frames, path, **kw):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        real(frames, path, **kw)

    monkeypatch.setattr(ev, "write_mp4", failing)
    with pytest.raises(OSError, match="disk full"):
        video.eval_videos(grim_run, tmp_path / "half", first=3, test_sets=("start",), progress=False)
    assert list((tmp_path / "half").iterdir()) == []


# -- a foreign env of the user's (docs/extending/environment.md's Lamp) ----------------------------
class PlainLamp(gym.Env):
    """A light spot moving left or right on a 32 x 32 image (no test goals)."""

    observation_space = gym.spaces.Box(0, 255, (32, 32, 3), np.uint8)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = int(self.np_random.integers(2, 30))
        return self.render_x(self.x), {}

    def step(self, action):
        self.x = int(np.clip(self.x + (int(action) - 1) * 2, 2, 29))
        return self.render_x(self.x), 0.0, False, False, {}

    @staticmethod
    def render_x(x):
        img = np.full((32, 32, 3), 40, np.uint8)
        img[12:20, x - 2 : x + 3] = (255, 220, 90)
        return img


class Lamp(PlainLamp):
    """With a test set (an Evaluator): reach x = 6 or x = 26 (within 2 pixels)."""

    test_set_names = ("ends",)

    def test_states(self, name):
        return [6, 26]

    def render_state(self, state):
        return self.render_x(state)

    def get_state(self):
        return self.x

    def evaluate(self, goals, finals):
        return np.array([float(abs(g - f) <= 2) for g, f in zip(goals, finals)])


@pytest.mark.integration
def test_a_foreign_env_gets_videos_of_test_and_buffer_goals(tmp_path):
    def lamp():
        return gym.wrappers.TimeLimit(Lamp(), max_episode_steps=20)

    def plain():
        return gym.wrappers.TimeLimit(PlainLamp(), max_episode_steps=20)

    cfg = dataclasses.replace(config.tiny(), env_id="lamp", epochs=1, test_sets=("ends",))
    train(cfg, tmp_path / "lamp", progress=False, env=lamp)
    epoch, sets, results = video.eval_videos(tmp_path / "lamp", progress=False, env=lamp)
    assert [len(s.clips) for s in sets] == [2] and sets[0].scores == results[0].success.tolist()
    assert all(c.frames.shape[1:] == (48, 48, 3) for c in sets[0].clips)  # what the policy saw (resized)
    assert sets[0].clips[0].result.startswith("score ")  # an env without a score_name
    _, sets, _ = video.eval_videos(tmp_path / "lamp", goals=video.GoalSource(3), progress=False, env=lamp)
    assert len(sets[0].clips) == 3
    cfg = dataclasses.replace(cfg, test_sets=())
    train(cfg, tmp_path / "plain", progress=False, env=plain)
    with pytest.raises(ValueError, match="offers no test goals.*buffer:K"):
        video.eval_videos(tmp_path / "plain", tmp_path / "v", progress=False, env=plain)
    assert not (tmp_path / "v").exists()
    _, sets, _ = video.eval_videos(tmp_path / "plain", tmp_path / "v", video.GoalSource(2), progress=False, env=plain)
    assert len(sets[0].clips) == 2


def test_long_titles_are_cut_to_fit():
    from PIL import ImageDraw

    draw, font = ImageDraw.Draw(Image.new("RGB", (10, 10))), ev._font(12)
    assert ev.fit_text(draw, "short", font, 200) == "short"
    cut = ev.fit_text(draw, "buffer goal 0 (state 57219, barrel, starry_night, bench, room tv_room)", font, 120)
    assert cut.endswith("…") and draw.textlength(cut, font=font) <= 120 < draw.textlength(cut + "xx", font=font)
