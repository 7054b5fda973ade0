"""TensorBoard event files of a run (``--tensorboard``), written beside ``metrics.csv`` as training goes.

Into ``RUN/tb/``, one step per epoch:

* every numeric ``metrics.csv`` column as a scalar, grouped by its prefix (``test/success``,
  ``time/sac``, ``grim/n_clusters``, ``goal_share/tv_on``...); NaN cells (epochs without an
  evaluation) are skipped;
* ``goals``: the epoch's exploration goal images, one grid;
* ``eval/<test set>``: at evaluation epochs, the first test goals (top row) above the final frames
  the deterministic policy reached for them (bottom row);
* ``eval_video/<test set>`` (``--tb-videos N``): at evaluation epochs, the set's first N episodes
  side by side as one animated GIF (the goal beside the agent's view, step by step);
* GRIMGEP runs: ``bandit/cluster_KK``, the bandit's probability of each cluster, and its
  histogram ``bandit/probs``.

A resumed run opens its writer with ``purge_step`` = the first epoch it recomputes, so TensorBoard
drops the events a killed run wrote past its last checkpoint, as ``metrics.csv`` drops those rows.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from grimgep.extras import require
from grimgep.training.episode_video import gif_bytes

#: The run folder's TensorBoard subfolder.
TB_DIR = "tb"
#: Test goals shown per test set in ``eval/<set>`` images.
EVAL_FRAMES = 8


def scalar_tag(column: str) -> str:
    """``metrics.csv`` column -> TensorBoard tag: the first ``_`` becomes ``/`` (``time_sac`` ->
    ``time/sac``, ``goal_share_tv_on`` -> ``goal_share/tv_on``), so TensorBoard groups them."""
    for prefix in ("goal_share_", "goal_frac_"):
        if column.startswith(prefix):
            return prefix[:-1] + "/" + column[len(prefix) :]
    head, sep, tail = column.partition("_")
    return f"{head}/{tail}" if sep else column


def image_grid(rows: list[np.ndarray]) -> np.ndarray:
    """Rows of uint8 images, each (n, H, W, 3), as one (H', W', 3) uint8 grid with 1-pixel white
    gaps; shorter rows are padded with white."""
    n = max(len(r) for r in rows)
    h, w = rows[0].shape[1:3]
    out = np.full((len(rows) * (h + 1) - 1, n * (w + 1) - 1, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, img in enumerate(r):
            out[i * (h + 1) : i * (h + 1) + h, j * (w + 1) : j * (w + 1) + w] = img
    return out


class TensorBoardLog:
    """The writer of one run's ``tb/`` folder."""

    def __init__(self, run_dir: pathlib.Path, first_epoch: int):
        """``first_epoch``: the epoch the run computes next (events from it on, left by a killed
        run, are purged)."""
        require("tensorboard", "tensorboard")
        from torch.utils.tensorboard import SummaryWriter

        self.dir = pathlib.Path(run_dir) / TB_DIR
        self.writer = SummaryWriter(str(self.dir), purge_step=first_epoch if first_epoch > 1 else None)

    def epoch(
        self,
        epoch: int,
        row: dict,
        goal_images: np.ndarray | None = None,  # (n, H, W, 3) uint8
        eval_frames: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,  # set -> (goals, finals)
        bandit_probs: list[float] | None = None,  # (K,)
        eval_videos: dict[str, np.ndarray] | None = None,  # set -> (F, H, W, 3) uint8
    ) -> None:
        w = self.writer
        for k, v in row.items():
            if k == "epoch" or isinstance(v, bool) or not isinstance(v, int | float | np.number):
                continue
            if math.isnan(float(v)):
                continue
            w.add_scalar(scalar_tag(k), float(v), epoch)
        if goal_images is not None and len(goal_images):
            w.add_image("goals", image_grid([goal_images]), epoch, dataformats="HWC")
        for name, (goals, finals) in (eval_frames or {}).items():
            w.add_image(f"eval/{name}", image_grid([goals, finals]), epoch, dataformats="HWC")
        for name, frames in (eval_videos or {}).items():
            self.video(f"eval_video/{name}", frames, epoch)
        if bandit_probs is not None and len(bandit_probs):
            probs = np.asarray(bandit_probs, np.float64)
            for k, p in enumerate(probs):
                w.add_scalar(f"bandit/cluster_{k:02d}", float(p), epoch)
            w.add_histogram("bandit/probs", probs, epoch)
        w.flush()

    def video(self, tag: str, frames: np.ndarray, step: int) -> None:
        """``frames`` (F, H, W, 3) uint8 as an animated GIF in an image summary: what
        ``SummaryWriter.add_video`` writes, without its moviepy dependency (TensorBoard's image panel
        plays it)."""
        from tensorboard.compat.proto.summary_pb2 import Summary

        image = Summary.Image(
            height=frames.shape[1], width=frames.shape[2], colorspace=3, encoded_image_string=gif_bytes(frames)
        )
        summary = Summary(value=[Summary.Value(tag=tag, image=image)])
        self.writer._get_file_writer().add_summary(summary, step)  # add_video's own path to the event file

    def close(self) -> None:
        self.writer.close()
