"""PlaygroundRGB: the paper's 2D three-room environment with an action-induced TV distractor.

Layout (top-down, each room is the square ``[-1, 1]^2`` in its own coordinates)::

    +--------+--------+--------+
    |   TV   | Start  | Object |
    |       ==        ==       |     == : door openings, |y| < DOOR_HALF
    |        |        |        |
    +--------+--------+--------+

The agent always starts in the Start room. Only the current room is observed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from grimgep.envs import check_action

# Room indices and names.
START, OBJECT, TV = 0, 1, 2
ROOM_NAMES: tuple[str, ...] = ("start", "object", "tv")
#: Ground-truth goal categories, in the order used by :func:`category_index`.
CATEGORIES: tuple[str, ...] = ("start", "object", "tv_off", "tv_on")

WALL = 0.08  # wall thickness, world units
DOOR_HALF = 0.3  # half-height of a door opening
GRIPPER_HALF = 0.25
OBJECT_HALF = 0.2
TV_HALF = np.array([0.22, 0.16])
GRASP_RADIUS = 0.2  # L-inf distance gripper-object centre under which closing grasps
INNER = 1.0 - WALL  # free space is [-INNER, INNER]^2

#: Object-room layout at reset: object 0 west, object 1 east (far from every test goal).
INITIAL_OBJECTS = np.array([[-0.6, 0.0], [0.6, 0.0]])
INITIAL_TV = np.array([0.0, 0.45])
#: The five goal locations of the Object-room test set.
GOAL_LOCATIONS: dict[str, tuple[float, float]] = {
    "centre": (0.0, 0.0),
    "NW": (-0.55, 0.55),
    "NE": (0.55, 0.55),
    "SW": (-0.55, -0.55),
    "SE": (0.55, -0.55),
}
SUCCESS_TOLERANCE = 0.2  # L-inf distance for an object (or the gripper) to count as in place
#: What turns the TV on: closing the gripper anywhere in the TV room, or only over the TV.
TV_TRIGGERS = ("room", "over")

# Colours (RGB uint8).
FLOOR = {START: (200, 200, 200), OBJECT: (222, 205, 160), TV: (120, 110, 150)}
#: The Object room's floor in `PlaygroundRGB-v2`: cyan. With v1's sand, 0.18 from the Start room's
#: grey (RGB in [0, 1], Euclidean), every Object-room test goal is nearer in pixels to the Start
#: room with the gripper in place than to any Object-room state with the objects where reset puts
#: them (``studies/reward_landscape.py --pixels``, ``docs/probe``). The rule that chose it: of
#: the colours at least 0.7 from the Start floor (a 10-step RGB grid), the one whose smallest
#: distance to everything drawn on it (gripper, objects, walls) and to the TV room's floors is
#: largest: 0.83 from the Start floor, at least 0.78 from the gripper, objects and walls.
OBJECT_FLOOR_V2 = (0, 250, 250)
#: Background colours the TV room takes at random while the TV is on.
TV_ON_BACKGROUNDS = ((230, 60, 60), (60, 200, 80), (60, 90, 230), (240, 220, 40), (230, 120, 220))
WALL_COLOUR = (40, 40, 40)
OBJECT_COLOURS = ((200, 30, 30), (30, 60, 200))
GRIPPER_OPEN = (20, 150, 20)
GRIPPER_CLOSED = (250, 140, 0)
TV_FRAME = (15, 15, 15)
TV_SCREEN_OFF = (0, 0, 0)
TV_SCREEN_ON = (250, 250, 250)


@dataclasses.dataclass
class PlaygroundState:
    """Full ground-truth state of PlaygroundRGB (for analysis and goal rendering only).

    Positions are in the coordinates of their room, each room being ``[-1, 1]^2``.
    """

    room: int = START
    gripper: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))  # (2,)
    closed: bool = False
    objects: np.ndarray = dataclasses.field(default_factory=lambda: INITIAL_OBJECTS.copy())  # (2, 2)
    held: int = -1  # index of the grasped object, -1 for none
    tv_on: bool = False
    tv_pos: np.ndarray = dataclasses.field(default_factory=lambda: INITIAL_TV.copy())  # (2,)
    tv_background: int = -1  # index into TV_ON_BACKGROUNDS while on, -1 while off

    def copy(self) -> PlaygroundState:
        return dataclasses.replace(
            self, gripper=self.gripper.copy(), objects=self.objects.copy(), tv_pos=self.tv_pos.copy()
        )

    @property
    def category(self) -> str:
        """Category by room and TV switch alone (see :func:`category_of`)."""
        return category_of(self.room, self.tv_on)


def check_state(state) -> None:
    """``ValueError`` unless ``state`` is a whole, finite :class:`PlaygroundState`."""
    if not isinstance(state, PlaygroundState):
        raise ValueError(
            f"state must be a PlaygroundState (from get_state() or test_states()), got {type(state).__name__}"
        )
    shapes = {"gripper": (2,), "objects": (2, 2), "tv_pos": (2,)}
    for name, shape in shapes.items():
        v = np.asarray(getattr(state, name))
        if v.shape != shape or not np.issubdtype(v.dtype, np.number) or not np.all(np.isfinite(v)):
            raise ValueError(f"state.{name} must be a finite array of shape {shape}, got {getattr(state, name)!r}")
    if state.room not in (START, OBJECT, TV) or state.held not in (-1, 0, 1):
        raise ValueError(
            f"state.room must be 0, 1 or 2 (start, object, tv) and state.held -1, 0 or 1, got "
            f"{state.room!r}, {state.held!r}"
        )
    if not -1 <= state.tv_background < len(TV_ON_BACKGROUNDS):
        raise ValueError(f"state.tv_background must be in [-1, {len(TV_ON_BACKGROUNDS)}), got {state.tv_background!r}")


def category_of(room: int, tv_on: bool, tv_visible: bool = True) -> str:
    """Ground-truth goal category of a state: ``start``, ``object``, ``tv_off`` or ``tv_on``.

    ``tv_on`` needs the TV switched on *and* visible in the image (at least one pixel not
    covered by the gripper); a TV-room state whose active TV is hidden counts as ``tv_off``.
    """
    if room == TV:
        return "tv_on" if tv_on and tv_visible else "tv_off"
    return ROOM_NAMES[room]


def category_index(category: str) -> int:
    return CATEGORIES.index(category)


# ----------------------------------------------------------------------------- evaluation


def _stack(states: Sequence[PlaygroundState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rooms (N,), grippers (N, 2), objects (N, 2, 2)."""
    rooms = np.fromiter((s.room for s in states), dtype=np.int64, count=len(states))
    grippers = np.stack([s.gripper for s in states]) if states else np.zeros((0, 2))
    objects = np.stack([s.objects for s in states]) if states else np.zeros((0, 2, 2))
    return rooms, grippers, objects


