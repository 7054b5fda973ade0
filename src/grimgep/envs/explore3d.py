"""Explore3D: the paper's first-person 3D environment on MiniWorld, with a TV distractor.

Importing this module sets pyglet to headless EGL rendering (before MiniWorld is imported)
unless ``GRIMGEP_PYGLET_WINDOW=1`` is set, Mesa's llvmpipe to draw in the calling thread
(``LP_NUM_THREADS=0`` unless set), and replaces MiniWorld's texture loader by a PIL
one (pyglet's pure-Python pixel conversion made construction take seconds).

Two MiniWorld envs in one process corrupt each other's rendering (MiniWorld records static
geometry into display list 1): use one env per process; vector envs use ``spawn``
subprocesses (:func:`grimgep.envs.make_vector_env`).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from collections.abc import Iterator, Sequence
from ctypes import POINTER, byref, c_ubyte

import numpy as np

from grimgep.extras import require

# Mesa's CPU rasterizer (llvmpipe) hands each draw to threads of its own, one per core; for these
# small frames the hand-off costs more than it saves. Drawn in the calling thread, the pixels are
# the same and come faster whenever a core is free (measured in docs/benchmarks/environments.md).
# Read when MiniWorld creates its GL context, below; a value set by the user is kept.
os.environ.setdefault("LP_NUM_THREADS", "0")

pyglet = require("pyglet", "explore3d")

if os.environ.get("GRIMGEP_PYGLET_WINDOW") != "1":
    pyglet.options["headless"] = True
pyglet.options["debug_gl"] = False  # no glGetError after every call: +15-25% steps/s

require("miniworld", "explore3d")  # after the headless option: MiniWorld creates its GL context on import
from gymnasium import spaces  # noqa: E402
from miniworld import miniworld as mw  # noqa: E402
from miniworld.entity import ImageFrame, MeshEnt  # noqa: E402
from miniworld.opengl import FrameBuffer, Texture  # noqa: E402
from PIL import Image  # noqa: E402
from pyglet import gl  # noqa: E402

from grimgep.envs import check_action  # noqa: E402
from grimgep.envs import explore3d_assets as assets  # noqa: E402
from grimgep.envs.protocol import GoalOutcomes  # noqa: E402

#: What MiniWorld prints for each frame buffer whose sample count the GL driver lacks.
MSAA_FALLBACK = "Falling back to num_samples="


@contextlib.contextmanager
def _without_msaa_fallback_lines() -> Iterator[None]:
    """Drop MiniWorld's ``Falling back to num_samples=N`` lines from standard output: it asks for 16
    samples of its (unused here) window buffer, Mesa's llvmpipe has 4, and the line came once per
    env built, dozens of times in every sweep's log. Every other line is printed as it was."""
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            yield
    finally:
        sys.stdout.write("".join(s for s in buf.getvalue().splitlines(True) if not s.startswith(MSAA_FALLBACK)))


CATEGORIES_OBJECTS: tuple[str, ...] = (
    "tv",
    "clock",
    "couch",
    "barrel",
    "impression",
    "starry_night",
    "wooden_chair",
    "bench",
    "duckie",
    "office_desk",
    "office_chair",
    "box",
    "airduct_grate",
    "potted_plant",
)
ROOMS: tuple[str, ...] = ("tv_room", "gallery", "office")
#: Goal categories: each object but the TV, the TV on/off, or nothing visible.
CATEGORIES: tuple[str, ...] = tuple(o for o in CATEGORIES_OBJECTS if o != "tv") + ("tv_on", "tv_off", "nothing")
#: Multi-label goal ground truth: each object but the TV, then the TV on / off (15 labels).
LABELS: tuple[str, ...] = tuple(o for o in CATEGORIES_OBJECTS if o != "tv") + ("tv_on", "tv_off")
TV_TOGGLES: tuple[str, ...] = ("anywhere", "reach")

MAX_FORWARD = 0.25  # metres per step at full action
MAX_TURN = 20.0  # degrees per step at full action
TV_REACH = 3.0  # metres: with tv_toggle="reach", the toggle works within this distance of the TV ...
TV_CONE = math.radians(40)  # ... and with the TV within this angle of the view direction
START_POS = np.array([3.0, 0.0, 4.2])
START_DIR = math.pi / 2  # facing -z: the clock on the north wall


class _GLTexture:
    """What MiniWorld's ``Texture`` needs of a pyglet texture: target, id, width, height."""

    def __init__(self, tex_id: int, width: int, height: int):
        self.target, self.id, self.width, self.height = gl.GL_TEXTURE_2D, tex_id, width, height


