"""Episodes as videos: the goal beside the agent's view at each step, with the step, the latent
distance to the goal and, at the end, the episode's result.

:func:`video_frames` composes one episode's frames (pure numpy and Pillow); :func:`write_mp4`
encodes them as H.264 MP4 with PyAV (the ``video`` extra: its wheel carries FFmpeg and libx264,
so nothing is downloaded at run time); :func:`write_animation` writes a GIF or an animated WebP
with Pillow; :func:`gif_bytes` is the GIF that TensorBoard's image panel plays
(``--tb-videos``); :func:`contact_sheet` puts every episode's goal and final frame on one image.
"""

from __future__ import annotations

import dataclasses
import io
import pathlib

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from grimgep.extras import require
from grimgep.training.collect import TestSetResult

#: Frames per second of the videos (one env step per frame; 10: a GIF stores durations in 1/100 s).
FPS = 10
#: Seconds the last frame is held, with the result shown.
HOLD_SECONDS = 1.5
#: The side, in pixels, that each panel (goal, view) is scaled up to, at least.
PANEL = 192
GREEN, RED, GREY, WHITE, BLACK = (40, 170, 60), (200, 40, 40), (90, 90, 90), (255, 255, 255), (0, 0, 0)


@dataclasses.dataclass
class EpisodeClip:
    """One episode to show: its goal, the agent's view at each step and how it ended."""

    title: str
    """What the goal is (``test set all, goal 3``, ``buffer goal 2 (tv_on)``)."""
    goal: np.ndarray  # (H, W, 3) uint8: the goal image the policy was given
    frames: np.ndarray  # (T+1, H, W, 3) uint8: the agent's observations (past ``length``: padding)
    length: int
    """Transitions of the episode; ``frames[: length + 1]`` are its own."""
    distances: np.ndarray  # (T+1,) float: the reward VAE's latent distance of each frame to the goal
    result: str
    """The end result as shown (``success 1``, ``F1 0.67``, ``final distance 1.23``)."""
    passed: bool | None = None
    """Green (True) or red (False) result; None: neither (no score, e.g. a buffer goal)."""

    def __post_init__(self):
        if self.frames.ndim != 4 or self.frames.shape[1:] != self.goal.shape:
            raise ValueError(f"frames {self.frames.shape} must be (T+1, *goal.shape) with goal {self.goal.shape}")
        if not 0 <= self.length < len(self.frames) or len(self.distances) != len(self.frames):
            raise ValueError(
                f"length {self.length} and distances {self.distances.shape} must fit frames {self.frames.shape}"
            )