def reached_batch(goals: Sequence[PlaygroundState], finals: Sequence[PlaygroundState]) -> np.ndarray:
    """Whether each final state reaches its goal, as a float array (N,) of 0/1.

    A goal in the Object room is reached when the final state is in the Object room and both
    objects are within L-inf :data:`SUCCESS_TOLERANCE` of their goal positions. A goal in any
    other room (the Start-room test set) is reached when the final state is in that room and the
    gripper is within the same tolerance of the goal's gripper position.
    """
    if len(goals) != len(finals):
        raise ValueError(f"got {len(goals)} goals but {len(finals)} final states; pass one final state per goal")
    g_room, g_grip, g_obj = _stack(goals)
    f_room, f_grip, f_obj = _stack(finals)
    same_room = g_room == f_room
    objects_ok = np.all(np.abs(g_obj - f_obj) <= SUCCESS_TOLERANCE, axis=(1, 2))
    gripper_ok = np.all(np.abs(g_grip - f_grip) <= SUCCESS_TOLERANCE, axis=1)
    ok = same_room & np.where(g_room == OBJECT, objects_ok, gripper_ok)
    return ok.astype(np.float64)


def reached(goal: PlaygroundState, final: PlaygroundState) -> float:
    """Single-pair version of :func:`reached_batch`: 1.0 if ``final`` reaches ``goal``, else 0.0."""
    if final.room != goal.room:
        return 0.0
    if goal.room == OBJECT:
        return float(np.all(np.abs(goal.objects - final.objects) <= SUCCESS_TOLERANCE))
    return float(np.all(np.abs(goal.gripper - final.gripper) <= SUCCESS_TOLERANCE))