def upload_texture(img: np.ndarray, tex_id: int | None = None) -> _GLTexture:
    """Upload an (h, w, 3) uint8 image (row 0 at the top) as a mipmapped GL texture."""
    img = np.ascontiguousarray(img[::-1, :, :3], dtype=np.uint8)  # GL's row 0 is the bottom
    h, w = img.shape[:2]
    if tex_id is None:
        tid = gl.GLuint(0)
        gl.glGenTextures(1, byref(tid))
        tex_id = tid.value
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex_id)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    gl.glTexImage2D(
        gl.GL_TEXTURE_2D, 0, gl.GL_RGB, w, h, 0, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, img.ctypes.data_as(POINTER(c_ubyte))
    )
    gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return _GLTexture(tex_id, w, h)


def _fast_load(cls, tex_path):
    return upload_texture(np.asarray(Image.open(tex_path).convert("RGB")))


Texture.load = classmethod(_fast_load)  # PIL instead of pyglet's slow pixel conversion


def register_texture(name: str, path) -> None:
    """Make ``Texture.get(name)`` find the PNG at ``path`` (MiniWorld wants ``<name>_<k>.png``)."""
    Texture.tex_paths[name] = [str(path)]


class Explore3DEnv(mw.MiniWorldEnv):
    """## Description
    The paper's *Explore3D*: three rooms (TV room, Gallery, Office) joined by doorways, 14
    objects, and a TV that shows random images once turned on. First-person RGB views. The agent
    starts in the TV room facing the clock.

    ## Action space
    `Box(-1, 1, (7,), float32)`: forward, backward, left, right (each clipped to [0, 1]; forward
    minus backward and right minus left, times 0.25 m, are the step and the sideways drift,
    collision-checked by MiniWorld's `move_agent`), turn left, turn right (the difference times
    20 degrees, `turn_agent`), and the TV toggle: a press (the value going from <= 0 to > 0)
    switches the TV on or off. With `tv_toggle="anywhere"` (the default, the paper's reading: one
    action turns the TV on or off, with no condition) it works wherever the agent is; with
    `tv_toggle="reach"` (`grimgep/Explore3D-v0`) only when the agent is within 3 m of the TV and
    the TV lies within 40 degrees of the view direction, elsewhere the press does nothing.

    ## Observation space
    `Box(0, 255, (height, width, 3), uint8)`, 48x48 by default.

    ## TV
    Off (black) at every reset. Turned on, it shows a random image, and every step changes to a
    new one with probability 0.1. Images come from `tv_images` (a folder of images, e.g. the
    ImageNet validation set as in the paper) or, by default, from a built-in offline substitute:
    random crops, scales, flips and colour jitter of scikit-image's photos mixed with drawn scenes.

    ## Episodes and rewards
    50 steps (truncation), reward 0.

    ## Ground truth (analysis only)
    `info`: `room`, `tv_on`, `pos`, `dir`, and, when `info_visibility=True`, `visible` (the set of
    visible objects), the goal `labels` and the goal `category`.
    `get_state()` / `set_state(state)` save and restore the agent pose and TV; `visible_objects()`
    tests visibility against the real rendered geometry (depth pass, then one occlusion query per
    object counting its pixels that survive the depth test; an object needs `min_pixels`, 1 by
    default as in the paper's appendix, where an object seen with a pixel or two counts as fully
    present; `grimgep/Explore3D-v0` uses 4).

    Goal `labels` (multi-label, the paper's reading; `LABELS` / `label_names`, bool
    `(len(LABELS),)`): one label per object but the TV, True when the object is visible, plus
    `tv_on` / `tv_off`, True when the TV is visible and on / off. A goal "depicts the active TV"
    when at least `min_pixels` of the TV are visible while it is on, whatever else covers more
    of the view; per-object goal shares count a goal for every object visible in it.
    `labels_of_counts(counts, tv_on, min_pixels)` computes them from `pixel_counts()`, and
    `labels_of_vectors(vectors)` from state vectors.

    Goal `category` (exclusive, a separate measure; `CATEGORIES`): each object but the TV,
    `tv_on`, `tv_off`, `nothing`; the object covering most pixels, the TV taking its on/off
    category. `categories_of_vectors(vectors)` computes it from state vectors.

    ## Test set
    `test_states()`: 20 goal poses stored in the package showing every object but the TV;
    `evaluate(goals, finals)`: F1 of the objects visible in the final state against the goal's.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "one_per_process": True}
    categories = CATEGORIES
    label_names = LABELS
    distractor_label = "tv_on"  # cluster quality: how well clusters isolate the states showing the active TV
    test_set_names = ("objects",)
    score_name = "F1"  # what evaluate() scores (grimgep.envs.protocol.score_name_of)

    def __init__(
        self,
        height: int = 48,
        width: int = 48,
        max_episode_steps: int = 50,
        tv_images: str | None = None,
        tv_change_prob: float = 0.1,
        min_pixels: int = 1,
        info_visibility: bool = False,
        render_mode: str | None = None,
        tv_toggle: str = "anywhere",
    ):
        if height < 8 or width < 8:
            raise ValueError(f"observation size {height}x{width} is too small; use at least 8x8 (default 48x48)")
        if not 0 <= tv_change_prob <= 1:
            raise ValueError(f"tv_change_prob must be in [0, 1], got {tv_change_prob}")
        if isinstance(min_pixels, bool) or not isinstance(min_pixels, (int, np.integer)) or min_pixels < 1:
            raise ValueError(
                f"min_pixels must be an int >= 1 (1: the paper's reading, 4: Explore3D-v0), got {min_pixels!r}"
            )
        if tv_toggle not in TV_TOGGLES:
            raise ValueError(
                f"tv_toggle must be one of {TV_TOGGLES} ('anywhere': the paper's reading, "
                f"'reach': within {TV_REACH} m and facing the TV), got {tv_toggle!r}"
            )
        self.tv_toggle = tv_toggle
        self.tv_source = assets.TVImages(folder=tv_images)
        self.tv_change_prob = tv_change_prob
        self.min_pixels = int(min_pixels)
        self.info_visibility = info_visibility
        self._asset_dir = assets.asset_dir()
        self._meshes = assets.write_meshes(self._asset_dir)
        for name, path in assets.write_textures(self._asset_dir).items():
            register_texture(name, path)
        self.tv_on = False
        self._prev_toggle = 0.0
        self._tv_image = None
        self._vis_fb = None  # single-sample frame buffer and query objects, made on first use
        self._queries = None
        self._boxes = None  # the objects' bounding boxes, made on first use after each world
        with _without_msaa_fallback_lines():
            super().__init__(
                max_episode_steps=max_episode_steps,
                obs_width=width,
                obs_height=height,
                window_width=64,
                window_height=64,
                render_mode=render_mode,
            )
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)

    # -- world ----------------------------------------------------------------------------
    def _gen_world(self):
        tv_room = self.add_rect_room(0, 6, 0, 6, wall_tex="stucco", floor_tex="wood_planks")
        gallery = self.add_rect_room(6, 12, 0, 6, wall_tex="white", floor_tex="marble")
        office = self.add_rect_room(0, 6, 6, 12, wall_tex="drywall", floor_tex="floor_tiles_bw")
        self.connect_rooms(tv_room, gallery, min_z=2.2, max_z=3.8, max_y=2.4)
        self.connect_rooms(tv_room, office, min_x=2.2, max_x=3.8, max_y=2.4)
        self.room_objs = (tv_room, gallery, office)
        E = {}
        # TV room: the TV on the west wall, the clock on the north wall, a couch, a barrel
        E["tv"] = ImageFrame(pos=np.array([0.0, 1.3, 1.6]), dir=0.0, tex_name="g3d_tv_off", width=1.4)
        E["clock"] = ImageFrame(pos=np.array([3.0, 1.7, 0.0]), dir=-math.pi / 2, tex_name="g3d_clock", width=0.8)
        E["couch"] = MeshEnt(str(self._meshes["g3d_couch"]), height=0.9)
        E["barrel"] = MeshEnt("barrel", height=0.9)
        # Gallery: two paintings, a wooden chair, a bench, a duckie
        E["impression"] = ImageFrame(
            pos=np.array([9.0, 1.5, 0.0]), dir=-math.pi / 2, tex_name="g3d_impression", width=1.6
        )
        E["starry_night"] = ImageFrame(
            pos=np.array([12.0, 1.5, 3.0]), dir=math.pi, tex_name="g3d_starry_night", width=1.6
        )
        E["wooden_chair"] = MeshEnt(str(self._meshes["g3d_wooden_chair"]), height=1.0)
        E["bench"] = MeshEnt(str(self._meshes["g3d_bench"]), height=0.7)
        E["duckie"] = MeshEnt("duckie", height=0.5)
        # Office: desk, chair, box, air-duct grate, potted plant
        E["office_desk"] = MeshEnt("office_desk", height=0.9)
        E["office_chair"] = MeshEnt("office_chair", height=1.1)
        E["box"] = MeshEnt(str(self._meshes["g3d_box"]), height=0.6)
        E["airduct_grate"] = ImageFrame(pos=np.array([6.0, 0.6, 9.0]), dir=math.pi, tex_name="airduct_grate", width=1.0)
        E["potted_plant"] = MeshEnt(str(self._meshes["g3d_potted_plant"]), height=1.2)
        place = {
            "couch": ((1.0, 0.0, 4.6), 0.0),
            "barrel": ((5.3, 0.0, 0.7), 0.0),
            "wooden_chair": ((8.0, 0.0, 4.5), math.pi / 3),
            "bench": ((9.5, 0.0, 1.5), 0.0),
            "duckie": ((11.2, 0.0, 5.2), -2.3),
            "office_desk": ((1.5, 0.0, 10.8), 0.0),
            "office_chair": ((2.2, 0.0, 9.6), 1.0),
            "box": ((5.0, 0.0, 11.0), 0.4),
            "potted_plant": ((5.2, 0.0, 6.9), 0.0),
        }
        for name, ent in E.items():
            if name in place:
                pos, d = place[name]
                self.place_entity(ent, pos=np.array(pos), dir=d)
            else:
                self.entities.append(ent)
        self.objects = E
        self._boxes = None
        self._ent_names = {id(e): n for n, e in E.items()}
        self.place_agent(pos=START_POS.copy(), dir=START_DIR)
        self.tv_on = False
        self._prev_toggle = 0.0
        self._show_tv(None)

    def _show_tv(self, img: np.ndarray | None) -> None:
        """Overwrite the TV screen's texture in place (the display list keeps its id)."""
        tex = self.objects["tv"].tex.tex
        self._tv_image = img
        upload_texture(np.zeros((48, 64, 3), np.uint8) if img is None else img, tex.id)

    # -- ground truth ---------------------------------------------------------------------
    def room_of(self, pos) -> str:
        for name, room in zip(ROOMS, self.room_objs):
            if room.min_x <= pos[0] <= room.max_x and room.min_z <= pos[2] <= room.max_z:
                return name
        return "doorway"

    def get_state(self) -> dict:
        return {
            "pos": self.agent.pos.copy(),
            "dir": float(self.agent.dir),
            "tv_on": self.tv_on,
            "tv_image": None if self._tv_image is None else self._tv_image.copy(),
        }

    def set_state(self, state: dict) -> np.ndarray:
        """Restore a pose and TV state; returns the observation it shows."""
        check_state(state)
        self.agent.pos = np.array(state["pos"], dtype=np.float64)
        self.agent.dir = float(state["dir"])
        self.tv_on = bool(state["tv_on"])
        img = state.get("tv_image")
        self._show_tv(img if self.tv_on else None)
        return self.render_obs()

    def pixel_counts(self, cull: bool = True) -> dict[str, int]:
        """Pixels of each object visible from the current pose (occluders included). With ``cull``,
        an object whose bounding box lies wholly outside the view frustum counts 0 without being
        drawn: no fragment of it could pass clipping, so the counts are those of drawing it."""
        self.shadow_window.switch_to()
        if self._vis_fb is None:
            self._vis_fb = FrameBuffer(self.obs_fb.width, self.obs_fb.height, 1)  # 1 sample: counts are pixels
            self._queries = (gl.GLuint * len(self.objects))()
            gl.glGenQueries(len(self.objects), self._queries)  # one query object per object, reused
        fb = self._vis_fb
        fb.bind()
        gl.glClearColor(0, 0, 0, 1.0)
        gl.glClearDepth(1.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        gl.glMatrixMode(gl.GL_PROJECTION)
        gl.glLoadIdentity()
        gl.gluPerspective(self.agent.cam_fov_y, fb.width / float(fb.height), 0.04, 100.0)
        gl.glMatrixMode(gl.GL_MODELVIEW)
        gl.glLoadIdentity()
        gl.gluLookAt(*self.agent.cam_pos, *(self.agent.cam_pos + self.agent.cam_dir), 0, 1.0, 0.0)
        gl.glCallList(1)  # depth of the whole scene (rooms and every static object)
        for ent in self.entities:
            if not ent.is_static and ent is not self.agent:
                ent.render()
        names = list(self.objects)
        drawn = np.ones(len(names), bool) if not cull else ~outside_frustum(self._object_boxes(), clip_matrix())
        gl.glColorMask(gl.GL_FALSE, gl.GL_FALSE, gl.GL_FALSE, gl.GL_FALSE)
        gl.glDepthMask(gl.GL_FALSE)
        gl.glDepthFunc(gl.GL_LEQUAL)
        counts = dict.fromkeys(names, 0)
        result = gl.GLuint(0)
        try:
            for k in np.flatnonzero(drawn):  # every query issued, then read: one wait, not one per object
                gl.glBeginQuery(gl.GL_SAMPLES_PASSED, self._queries[k])
                self.objects[names[k]].render()  # the object's own fragments pass at equal depth; occluded ones fail
                gl.glEndQuery(gl.GL_SAMPLES_PASSED)
            for k in np.flatnonzero(drawn):
                gl.glGetQueryObjectuiv(self._queries[k], gl.GL_QUERY_RESULT, byref(result))
                counts[names[k]] = int(result.value)
        finally:
            gl.glColorMask(gl.GL_TRUE, gl.GL_TRUE, gl.GL_TRUE, gl.GL_TRUE)
            gl.glDepthMask(gl.GL_TRUE)
            gl.glDepthFunc(gl.GL_LESS)
        return counts

    def _object_boxes(self) -> np.ndarray:
        """(objects, 8, 4) homogeneous world corners of a box around each object (static: made once per world)."""
        if self._boxes is None:
            self._boxes = np.stack([entity_box(e) for e in self.objects.values()])
        return self._boxes

    def visible_objects(self) -> frozenset[str]:
        return frozenset(n for n, c in self.pixel_counts().items() if c >= self.min_pixels)

    def category_of_counts(self, counts: dict[str, int]) -> str:
        vis = {n: c for n, c in counts.items() if c >= self.min_pixels}
        if not vis:
            return "nothing"
        top = max(vis, key=vis.get)
        if top == "tv":
            return "tv_on" if self.tv_on else "tv_off"
        return top

    def visibility_of_states(self, states) -> list[frozenset[str]]:
        """Visible objects of each state (poses restored one by one; the current state is kept)."""
        keep = self.get_state()
        out = []
        for s in states:
            self.agent.pos, self.agent.dir = np.array(s["pos"], np.float64), float(s["dir"])
            out.append(self.visible_objects())
        self.agent.pos, self.agent.dir = keep["pos"], keep["dir"]
        return out

    def _info(self) -> dict:
        info = {
            "room": self.room_of(self.agent.pos),
            "tv_on": self.tv_on,
            "pos": self.agent.pos.copy(),
            "dir": float(self.agent.dir),
        }
        if self.info_visibility:
            counts = self.pixel_counts()
            info["visible"] = frozenset(n for n, c in counts.items() if c >= self.min_pixels)
            info["category"] = self.category_of_counts(counts)
            info["labels"] = labels_of_counts(counts, self.tv_on, self.min_pixels)
        return info

    # -- lazy ground truth for the training loop --------------------------------------------
    #: info carries no per-step category (visibility is costly): the loop stores these vectors
    #: and asks for categories of the few states it needs (sampled goals, cluster statistics).
    lazy_categories = True
    gt_dim = 4

    @staticmethod
    def state_vectors(info: dict) -> np.ndarray:
        """Batched vector-env info -> (n, 4) float32: x, z, dir, tv_on."""
        pos = np.stack([np.asarray(p, np.float64) for p in info["pos"]])  # (n, 3)
        return np.column_stack(
            [pos[:, 0], pos[:, 2], np.asarray(info["dir"]).reshape(-1), np.asarray(info["tv_on"]).reshape(-1)]
        ).astype(np.float32)

    def _ground_truth_of_vectors(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Category indices (n,) int8 and labels (n, len(LABELS)) bool of state vectors (n, 4),
        by rendering each pose (the current pose and TV flag are restored)."""
        vectors = np.asarray(vectors, np.float64).reshape(-1, 4)  # (n, 4): x, z, dir, tv_on
        keep = (self.agent.pos.copy(), float(self.agent.dir), self.tv_on)
        cats = np.empty(len(vectors), np.int8)  # (n,)
        labels = np.zeros((len(vectors), len(LABELS)), bool)  # (n, 15)
        try:
            for i, (x, z, d, on) in enumerate(vectors):
                self.agent.pos, self.agent.dir, self.tv_on = np.array([x, 0.0, z]), d, bool(on)
                counts = self.pixel_counts()
                cats[i] = CATEGORIES.index(self.category_of_counts(counts))
                labels[i] = labels_of_counts(counts, self.tv_on, self.min_pixels)
        finally:
            self.agent.pos, self.agent.dir, self.tv_on = keep
        return cats, labels

    #: Rooms of :meth:`rooms_of_vectors` (a pose in a doorway counts as `doorway`).
    room_names = ROOMS + ("doorway",)

    def rooms_of_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """Room index (into ``room_names``) (n,) of each state vector (n, 4), from its position alone."""
        vectors = np.asarray(vectors, np.float64).reshape(-1, 4)
        return np.array([self.room_names.index(self.room_of((x, 0.0, z))) for x, z in vectors[:, :2]], np.int64)

    def ground_truth_of_vectors(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Category indices (n,) and goal labels (n, len(LABELS)) of state vectors (n, 4), one render each."""
        return self._ground_truth_of_vectors(vectors)

    def ground_truth(self, categories: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Categories (n,) int8 and labels (n, len(LABELS)) of state vectors (n, 4), one render each,
        and their rooms (``categories`` are not stored: this env computes them lazily)."""
        cats, labels = self._ground_truth_of_vectors(vectors)
        return cats, labels, self.rooms_of_vectors(vectors)

    def categories_of_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """Category index (into ``CATEGORIES``) of each state vector (n, 4), by rendering it."""
        return self._ground_truth_of_vectors(vectors)[0]

    def labels_of_vectors(self, vectors: np.ndarray) -> np.ndarray:
        """Goal labels (n, len(LABELS)) bool of each state vector (n, 4), by rendering it."""
        return self._ground_truth_of_vectors(vectors)[1]

    # -- test set ---------------------------------------------------------------------------
    @staticmethod
    def test_states(name: str = "objects") -> list[dict]:
        from grimgep.envs.explore3d_goals import TEST_POSES

        if name != "objects":
            raise ValueError(f"unknown test set {name!r}; Explore3D has one: 'objects'")
        return [{"pos": np.array([x, 0.0, z]), "dir": d, "tv_on": False, "tv_image": None} for x, z, d in TEST_POSES]

    def evaluate(self, goals, finals) -> np.ndarray:
        """F1 of visible objects (final vs goal) for each pair, batched over the pairs."""
        if len(goals) != len(finals):
            raise ValueError(f"got {len(goals)} goals but {len(finals)} final states; pass one final state per goal")
        vis_g = self.visibility_of_states(goals)
        vis_f = self.visibility_of_states(finals)
        return f1_batch(vis_g, vis_f)

    def goal_outcomes(self, goals, finals) -> GoalOutcomes:
        """Rooms of each goal and final pose, the distance between them (metres, on the floor) and
        the heading error (degrees): :class:`grimgep.envs.protocol.OutcomeDescriber`."""
        g_pos, f_pos = (np.array([s["pos"] for s in states], np.float64).reshape(-1, 3) for states in (goals, finals))
        g_dir, f_dir = (np.array([s["dir"] for s in states], np.float64) for states in (goals, finals))
        distance, heading = pose_errors(g_pos[:, [0, 2]], g_dir, f_pos[:, [0, 2]], f_dir)
        rooms = self.room_names
        return GoalOutcomes(
            rooms,
            np.array([rooms.index(self.room_of(p)) for p in g_pos], np.int64),
            np.array([rooms.index(self.room_of(p)) for p in f_pos], np.int64),
            distance,
            heading,
        )

    def evaluate_pair(self, goal: dict, final: dict) -> float:
        """Single-pair version of :meth:`evaluate`."""
        g, f = self.visibility_of_states([goal, final])
        return f1_score(g, f)

    def probe_states(self, n: int, rng: np.random.Generator) -> list[dict]:
        """``n`` poses spread over the three rooms (the learnability probe's goals,
        ``grimgep.training.probe``): a room uniformly, a position uniform in it at least 0.4 m
        from its walls, a direction uniform in ``[0, 2 pi)``, the TV off (as the test goals).
        Ground truth only: never the algorithm's input."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        rooms = rng.integers(len(self.room_objs), size=n)
        out = []
        for r in rooms:
            room = self.room_objs[r]
            x = rng.uniform(room.min_x + 0.4, room.max_x - 0.4)
            z = rng.uniform(room.min_z + 0.4, room.max_z - 0.4)
            out.append(
                {
                    "pos": np.array([x, 0.0, z]),
                    "dir": float(rng.uniform(0, 2 * np.pi)),
                    "tv_on": False,
                    "tv_image": None,
                }
            )
        return out

    def truth_of_states(self, states: Sequence[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Category indices (n,), labels (n, len(LABELS)) bool and room indices (n,) (into
        ``room_names``) of env states, one render each."""
        vectors = np.array([[s["pos"][0], s["pos"][2], s["dir"], float(s["tv_on"])] for s in states], np.float64)
        cats, labels, rooms = self.ground_truth(np.full(len(vectors), -1, np.int8), vectors.reshape(-1, 4))
        return cats.astype(np.int64), labels, rooms

    def render_state(self, state: dict) -> np.ndarray:
        check_state(state)
        keep = self.get_state()
        img = self.set_state(state)
        self.set_state(keep)
        return img

    # -- dynamics ---------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        obs, _ = super().reset(seed=seed, options=options)
        return obs, self._info()

    def _tv_in_reach(self) -> bool:
        tv = self.objects["tv"].pos
        d = tv - self.agent.pos
        dist = math.hypot(d[0], d[2])
        if dist > TV_REACH:
            return False
        dv = self.agent.dir_vec
        cos = (d[0] * dv[0] + d[2] * dv[2]) / max(dist, 1e-9)
        return cos >= math.cos(TV_CONE)

    def step(self, action):
        a = np.clip(check_action(action, (7,)), -1.0, 1.0)
        self.step_count += 1
        p = np.clip(a, 0.0, 1.0)
        fwd, drift, turn = MAX_FORWARD * (p[0] - p[1]), MAX_FORWARD * (p[3] - p[2]), MAX_TURN * (p[4] - p[5])
        if turn:
            self.turn_agent(turn)
        if fwd or drift:
            self.move_agent(fwd, drift)
        press = a[6] > 0 and self._prev_toggle <= 0
        self._prev_toggle = a[6]
        if press and (self.tv_toggle == "anywhere" or self._tv_in_reach()):
            self.tv_on = not self.tv_on
            self._show_tv(self.tv_source.sample(self.np_random) if self.tv_on else None)
        elif self.tv_on and self.np_random.random() < self.tv_change_prob:
            self._show_tv(self.tv_source.sample(self.np_random))
        obs = self.render_obs()
        truncated = self.step_count >= self.max_episode_steps
        return obs, 0.0, False, truncated, self._info()

    def render(self):
        return self.render_obs()

    def close(self):
        if self._queries is not None:
            try:
                gl.glDeleteQueries(len(self._queries), self._queries)
            except Exception:  # the context may already be gone
                pass
            self._queries = None
        super().close()


def entity_box(ent) -> np.ndarray:
    """(8, 4) homogeneous world corners of a box holding every vertex a MiniWorld ``MeshEnt`` or
    ``ImageFrame`` draws: its local extents through the transform its ``render`` applies
    (``glTranslatef(pos)``, a mesh's ``glScalef(scale)``, ``glRotatef(dir)`` about y)."""
    if isinstance(ent, MeshEnt):
        lo, hi, scale = (
            np.asarray(ent.mesh.min_coords, np.float64),
            np.asarray(ent.mesh.max_coords, np.float64),
            ent.scale,
        )
    elif isinstance(ent, ImageFrame):
        hy, hz = ent.height / 2, ent.width / 2
        lo, hi, scale = np.array([0.0, -hy, -hz]), np.array([ent.depth, hy, hz]), 1.0
    else:
        raise TypeError(f"no bounding box for {type(ent).__name__}: only MeshEnt and ImageFrame")
    corners = np.array(
        [[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    )
    c, s = math.cos(ent.dir), math.sin(ent.dir)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # glRotatef(dir, 0, 1, 0)
    world = scale * corners @ rot.T + np.asarray(ent.pos, np.float64)  # (8, 3)
    return np.column_stack([world, np.ones(8)])


def clip_matrix() -> np.ndarray:
    """(4, 4) the current GL projection times modelview: world point (4,) -> clip coordinates."""
    proj, view = (gl.GLdouble * 16)(), (gl.GLdouble * 16)()
    gl.glGetDoublev(gl.GL_PROJECTION_MATRIX, proj)
    gl.glGetDoublev(gl.GL_MODELVIEW_MATRIX, view)
    return np.array(proj).reshape(4, 4).T @ np.array(view).reshape(4, 4).T  # GL stores column-major


def outside_frustum(boxes: np.ndarray, clip: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(m,) bool: box ``i``'s 8 corners (m, 8, 4) all lie beyond one plane of the clip volume
    (-w <= x, y, z <= w), so nothing inside its box can be drawn. ``tol`` keeps a box touching a
    plane to within rounding inside (a false 'inside' only costs a draw)."""
    c = boxes @ clip.T  # (m, 8, 4) clip coordinates
    w = c[..., 3:]
    beyond = np.concatenate([c[..., :3] - w, -w - c[..., :3]], axis=-1) > tol * np.maximum(1.0, np.abs(w))  # (m, 8, 6)
    return beyond.all(axis=1).any(axis=1)


def check_state(state) -> None:
    """``ValueError`` unless ``state`` is an Explore3D state dict (``get_state()``, ``test_states()``)."""
    if not isinstance(state, dict) or not {"pos", "dir", "tv_on"} <= set(state):
        raise ValueError(
            "state must be a dict with pos, dir and tv_on (from get_state() or test_states()), got "
            f"{type(state).__name__}" + (f" with keys {sorted(state)}" if isinstance(state, dict) else "")
        )
    try:
        pos, d = np.asarray(state["pos"], dtype=np.float64), float(state["dir"])
    except (TypeError, ValueError):
        raise ValueError(
            f"state pos must be 3 numbers and dir a number, got {state['pos']!r}, {state['dir']!r}"
        ) from None
    if pos.shape != (3,) or not np.all(np.isfinite(pos)) or not math.isfinite(d):
        raise ValueError(f"state pos must be 3 finite numbers and dir finite, got {state['pos']!r}, {state['dir']!r}")
    img = state.get("tv_image")
    if img is not None and (
        not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8
    ):
        raise ValueError("state tv_image must be None or a uint8 (H, W, 3) image")


def labels_of_counts(counts: dict[str, int], tv_on: bool, min_pixels: int) -> np.ndarray:
    """Goal labels (len(LABELS),) bool from pixel counts: each object but the TV when it has
    ``min_pixels``, ``tv_on`` / ``tv_off`` when the TV has ``min_pixels`` and is on / off."""
    out = np.zeros(len(LABELS), bool)  # (15,)
    for i, name in enumerate(LABELS[:-2]):
        out[i] = counts.get(name, 0) >= min_pixels
    tv_seen = counts.get("tv", 0) >= min_pixels
    out[LABELS.index("tv_on")] = tv_seen and bool(tv_on)
    out[LABELS.index("tv_off")] = tv_seen and not tv_on
    return out


def pose_errors(
    goal_xz: np.ndarray, goal_dir: np.ndarray, final_xz: np.ndarray, final_dir: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances (G,) between final and goal floor positions (G, 2), and heading errors (G,) in
    degrees in [0, 180] between final and goal directions (G,) in radians (any multiple of 2 pi apart: 0)."""
    distance = np.linalg.norm(np.asarray(final_xz, np.float64) - np.asarray(goal_xz, np.float64), axis=1)
    turn = np.mod(np.asarray(final_dir, np.float64) - np.asarray(goal_dir, np.float64), 2 * np.pi)  # [0, 2 pi)
    return distance, np.degrees(np.minimum(turn, 2 * np.pi - turn))


def f1_score(goal_vis: frozenset[str], final_vis: frozenset[str]) -> float:
    """F1 of the final state's visible objects against the goal's (1 when both are empty)."""
    if not goal_vis and not final_vis:
        return 1.0
    tp = len(goal_vis & final_vis)
    if tp == 0:
        return 0.0
    precision, recall = tp / len(final_vis), tp / len(goal_vis)
    return 2 * precision * recall / (precision + recall)


def f1_batch(goals: list[frozenset[str]], finals: list[frozenset[str]]) -> np.ndarray:
    """:func:`f1_score` over pairs, as a float array: vectorised on object-indicator matrices."""
    names = {n: i for i, n in enumerate(CATEGORIES_OBJECTS)}
    G = np.zeros((len(goals), len(names)), bool)
    F = np.zeros((len(finals), len(names)), bool)
    for i, s in enumerate(goals):
        G[i, [names[n] for n in s]] = True
    for i, s in enumerate(finals):
        F[i, [names[n] for n in s]] = True
    tp = (G & F).sum(1)
    denom = G.sum(1) + F.sum(1)  # F1 = 2 tp / (|G| + |F|)
    return np.where(denom == 0, 1.0, 2 * tp / np.maximum(denom, 1))
