"""Assets of Explore3D written at run time: OBJ meshes, procedural textures, TV images.

Stand-ins (MiniWorld ships none of these): the TV (a framed screen on the wall), the clock
(a drawn clock face), the couch, the wooden chair, the bench and the potted plant (box meshes
written here as OBJ files with coloured materials), the two paintings (procedurally drawn in
the manner of Monet's *Impression, Sunrise* and Van Gogh's *The Starry Night*), and the box
(a cardboard-coloured box mesh). The office desk and office chair are MiniWorld's meshes, the
air-duct grate is MiniWorld's `airduct_grate_1` texture, the duckie and the barrel MiniWorld's
meshes.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import tempfile

import numpy as np
from PIL import Image

ASSET_VERSION = "1"


def asset_dir() -> pathlib.Path:
    """Folder holding the generated assets (per user, per asset version)."""
    base = pathlib.Path(os.environ.get("GRIMGEP_CACHE", pathlib.Path(tempfile.gettempdir()) / "grimgep-assets"))
    d = base / f"explore3d-v{ASSET_VERSION}"
    d.mkdir(parents=True, exist_ok=True)
    return d


# ----------------------------------------------------------------------------- meshes

# A mesh: list of (material, (x0, y0, z0), (x1, y1, z1)) boxes; materials name -> RGB in [0, 1].
MESHES: dict[str, tuple[dict[str, tuple[float, float, float]], list]] = {
    "g3d_couch": (
        {"fabric": (0.55, 0.12, 0.12), "cushion": (0.75, 0.25, 0.2), "leg": (0.15, 0.1, 0.05)},
        [
            ("leg", (-1.0, 0.0, -0.4), (1.0, 0.1, 0.4)),
            ("fabric", (-1.0, 0.1, -0.4), (1.0, 0.45, 0.4)),
            ("cushion", (-0.9, 0.45, -0.3), (0.9, 0.55, 0.35)),
            ("fabric", (-1.0, 0.45, -0.4), (1.0, 0.95, -0.2)),
            ("fabric", (-1.1, 0.1, -0.4), (-0.9, 0.7, 0.4)),
            ("fabric", (0.9, 0.1, -0.4), (1.1, 0.7, 0.4)),
        ],
    ),
    "g3d_wooden_chair": (
        {"wood": (0.62, 0.4, 0.2), "dark": (0.4, 0.25, 0.1)},
        [
            ("dark", (-0.25, 0.0, -0.25), (-0.2, 0.45, -0.2)),
            ("dark", (0.2, 0.0, -0.25), (0.25, 0.45, -0.2)),
            ("dark", (-0.25, 0.0, 0.2), (-0.2, 0.45, 0.25)),
            ("dark", (0.2, 0.0, 0.2), (0.25, 0.45, 0.25)),
            ("wood", (-0.27, 0.45, -0.27), (0.27, 0.5, 0.27)),
            ("wood", (-0.27, 0.5, -0.27), (0.27, 1.0, -0.22)),
        ],
    ),
    "g3d_bench": (
        {"slat": (0.35, 0.55, 0.3), "iron": (0.1, 0.1, 0.1)},
        [
            ("iron", (-0.9, 0.0, -0.2), (-0.8, 0.4, 0.2)),
            ("iron", (0.8, 0.0, -0.2), (0.9, 0.4, 0.2)),
            ("slat", (-1.0, 0.4, -0.22), (1.0, 0.46, -0.08)),
            ("slat", (-1.0, 0.4, 0.02), (1.0, 0.46, 0.16)),
            ("slat", (-1.0, 0.55, -0.25), (1.0, 0.7, -0.2)),
        ],
    ),
    "g3d_potted_plant": (
        {"pot": (0.7, 0.35, 0.2), "soil": (0.25, 0.15, 0.05), "leaf": (0.1, 0.6, 0.15), "leaf2": (0.2, 0.75, 0.2)},
        [
            ("pot", (-0.2, 0.0, -0.2), (0.2, 0.4, 0.2)),
            ("soil", (-0.18, 0.4, -0.18), (0.18, 0.42, 0.18)),
            ("leaf", (-0.05, 0.42, -0.05), (0.05, 1.1, 0.05)),
            ("leaf2", (-0.35, 0.7, -0.1), (0.35, 0.8, 0.1)),
            ("leaf", (-0.1, 0.85, -0.35), (0.1, 0.95, 0.35)),
            ("leaf2", (-0.25, 1.0, -0.25), (0.25, 1.25, 0.25)),
        ],
    ),
    "g3d_box": (
        {"card": (0.72, 0.55, 0.33), "tape": (0.85, 0.8, 0.6)},
        [("card", (-0.35, 0.0, -0.35), (0.35, 0.6, 0.35)), ("tape", (-0.36, 0.6, -0.06), (0.36, 0.62, 0.06))],
    ),
}

# the 6 faces of a unit box: (normal, 4 corner selectors (x, y, z) in {0, 1}) counter-clockwise
_FACES = [
    ((1, 0, 0), [(1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)]),
    ((-1, 0, 0), [(0, 0, 1), (0, 1, 1), (0, 1, 0), (0, 0, 0)]),
    ((0, 1, 0), [(0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)]),
    ((0, -1, 0), [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)]),
    ((0, 0, 1), [(1, 0, 1), (1, 1, 1), (0, 1, 1), (0, 0, 1)]),
    ((0, 0, -1), [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)]),
]


def obj_text(boxes: list) -> str:
    """OBJ text (triangles, normals, one `usemtl` per box) for a list of boxes."""
    lines, nv = ["mtllib {name}.mtl"], 0
    normals = [n for n, _ in _FACES]
    lines += [f"vn {x} {y} {z}" for x, y, z in normals]
    for mtl, lo, hi in boxes:
        lines.append(f"usemtl {mtl}")
        for fi, (_, corners) in enumerate(_FACES):
            for c in corners:
                lines.append("v " + " ".join(f"{(hi if s else lo)[k]:.4f}" for k, s in enumerate(c)))
            a, b, c_, d = nv + 1, nv + 2, nv + 3, nv + 4
            # outward winding: faces listed so that (a, b, c) is counter-clockwise seen from outside
            lines.append(f"f {a}//{fi + 1} {c_}//{fi + 1} {b}//{fi + 1}")
            lines.append(f"f {a}//{fi + 1} {d}//{fi + 1} {c_}//{fi + 1}")
            nv += 4
    return "\n".join(lines) + "\n"


def write_meshes(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    """Write every stand-in mesh as OBJ + MTL; returns name -> .obj path."""
    out = {}
    for name, (materials, boxes) in MESHES.items():
        obj = folder / f"{name}.obj"
        text = obj_text(boxes).replace("{name}", name)
        if not obj.exists() or obj.read_text() != text:
            mtl = "".join(f"newmtl {m}\nKd {r} {g} {b}\n" for m, (r, g, b) in materials.items())
            (folder / f"{name}.mtl").write_text(mtl)
            obj.write_text(text)
        out[name] = obj
    return out


# ----------------------------------------------------------------------------- textures


def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))


def clock_texture(size: int = 128) -> np.ndarray:
    """A white clock face with a dark rim, hour ticks and two hands."""
    x, y = _grid(size, size)
    r = np.hypot(x, y)
    img = np.full((size, size, 3), 245, np.uint8)
    img[r > 0.9] = (60, 40, 30)
    ang = np.arctan2(y, x)
    ticks = (r > 0.72) & (r < 0.85) & (np.abs(((ang * 6 / np.pi) + 0.5) % 1 - 0.5) < 0.06)
    img[ticks] = (20, 20, 20)

    def hand(theta, length, width):
        ux, uy = np.cos(theta), np.sin(theta)
        along = x * ux + y * uy
        across = np.abs(-x * uy + y * ux)
        return (along > 0) & (along < length) & (across < width)

    img[hand(-np.pi / 2, 0.65, 0.04)] = (20, 20, 20)  # minute hand to 12
    img[hand(-np.pi / 6, 0.45, 0.06)] = (20, 20, 20)  # hour hand to 2
    img[r < 0.06] = (200, 30, 30)
    return img


def impression_texture(h: int = 96, w: int = 128, seed: int = 1) -> np.ndarray:
    """Stand-in for Monet's *Impression, Sunrise*: hazy blue-grey harbour, orange sun, ripples."""
    rng = np.random.default_rng(seed)
    x, y = _grid(h, w)
    sky = np.stack([120 + 60 * (y + 1), 140 + 30 * (y + 1), 160 + 10 * y], -1)
    img = sky + rng.normal(0, 8, (h, w, 3))
    sun = np.hypot(x - 0.2, (y + 0.35) * 1.3) < 0.12
    img[sun] = (240, 110, 30)
    water = y > 0.15
    ripple = water & (np.abs(x - 0.2) < 0.08 + 0.1 * (y - 0.15)) & (np.sin(40 * y) > 0.3)
    img[ripple] = (230, 120, 50)
    boats = (np.abs(x + 0.5) < 0.08) & (np.abs(y - 0.35) < 0.05)
    img[boats] = (40, 50, 70)
    return np.clip(img, 0, 255).astype(np.uint8)