def object_test_states() -> list[PlaygroundState]:
    """The paper's 25 Object-room goals: 5 locations for each object, Cartesian product.

    Gripper at the room centre and open. Ordered as ``(loc_obj0, loc_obj1)`` over
    :data:`GOAL_LOCATIONS` in its order.
    """
    locs = list(GOAL_LOCATIONS.values())
    return [PlaygroundState(room=OBJECT, objects=np.array([a, b], dtype=np.float64)) for a in locs for b in locs]


def start_test_states() -> list[PlaygroundState]:
    """25 Start-room goals: the gripper (open) on a 5x5 grid over ``[-0.7, 0.7]^2``."""
    grid = np.linspace(-0.7, 0.7, 5)
    return [PlaygroundState(room=START, gripper=np.array([x, y])) for y in grid[::-1] for x in grid]


TEST_SETS = {"object": object_test_states, "start": start_test_states}


# ----------------------------------------------------------------------------- rendering


class _Renderer:
    """Vectorised numpy renderer: precomputed room backgrounds, entities drawn by slicing."""

    def __init__(self, height: int, width: int, floors: dict[int, tuple[int, int, int]] = FLOOR):
        self.h, self.w = height, width
        self.backgrounds: dict[tuple[int, int], np.ndarray] = {}
        for room in (START, OBJECT, TV):
            self.backgrounds[(room, -1)] = self._background(room, floors[room])
        for k, colour in enumerate(TV_ON_BACKGROUNDS):
            self.backgrounds[(TV, k)] = self._background(TV, colour)

    def _rows(self, y0: float, y1: float) -> tuple[int, int]:
        """World y-interval (y up) to a pixel row slice, at least one pixel."""
        r0 = int(np.floor((1.0 - y1) * 0.5 * self.h))
        r1 = int(np.ceil((1.0 - y0) * 0.5 * self.h))
        r0, r1 = max(r0, 0), min(r1, self.h)
        return r0, max(r1, r0 + 1)

    def _cols(self, x0: float, x1: float) -> tuple[int, int]:
        c0 = int(np.floor((x0 + 1.0) * 0.5 * self.w))
        c1 = int(np.ceil((x1 + 1.0) * 0.5 * self.w))
        c0, c1 = max(c0, 0), min(c1, self.w)
        return c0, max(c1, c0 + 1)

    def _rect(self, img: np.ndarray, cx: float, cy: float, hx: float, hy: float, colour) -> None:
        r0, r1 = self._rows(cy - hy, cy + hy)
        c0, c1 = self._cols(cx - hx, cx + hx)
        img[r0:r1, c0:c1] = colour

    def tv_pixels(self, s: PlaygroundState) -> int:
        """Pixels of the TV (frame and screen) visible in :meth:`render`'s image of ``s``.

        0 outside the TV room. The gripper hides what its square covers: the closed gripper's
        filled square, or the open gripper's whole square (its "U" gap shows the floor).
        """
        if s.room != TV:
            return 0
        x, y = s.tv_pos
        r0, r1 = self._rows(y - TV_HALF[1], y + TV_HALF[1])
        c0, c1 = self._cols(x - TV_HALF[0], x + TV_HALF[0])
        gx, gy = s.gripper
        g = GRIPPER_HALF * (0.75 if s.closed else 1.0)
        g0, g1 = self._rows(gy - g, gy + g)
        h0, h1 = self._cols(gx - g, gx + g)
        # both are pixel rectangles: the TV's area minus its overlap with the gripper's square
        hidden = max(0, min(r1, g1) - max(r0, g0)) * max(0, min(c1, h1) - max(c0, h0))
        return (r1 - r0) * (c1 - c0) - hidden

    def _background(self, room: int, floor) -> np.ndarray:
        img = np.empty((self.h, self.w, 3), np.uint8)
        img[:] = floor
        t = max(1, int(round(WALL * 0.5 * self.h)))
        img[:t], img[-t:], img[:, :t], img[:, -t:] = WALL_COLOUR, WALL_COLOUR, WALL_COLOUR, WALL_COLOUR
        d0, d1 = self._rows(-DOOR_HALF, DOOR_HALF)
        if room in (START, OBJECT):  # west door
            img[d0:d1, :t] = floor
        if room in (START, TV):  # east door
            img[d0:d1, -t:] = floor
        img.setflags(write=False)
        return img

    def render(self, s: PlaygroundState) -> np.ndarray:
        bg = self.backgrounds[(s.room, s.tv_background if s.room == TV else -1)]
        img = bg.copy()
        if s.room == OBJECT:
            for k in (0, 1):
                self._rect(img, s.objects[k, 0], s.objects[k, 1], OBJECT_HALF, OBJECT_HALF, OBJECT_COLOURS[k])
        elif s.room == TV:
            x, y = s.tv_pos
            self._rect(img, x, y, TV_HALF[0], TV_HALF[1], TV_FRAME)
            screen = TV_SCREEN_ON if s.tv_on else TV_SCREEN_OFF
            self._rect(img, x, y, TV_HALF[0] - 0.06, TV_HALF[1] - 0.06, screen)
        gx, gy = s.gripper
        g = GRIPPER_HALF
        if s.closed:  # a filled square
            self._rect(img, gx, gy, g * 0.75, g * 0.75, GRIPPER_CLOSED)
        else:  # a "U": a square with its upper middle showing the background again
            self._rect(img, gx, gy, g, g, GRIPPER_OPEN)
            r0, r1 = self._rows(gy - g * 0.3, gy + g)
            c0, c1 = self._cols(gx - g * 0.4, gx + g * 0.4)
            img[r0:r1, c0:c1] = bg[r0:r1, c0:c1]
        return img