def scale_for(h: int, w: int, panel: int = PANEL) -> int:
    """The integer factor that scales an (h, w) image to at least ``panel`` pixels on its longer side."""
    return max(1, -(-panel // max(h, w)))


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)  # Pillow's bundled font (FreeType)
    except (TypeError, OSError):  # a Pillow without FreeType: its bitmap font
        return ImageFont.load_default()


def fit_text(draw: ImageDraw.ImageDraw, text: str, font: ImageFont.ImageFont, width: float) -> str:
    """``text``, cut with an ellipsis to fit ``width`` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…"


def _upscale(img: np.ndarray, s: int) -> np.ndarray:
    return img.repeat(s, axis=0).repeat(s, axis=1) if s > 1 else img


def video_frames(clip: EpisodeClip, scale: int | None = None, hold: int | None = None) -> np.ndarray:
    """(F, H', W', 3) uint8: the clip's ``length + 1`` steps, then its last step ``hold`` times more
    (default :data:`HOLD_SECONDS` at :data:`FPS`). Each frame: a title bar, the goal (left) and the
    agent's view (right) scaled by ``scale`` (default :func:`scale_for`), and a caption with the step
    and the latent distance to the goal; the held frames add the result, green or red when scored.
    H' and W' are even (what H.264's 4:2:0 needs)."""
    h, w = clip.goal.shape[:2]
    s = scale or scale_for(h, w)
    hold = round(HOLD_SECONDS * FPS) if hold is None else hold
    gap, bar, cap = 6, 36, 40  # pixels: between panels, the title bar (title, panel names), the caption band
    width = 2 * w * s + 3 * gap
    height = bar + h * s + cap + gap
    width, height = width + width % 2, height + height % 2
    font, small = _font(14), _font(12)
    base = Image.new("RGB", (width, height), WHITE)
    draw = ImageDraw.Draw(base)
    draw.text((gap, 2), fit_text(draw, clip.title, small, width - 2 * gap), fill=GREY, font=small)
    draw.text((gap, 19), "goal", fill=BLACK, font=small)
    draw.text((2 * gap + w * s, 19), "agent's view", fill=BLACK, font=small)
    canvas = np.asarray(base).copy()
    canvas[bar : bar + h * s, gap : gap + w * s] = _upscale(clip.goal, s)
    y0, x_view = bar, 2 * gap + w * s
    steps = [*range(clip.length + 1), *([clip.length] * hold)]
    out = np.empty((len(steps), height, width, 3), np.uint8)
    for i, t in enumerate(steps):
        canvas[y0 : y0 + h * s, x_view : x_view + w * s] = _upscale(clip.frames[t], s)
        frame = Image.fromarray(canvas)
        d = ImageDraw.Draw(frame)
        d.text((gap, bar + h * s + 4), f"step {t}/{clip.length}", fill=BLACK, font=font)
        d.text((x_view, bar + h * s + 4), f"latent distance {clip.distances[t]:.3f}", fill=BLACK, font=font)
        if i >= clip.length:  # the last step and its hold: the result
            color = GREY if clip.passed is None else GREEN if clip.passed else RED
            d.text((gap, bar + h * s + 21), clip.result, fill=color, font=font)
            if clip.passed is not None:
                d.rectangle([x_view - 3, y0 - 3, x_view + w * s + 2, y0 + h * s + 2], outline=color, width=3)
        out[i] = np.asarray(frame)
    return out


def write_mp4(frames: np.ndarray, path: pathlib.Path, fps: int = FPS, crf: int = 23) -> None:
    """``frames`` (F, H, W, 3) uint8, H and W even, as an H.264 MP4 (yuv420p, ``+faststart`` so that
    a browser starts playing before the whole file is read)."""
    av = require("av", "video")
    f, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise ValueError(f"H.264 (4:2:0) needs even sides, got {h}x{w}")
    with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = {"crf": str(crf), "preset": "medium"}
        for img in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():  # flush the encoder's delayed frames
            container.mux(packet)


def read_mp4(path: pathlib.Path) -> tuple[np.ndarray, float, str]:
    """``(frames (F, H, W, 3) uint8, fps, codec name)`` of a video file, decoded with PyAV."""
    av = require("av", "video")
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = np.stack([fr.to_ndarray(format="rgb24") for fr in container.decode(stream)])
        return frames, float(stream.average_rate), stream.codec_context.name


def _pil_frames(frames: np.ndarray, every: int, shrink: int) -> list[Image.Image]:
    picked = frames[::every]
    if (len(frames) - 1) % every:  # the last frame (the result) always shown
        picked = np.concatenate([picked, frames[-1:]])
    images = [Image.fromarray(f) for f in picked]
    if shrink > 1:
        images = [im.resize((im.width // shrink, im.height // shrink), Image.BILINEAR) for im in images]
    return images


def write_animation(
    frames: np.ndarray, path: pathlib.Path, fps: int = FPS, every: int = 1, shrink: int = 1, quality: int = 70
) -> None:
    """``frames`` (F, H, W, 3) uint8 as an animated GIF or WebP (by ``path``'s suffix), looping;
    ``every``: keep every k-th frame (and the last), ``shrink``: divide both sides."""
    suffix = pathlib.Path(path).suffix.lower()
    if suffix not in (".gif", ".webp"):
        raise ValueError(f"{path}: an animation is .gif or .webp")
    images = _pil_frames(frames, every, shrink)
    kw = {"quality": quality, "method": 4} if suffix == ".webp" else {"optimize": True}
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 * every / fps), loop=0, **kw)


def gif_bytes(frames: np.ndarray, fps: int = FPS, every: int = 1, shrink: int = 1) -> bytes:
    """The animated GIF of ``frames`` (F, H, W, 3) uint8, as bytes (TensorBoard's video panel)."""
    buf = io.BytesIO()
    images = _pil_frames(frames, every, shrink)
    images[0].save(
        buf, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 * every / fps), loop=0
    )
    return buf.getvalue()


def score_text(score: float, name: str = "score") -> str:
    """A test episode's score as its video shows it (``name``: the env's, ``success`` or ``F1``)."""
    return f"{name} {score:.2f}" + (" (reached)" if score >= 1.0 else "")


def test_clips(res: TestSetResult) -> list[EpisodeClip]:
    """A test set's kept episodes (``res.episodes``) as clips, each with its evaluator's score."""
    ep = res.episodes
    if ep is None:
        raise ValueError(f"test set {res.name}: no episodes were kept (evaluate with keep > 0)")
    return [
        EpisodeClip(
            f"test set {res.name}, goal {i}",
            res.goal_images[i],
            ep.obs[i],
            int(ep.lengths[i]),
            ep.distances[i],
            score_text(float(res.success[i]), res.score_name),
            bool(res.success[i] >= 0.5),
        )
        for i in range(len(ep))
    ]


def grid_frames(videos: list[np.ndarray], columns: int = 4, gap: int = 4) -> np.ndarray:
    """Videos (each (F_i, H, W, 3) uint8, one size) side by side in rows of ``columns``, as one
    (max F_i, H', W', 3) video: a shorter one holds its last frame (TensorBoard's grid of videos)."""
    n, (h, w) = len(videos), videos[0].shape[1:3]
    cols = min(n, columns)
    rows = -(-n // cols)
    F = max(len(v) for v in videos)
    out = np.full((F, rows * (h + gap) - gap, cols * (w + gap) - gap, 3), 255, np.uint8)
    for k, v in enumerate(videos):
        r, c = divmod(k, cols)
        y, x = r * (h + gap), c * (w + gap)
        out[: len(v), y : y + h, x : x + w] = v
        out[len(v) :, y : y + h, x : x + w] = v[-1]
    return out


def contact_sheet(clips: list[EpisodeClip], per_row: int = 5, scale: int = 2) -> Image.Image:
    """Every clip on one image: goal | final frame, bordered green or red by its result (grey: no
    score), with its title and result below."""
    h, w = clips[0].goal.shape[:2]
    pw, ph = w * scale, h * scale
    cell_w, cell_h, pad = 2 * pw + 12, ph + 44, 8
    rows = -(-len(clips) // per_row)
    sheet = Image.new("RGB", (min(len(clips), per_row) * (cell_w + pad) + pad, rows * (cell_h + pad) + pad), WHITE)
    draw, font = ImageDraw.Draw(sheet), _font(11)
    for k, clip in enumerate(clips):
        r, c = divmod(k, per_row)
        x, y = pad + c * (cell_w + pad), pad + r * (cell_h + pad)
        color = GREY if clip.passed is None else GREEN if clip.passed else RED
        draw.rectangle([x, y, x + cell_w - 1, y + ph + 7], fill=color)
        sheet.paste(Image.fromarray(_upscale(clip.goal, scale)), (x + 4, y + 4))
        sheet.paste(Image.fromarray(_upscale(clip.frames[clip.length], scale)), (x + 8 + pw, y + 4))
        draw.text((x, y + ph + 12), fit_text(draw, clip.title, font, cell_w), fill=BLACK, font=font)
        draw.text((x, y + ph + 27), fit_text(draw, clip.result, font, cell_w), fill=color, font=font)
    return sheet


__all__ = [
    "FPS",
    "EpisodeClip",
    "contact_sheet",
    "gif_bytes",
    "grid_frames",
    "read_mp4",
    "scale_for",
    "score_text",
    "test_clips",
    "video_frames",
    "write_animation",
    "write_mp4",
]