def starry_night_texture(h: int = 96, w: int = 128, seed: int = 2) -> np.ndarray:
    """Stand-in for Van Gogh's *The Starry Night*: deep-blue swirling sky, yellow stars, black cypress."""
    rng = np.random.default_rng(seed)
    x, y = _grid(h, w)
    swirl = np.sin(6 * np.hypot(x + 0.2, y + 0.4) + 3 * np.arctan2(y + 0.4, x + 0.2))
    img = np.stack([30 + 40 * swirl, 60 + 50 * swirl, 150 + 60 * swirl], -1) + rng.normal(0, 10, (h, w, 3))
    for sx, sy, sr in ((-0.6, -0.6, 0.1), (0.1, -0.7, 0.07), (0.55, -0.5, 0.09), (0.75, -0.75, 0.14)):
        d = np.hypot(x - sx, y - sy)
        img[d < sr] = (250, 220, 60)
        img[(d >= sr) & (d < sr * 1.6)] = (200, 190, 110)
    village = y > 0.55
    img[village] = (30, 40, 60)
    cypress = (np.abs(x + 0.65) < 0.12 * (1 - y) * 0.6) & (y > -0.4)
    img[cypress] = (15, 20, 10)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_textures(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    """Write the procedural textures as PNGs; returns name -> path."""
    made = {
        "g3d_clock": clock_texture(),
        "g3d_impression": impression_texture(),
        "g3d_starry_night": starry_night_texture(),
        "g3d_tv_off": np.zeros((48, 64, 3), np.uint8),
    }
    out = {}
    for name, img in made.items():
        path = folder / f"{name}.png"
        if not path.exists():
            Image.fromarray(img).save(path)
        out[name] = path
    return out


# ----------------------------------------------------------------------------- TV images


class TVImages:
    """Random TV images: from a folder of images, or the built-in offline source.

    The built-in source is a substitute for the paper's ImageNet validation images: random
    crops, scales, flips and colour jitter of the photos that ship with scikit-image, mixed
    (one in three) with procedurally drawn scenes of random shapes.
    """

    PHOTOS = (
        "astronaut",
        "chelsea",
        "coffee",
        "rocket",
        "hubble_deep_field",
        "immunohistochemistry",
        "retina",
        "motorcycle_left",
        "colorwheel",
        "logo",
        "camera",
        "moon",
        "page",
        "text",
        "clock",
        "horse",
        "coins",
        "grass",
        "gravel",
        "brick",
        "cell",
        "checkerboard",
    )

    def __init__(self, size: tuple[int, int] = (48, 64), folder: str | None = None):
        self.h, self.w = size
        self.sources: list[np.ndarray] = []
        if folder is not None:
            files = sorted(
                p
                for p in pathlib.Path(folder).rglob("*")
                if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".jpeg")
            )
            if not files:
                raise FileNotFoundError(f"no .png/.jpg images under {folder!r}; point tv_images at a folder of images")
            self.files = files
        else:
            self.files = []
            self.sources = _skimage_photos(self.PHOTOS)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One (h, w, 3) uint8 image."""
        if self.files:
            img = np.asarray(Image.open(self.files[int(rng.integers(len(self.files)))]).convert("RGB"))
            return np.asarray(Image.fromarray(img).resize((self.w, self.h), Image.BILINEAR))
        if not self.sources or rng.random() < 1 / 3:
            return random_shapes(self.h, self.w, rng)
        return jittered_crop(self.sources[int(rng.integers(len(self.sources)))], self.h, self.w, rng)


def _skimage_photos(names) -> list[np.ndarray]:
    from grimgep.extras import require

    data = require("skimage.data", "explore3d")  # the TV's photos
    out = []
    for name in names:
        fn = getattr(data, name, None)
        if fn is None:
            continue
        try:
            img = fn()
        except Exception:  # photos fetched over the network are not available offline
            continue
        if isinstance(img, tuple):
            img = img[0]
        img = np.asarray(img)
        if img.ndim not in (2, 3) or min(img.shape[:2]) < 32:
            continue
        if img.dtype != np.uint8:
            img = img.astype(np.float64)
            img = (255 * (img - img.min()) / max(float(np.ptp(img)), 1e-9)).astype(np.uint8)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, -1)
        out.append(np.ascontiguousarray(img[..., :3]))
    return out


def jittered_crop(src: np.ndarray, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A random crop (10-100% of the side), scaled to (h, w), maybe flipped, colour-jittered."""
    H, W = src.shape[:2]
    scale = rng.uniform(0.1, 1.0)
    ch, cw = max(8, int(H * scale)), max(8, int(W * scale * rng.uniform(0.75, 1.33)))
    ch, cw = min(ch, H), min(cw, W)
    y0, x0 = int(rng.integers(H - ch + 1)), int(rng.integers(W - cw + 1))
    crop = Image.fromarray(src[y0 : y0 + ch, x0 : x0 + cw]).resize((w, h), Image.BILINEAR)
    img = np.asarray(crop, np.float64)
    if rng.random() < 0.5:
        img = img[:, ::-1]
    gain = rng.uniform(0.6, 1.4, 3)
    img = (img - 128) * rng.uniform(0.7, 1.3) + 128
    img = img * gain + rng.uniform(-30, 30, 3)
    return np.clip(img, 0, 255).astype(np.uint8)


def random_shapes(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A procedurally drawn scene: a gradient background and 3-8 random discs and rectangles."""
    x, y = _grid(h, w)
    c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
    t = (x * np.cos(a := rng.uniform(0, 2 * np.pi)) + y * np.sin(a) + 1.5) / 3
    img = c0 * (1 - t[..., None]) + c1 * t[..., None]
    for _ in range(int(rng.integers(3, 9))):
        cx, cy, r = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.1, 0.6)
        colour = rng.uniform(0, 255, 3)
        if rng.random() < 0.5:
            mask = np.hypot(x - cx, y - cy) < r
        else:
            mask = (np.abs(x - cx) < r) & (np.abs(y - cy) < r * rng.uniform(0.3, 1.5))
        img[mask] = colour
    return np.clip(img, 0, 255).astype(np.uint8)


def digest(img: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(img).tobytes()).hexdigest()[:12]