# ----------------------------------------------------------------------------- the env


class PlaygroundRGBEnv(gym.Env):
    """## Description
    The 2D *PlaygroundRGB* of the GRIMGEP paper: three rooms (TV | Start | Object) seen from
    above, one room at a time. A gripper moves, closes and opens. The Object room holds two
    movable objects (the learnable part); the TV room holds a TV, an action-induced distractor:
    closing the gripper anywhere in the TV room turns it on (the paper: "a TV that can be turned
    on by closing the gripper"; `tv_trigger="over"`: only with the gripper over the TV), and
    while it is on its position and the room's background colour (one of 5) are randomised
    every step.

    ## Action space
    `Box(-1, 1, (3,), float32)`: `dx, dy` (scaled by `max_step`) and close/open (closed when `> 0`).
    Closing (open -> closed) with the gripper within L-inf 0.2 of an object grasps the nearest;
    a grasped object follows the gripper while it stays closed and is released on opening or when
    the gripper leaves the room (objects never leave the Object room). Closing in the TV room
    (with `tv_trigger="over"`: closing over the TV) turns it on for the rest of the episode.
    Walking through a door opening (|y| < 0.3 on a wall that has one) moves the gripper into the
    adjacent room.

    ## Observation space
    `Box(0, 255, (height, width, 3), uint8)`: the top-down view of the current room
    (default 48x48). Walls are dark with door gaps, the open gripper is a green "U", the
    closed gripper an orange square, objects are red and blue squares, the TV a black frame with
    a black (off) or white (on) screen.

    ## Rewards and episodes
    Reward is always 0: goals are images chosen by the agent. Episodes last 50 steps
    (`max_episode_steps` of the registration); the env itself never terminates.

    ## Ground truth (analysis only, never an observation)
    `info` holds `room`, `gripper`, `closed`, `objects`, `tv_on`, `tv_pixels` (TV pixels visible
    in the observation) and the goal `category` (`start`, `object`, `tv_off`, `tv_on`; `tv_on`
    means the TV is on *and* at least one of its pixels is visible, unless
    `tv_on_needs_visible=False`). `get_state()` / `set_state(state)` return and
    restore a :class:`PlaygroundState`; `render_state(state)` draws one without changing the env.

    ## Versions
    `grimgep/PlaygroundRGB-v2`: the defaults above except the Object room's floor, cyan
    (`object_floor=OBJECT_FLOOR_V2`) instead of sand: with sand, every Object-room goal is nearer
    in pixels (and in the reward VAE's latents) to the Start room than to the Object room as reset
    leaves it, so an image-distance reward leads away from the door (`docs/probe`). Dynamics, goals
    and success are v1's. `grimgep/PlaygroundRGB-v1`: the defaults above.
    `grimgep/PlaygroundRGB-v0`: `tv_trigger="over"`, `tv_on_needs_visible=False` (the first
    release's rules).

    ## Test sets
    `test_states("object")`: the paper's 25 Object-room goals; `test_states("start")`: 25
    Start-room gripper positions. `evaluate(goals, finals)` scores them (batched).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        height: int = 48,
        width: int = 48,
        max_step: float = 0.15,
        tv_trigger: str = "room",
        tv_on_needs_visible: bool = True,
        object_floor: tuple[int, int, int] = FLOOR[OBJECT],
        render_mode: str | None = None,
    ):
        if height < 8 or width < 8:
            raise ValueError(f"observation size {height}x{width} is too small; use at least 8x8 (default 48x48)")
        if not 0 < max_step <= 1:
            raise ValueError(f"max_step must be in (0, 1], got {max_step}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if tv_trigger not in TV_TRIGGERS:
            raise ValueError(
                f"tv_trigger must be one of {TV_TRIGGERS} ('room': closing anywhere in the TV room, "
                f"the paper; 'over': closing over the TV), got {tv_trigger!r}"
            )
        floor = tuple(int(c) for c in np.asarray(object_floor).reshape(-1))
        if len(floor) != 3 or not all(0 <= c <= 255 for c in floor):
            raise ValueError(f"object_floor must be an RGB colour, 3 integers in [0, 255], got {object_floor!r}")
        self.tv_trigger, self.tv_on_needs_visible = tv_trigger, bool(tv_on_needs_visible)
        self.object_floor = floor
        self.height, self.width, self.max_step = height, width, max_step
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(0, 255, (height, width, 3), np.uint8)
        self._renderer = _Renderer(height, width, {**FLOOR, OBJECT: floor})
        self._state = PlaygroundState()
        self._obs = self._renderer.render(self._state)

    # -- ground truth ---------------------------------------------------------------------
    def get_state(self) -> PlaygroundState:
        return self._state.copy()

    def set_state(self, state: PlaygroundState) -> np.ndarray:
        """Restore ``state``; returns the observation it shows."""
        check_state(state)
        self._state = state.copy()
        self._obs = self._renderer.render(self._state)
        return self._obs.copy()

    def render_state(self, state: PlaygroundState) -> np.ndarray:
        check_state(state)
        return self._renderer.render(state)

    @staticmethod
    def test_states(name: str = "object") -> list[PlaygroundState]:
        if name not in TEST_SETS:
            raise ValueError(f"unknown test set {name!r}; choose one of {sorted(TEST_SETS)}")
        return TEST_SETS[name]()

    @staticmethod
    def evaluate(goals: Sequence[PlaygroundState], finals: Sequence[PlaygroundState]) -> np.ndarray:
        return reached_batch(goals, finals)

    #: Half-width of the square the probe draws Object-room object positions from: the test
    #: goals' locations (up to 0.55 from the centre) plus the success tolerance.
    PROBE_OBJECT_RANGE = 0.55 + SUCCESS_TOLERANCE

    def probe_states(self, n: int, rng: np.random.Generator) -> list[PlaygroundState]:
        """``n`` states spread over the regions the test sets cover (the learnability probe's
        goals, ``grimgep.training.probe``): each one, with probability 1/2, an Object-room state
        like the Object-room test goals (gripper open at the centre) with both objects drawn
        uniformly in ``[-PROBE_OBJECT_RANGE, PROBE_OBJECT_RANGE]^2``, else a Start-room state
        with the open gripper uniform in ``[-0.9, 0.9]^2`` (the Start-room set's 5x5 grid spans
        ``[-0.7, 0.7]^2``). Ground truth only: never the algorithm's input."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        in_object = rng.random(n) < 0.5
        objects = rng.uniform(-self.PROBE_OBJECT_RANGE, self.PROBE_OBJECT_RANGE, (n, 2, 2))
        grippers = rng.uniform(-0.9, 0.9, (n, 2))
        return [
            PlaygroundState(room=OBJECT, objects=objects[i]) if in_object[i] else PlaygroundState(gripper=grippers[i])
            for i in range(n)
        ]

    def truth_of_states(self, states: Sequence[PlaygroundState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Category indices (n,), labels (n, len(label_names)) bool and room indices (n,) (into
        ``room_names``) of env states, as :meth:`ground_truth` gives them for a state the loop stored."""
        cats = np.array([self.categories.index(self.category_of_state(s)) for s in states], np.int64)
        return self.ground_truth(cats, np.zeros((len(cats), 0), np.float32))

    categories = CATEGORIES
    test_set_names = tuple(TEST_SETS)
    score_name = "success"  # what evaluate() scores (grimgep.envs.protocol.score_name_of)
    #: Rooms, and the room of each category (what cluster-quality logging asks of an env).
    room_names = ROOM_NAMES
    room_of_category = {"start": START, "object": OBJECT, "tv_off": TV, "tv_on": TV}
    #: One label per state, its category (:class:`grimgep.envs.protocol.GroundTruthEnv`).
    label_names = CATEGORIES
    #: The label of the distractor's states (cluster quality: how well clusters isolate them).
    distractor_label = "tv_on"
    #: The category arrives in every step's info: no ground-truth vectors are stored.
    gt_dim = 0

    @staticmethod
    def state_vectors(info: dict) -> np.ndarray:
        return np.zeros((len(info["category"]), 0), np.float32)

    def ground_truth(self, categories: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Categories as stored, their one-hot labels, and each category's room."""
        cats = np.asarray(categories, np.int64)
        room_of = np.array([self.room_of_category[c] for c in self.categories], np.int64)
        return cats, np.eye(len(self.categories), dtype=bool)[cats], room_of[cats]

    def category_of_state(self, s: PlaygroundState, tv_pixels: int | None = None) -> str:
        """Goal category of ``s`` as its image shows it (see the Ground truth section)."""
        if tv_pixels is None:
            tv_pixels = self._renderer.tv_pixels(s)
        return category_of(s.room, s.tv_on, (not self.tv_on_needs_visible) or tv_pixels > 0)

    def _info(self) -> dict[str, Any]:
        s = self._state
        tv_pixels = self._renderer.tv_pixels(s)
        return {
            "room": ROOM_NAMES[s.room],
            "gripper": s.gripper.copy(),
            "closed": s.closed,
            "objects": s.objects.copy(),
            "tv_on": s.tv_on,
            "tv_pixels": tv_pixels,
            "category": self.category_of_state(s, tv_pixels),
        }

    # -- dynamics ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = PlaygroundState()
        self._obs = self._renderer.render(self._state)
        return self._obs, self._info()

    def _randomise_tv(self, s: PlaygroundState) -> None:
        lim = INNER - TV_HALF
        s.tv_pos = self.np_random.uniform(-lim, lim)
        s.tv_background = int(self.np_random.integers(len(TV_ON_BACKGROUNDS)))

    def step(self, action):
        a = np.clip(check_action(action, (3,)), -1.0, 1.0)
        s = self._state
        lo = -INNER + GRIPPER_HALF * 0.5
        pos = s.gripper + self.max_step * a[:2]
        # Doors: crossing the east/west wall inside the opening changes room.
        in_door = abs(pos[1]) < DOOR_HALF
        new_room = s.room
        if in_door and pos[0] > -lo and s.room in (START, TV):
            new_room = OBJECT if s.room == START else START
            pos[0] -= 2 * INNER
        elif in_door and pos[0] < lo and s.room in (START, OBJECT):
            new_room = TV if s.room == START else START
            pos[0] += 2 * INNER
        if new_room != s.room:
            s.room, s.held = new_room, -1
        s.gripper = np.clip(pos, lo, -lo)

        was_closed, s.closed = s.closed, bool(a[2] > 0)
        if not s.closed:
            s.held = -1
        elif not was_closed:  # closing event
            if s.room == OBJECT:
                dist = np.max(np.abs(s.objects - s.gripper), axis=1)  # (2,)
                k = int(np.argmin(dist))
                if dist[k] <= GRASP_RADIUS:
                    s.held = k
            elif s.room == TV and not s.tv_on:
                if self.tv_trigger == "room" or np.all(np.abs(s.tv_pos - s.gripper) <= TV_HALF + GRIPPER_HALF * 0.5):
                    s.tv_on = True
        if s.held >= 0:
            olim = INNER - OBJECT_HALF
            s.objects[s.held] = np.clip(s.gripper, -olim, olim)
        if s.tv_on:
            self._randomise_tv(s)
        self._obs = self._renderer.render(s)  # a fresh array every step
        return self._obs, 0.0, False, False, self._info()

    def render(self):
        return self._obs.copy()
