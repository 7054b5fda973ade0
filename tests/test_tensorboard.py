"""TensorBoard events of a run (``--tensorboard``): tags, values equal to metrics.csv, images, the
bandit, and a resumed run's purge of events past its checkpoint."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grimgep.training import config as config_mod
from grimgep.training import runs, train
from grimgep.training.tensorboard import TB_DIR, image_grid, scalar_tag


def events(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / TB_DIR), size_guidance={"scalars": 0, "images": 0, "histograms": 0})
    acc.Reload()
    return acc


def test_scalar_tags_group_columns_by_their_prefix():
    assert scalar_tag("time_sac") == "time/sac"
    assert scalar_tag("test_success") == "test/success"
    assert scalar_tag("goal_share_tv_on") == "goal_share/tv_on"
    assert scalar_tag("goal_frac_start") == "goal_frac/start"
    assert scalar_tag("grim_n_clusters") == "grim/n_clusters"
    assert scalar_tag("env_steps") == "env/steps" and scalar_tag("epoch") == "epoch"


def test_image_grid_places_rows_with_white_gaps():
    a = np.zeros((2, 3, 4, 3), np.uint8)  # 2 images of 3 x 4
    b = np.full((1, 3, 4, 3), 7, np.uint8)  # a shorter second row
    g = image_grid([a, b])
    assert g.shape == (3 + 1 + 3, 4 + 1 + 4, 3)
    assert (g[:3, :4] == 0).all() and (g[:3, 5:] == 0).all() and (g[3] == 255).all() and (g[:, 4] == 255).all()
    assert (g[4:, :4] == 7).all() and (g[4:, 5:] == 255).all()  # padding where the row is short


def tb_config(**kw) -> config_mod.TrainConfig:
    cfg = dataclasses.replace(config_mod.tiny(), tensorboard=True, precision="fp32", **kw)
    cfg.sampler.name = "grim-countbased"
    return cfg


@pytest.mark.integration
def test_a_run_writes_every_metric_its_images_and_the_bandit(tmp_path):
    run = tmp_path / "run"
    train(tb_config(), run, progress=False)
    acc = events(run)
    rows = runs.read_metrics(run / runs.METRICS)
    tags = set(acc.Tags()["scalars"])
    for col, cell in rows[-1].items():
        if col == "epoch" or cell in ("", "nan"):
            continue
        assert scalar_tag(col) in tags, col
        got = [(e.step, e.value) for e in acc.Scalars(scalar_tag(col))]
        want = [(int(r["epoch"]), float(r[col])) for r in rows if r[col] not in ("", "nan")]
        assert [s for s, _ in got] == [s for s, _ in want]
        np.testing.assert_allclose([v for _, v in got], [v for _, v in want], rtol=1e-6)
    images = set(acc.Tags()["images"])
    assert {"goals", "eval/object", "eval/start"} <= images
    assert [e.step for e in acc.Images("goals")] == [1, 2]
    goals = acc.Images("goals")[0]
    assert goals.height == 48 and goals.width == 2 * 48 + 1  # tiny: 2 goals per epoch
    assert acc.Images("eval/object")[0].height == 2 * 48 + 1  # goals above final frames
    clusters = runs.read_jsonl(run / runs.CLUSTERS)
    probs = clusters[-1]["probs"]
    for k, p in enumerate(probs):
        assert acc.Scalars(f"bandit/cluster_{k:02d}")[-1].value == pytest.approx(p, rel=1e-6)
    assert "bandit/probs" in acc.Tags()["histograms"]


@pytest.mark.integration
def test_a_resumed_run_purges_what_a_killed_run_wrote_past_its_checkpoint(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    run = tmp_path / "run"
    train(tb_config(), run, progress=False)
    leftover = SummaryWriter(str(run / TB_DIR))  # as if a killed run had logged epoch 3 before its checkpoint
    leftover.add_scalar("time/sac", -1.0, 3)
    leftover.close()
    train(tb_config(epochs=3), run, progress=False, resume=True)
    steps = [(e.step, e.value) for e in events(run).Scalars("time/sac")]
    assert [s for s, _ in steps] == [1, 2, 3] and steps[-1][1] >= 0
    rows = runs.read_metrics(run / runs.METRICS)
    assert steps[-1][1] == pytest.approx(float(rows[-1]["time_sac"]), rel=1e-6)


def test_tensorboard_may_be_turned_on_when_a_run_resumes(tmp_path):
    from grimgep.training.lifecycle import resume_config

    stored = config_mod.tiny()
    cfg, applied = resume_config(stored, dataclasses.replace(stored, tensorboard=True), tmp_path)
    assert cfg.tensorboard and applied == {"tensorboard": (False, True)}


@pytest.mark.integration
def test_tb_videos_are_read_back_as_gifs_of_the_test_episodes(tmp_path):
    """``--tb-videos 2``: each evaluation writes one GIF per test set holding its first 2 episodes
    side by side; read back with TensorBoard's own reader, its size, its length (frames times their
    durations: Pillow merges repeated frames) and its last frame are the evaluation's."""
    import io

    from PIL import Image

    from grimgep.suite import evaluation
    from grimgep.training import episode_video as ev

    run = tmp_path / "run"
    train(tb_config(tb_videos=2), run, progress=False)
    acc = events(run)
    assert {"eval_video/object", "eval_video/start"} <= set(acc.Tags()["images"])
    _, results = evaluation.evaluate_checkpoint(run, progress=False, keep=2)  # the last evaluation's episodes
    for res in results:
        shown = acc.Images(f"eval_video/{res.name}")
        assert [e.step for e in shown] == [1, 2]  # tiny evaluates every epoch
        clips = ev.test_clips(res)
        cells = [ev.video_frames(c) for c in clips]
        h, w = cells[0].shape[1:3]
        gif = Image.open(io.BytesIO(shown[-1].encoded_image_string))
        assert (shown[-1].width, shown[-1].height) == gif.size == (2 * w + 4, h)
        durations, last = [], None
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
            last = np.asarray(gif.convert("RGB"))
        assert sum(durations) == max(len(c) for c in cells) * round(1000 / ev.FPS)
        for k, cell in enumerate(cells):  # the last frame: each episode's end, its score shown (palette: near)
            got = last[:, k * (w + 4) : k * (w + 4) + w].astype(int)
            assert np.abs(got - cell[-1].astype(int)).mean() < 6


def test_tb_videos_need_tensorboard():
    cfg = dataclasses.replace(config_mod.tiny(), tb_videos=2)
    with pytest.raises(ValueError, match="add --tensorboard"):
        cfg.validate()
