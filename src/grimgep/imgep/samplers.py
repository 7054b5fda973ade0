"""Goal samplers of the underlying IMGEPs, and the interface the training loop holds.

One goal distribution serves three uses (Skew-Fit / RIG): exploration goals, HER replacement
goals and the reward VAE's training batches. The loop holds one :class:`GoalSampler` and calls
the same methods whether or not GRIMGEP wraps it (:class:`grimgep.grim.wrapper.Grimgep` is a
goal sampler around another, and needs of it exactly this protocol). The underlying IMGEPs'
samplers are :class:`PrioritySampler` subclasses: a priority over the stored states.

A sampler of your own is any class with the protocol's methods (or a :class:`PrioritySampler`
subclass), built by a factory ``(settings, space) -> sampler``; :func:`register_sampler` gives it
a name for ``--sampler.name`` (and ``grim-NAME``), with a settings dataclass of its own filled from
``--sampler.options``. Register it in a module that ``--imports`` names (imported in every worker
process) or as an entry point of the ``grimgep.samplers`` group of an installed package::

    import dataclasses
    from grimgep.imgep import samplers

    @dataclasses.dataclass
    class NewestSettings:
        power: float = 2.0

    class NewestFirst(samplers.PrioritySampler):
        def __init__(self, settings, space):
            super().__init__(settings, space)
            self.age, self.t = np.zeros(space.capacity), 0
        def stored(self, flat_idx, images):
            self.t += 1
            self.age[flat_idx] = self.t
        def priorities(self, n_states):
            return self.age[:n_states] ** self.cfg.power
        def state(self):
            return {"age": self.age, "t": self.t}
        def load_state(self, d):
            self.age, self.t = d["age"], d["t"]

    samplers.register_sampler("newest", NewestFirst, settings=NewestSettings)
    # grimgep train quick --imports mymodule --sampler.name grim-newest --sampler.options power 3

The math lives in pure, batched numpy functions below, tested against hand-computed values.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch

from grimgep import checks
from grimgep.imgep.config import BUILTIN_SAMPLERS, SamplerConfig


@dataclasses.dataclass(frozen=True)
class GoalSpace:
    """Where goals come from: the buffer's slots and the loop's exploration schedule."""

    capacity: int
    """Slots of the buffer (flat state indices ``0 .. capacity - 1``)."""
    candidates: np.ndarray
    """(capacity,) bool: the slots that may be goals (every state but the episodes' reset frames)."""
    start_exploration: int = 0
    """Epochs of uniform goals (over the candidates) before the sampler's own distribution is used:
    epochs are numbered from 1, and the sampler explores in epoch k when ``k > start_exploration``."""
    valid: np.ndarray | None = None
    """(capacity,) bool: the slots holding a state of their episode (False: padding past an episode
    that ended early); None: every slot. Like ``candidates``, a live view the buffer updates."""


@dataclasses.dataclass
class RefreshContext:
    """What a sampler may use when it recomputes its priorities (after VAE training)."""

    epoch: int  # the epoch running (1-based; the warm-up's refresh is epoch 1's)
    images: np.ndarray  # (N, H, W, 3) uint8 view of the stored states
    vae: Any  # grimgep.imgep.vae.ConvVAE, the reward VAE
    device: torch.device
    generator: torch.Generator
    decode_dtype: torch.dtype = torch.float32
    """Compute dtype of the VAE decoder's convolutions in density estimates (``--precision``)."""


@dataclasses.dataclass
class EpochOutcome:
    """What the loop tells its goal sampler at the end of an epoch (:meth:`GoalSampler.end_epoch`)."""

    epoch: int
    """The epoch that ran (1-based, as in the logs)."""
    goal_idx: np.ndarray
    """(n,) flat indices of the epoch's exploration goals, as :meth:`GoalSampler.sample_goals` gave them."""
    goal_images: np.ndarray
    """(n, H, W, 3) uint8: those goals' images (taken before the buffer could overwrite them)."""
    last_images: np.ndarray
    """(n, H, W, 3) uint8: the last state of each goal's episode."""
    images: np.ndarray
    """(N, H, W, 3) uint8 view of every stored state, after this epoch's episodes were stored."""
    reward_encode: Callable[[np.ndarray], np.ndarray]
    """Images (m, H, W, 3) -> latents (m, L) of the current reward VAE (the performance measure)."""
    rng: np.random.Generator
    """The run's generator."""


@dataclasses.dataclass
class EpochReport:
    """What a goal sampler reports for the logs after an epoch."""

    metrics: dict[str, float] = dataclasses.field(default_factory=dict)
    """Scalars, one column each in ``metrics.csv`` (e.g. ``grim_n_clusters``)."""
    record: Any = None
    """One line of ``clusters.jsonl``: GRIMGEP's typed ``grimgep.grim.records.ClusterRecord``, or a dict
    of a sampler's own (None: nothing to write)."""
    seconds: float = 0.0
    """Seconds of :meth:`GoalSampler.end_epoch`'s own work (e.g. refitting); the loop times
    :meth:`GoalSampler.add_states` itself and adds it to the ``time_sampler`` column."""


class GoalSampler(Protocol):
    """The goal distribution the training loop holds, over the stored states (flat indices
    ``0 .. n_states - 1``). Call order per epoch: :meth:`begin_epoch`, :meth:`sample_goals`,
    :meth:`add_states` (the episodes), :meth:`refresh` (after VAE training), :meth:`sample`
    (HER and VAE batches, any time), :meth:`end_epoch`."""

    def begin_epoch(self, epoch: int) -> None:
        """Epoch ``epoch`` (1-based, the number the logs give it) starts; called once per epoch, first
        (the warm-up is the start of epoch 1: its call comes before the warm-up's states)."""

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        """New states (n, H, W, 3) were written at ``flat_idx`` (n,), replacing what was there."""

    def refresh(self, ctx: RefreshContext) -> None:
        """Recompute priorities, e.g. with the freshly trained VAE."""

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n flat state indices (n,) from the goal distribution (HER goals, VAE batches)."""

    def sample_goals(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The epoch's n exploration goals (n,): drawn like :meth:`sample`, and remembered for
        :meth:`end_epoch` by samplers that learn from their outcome."""

    def end_epoch(self, outcome: EpochOutcome) -> EpochReport:
        """The epoch's goals were attempted; learn from it and report for the logs."""

    def goal_probs(self) -> np.ndarray:
        """``p_imgep`` (n_stored,) over the stored states, the distribution :meth:`sample` draws
        from (GRIMGEP masks it to the bandit's cluster); the same array object until the
        distribution changes (GRIMGEP caches on identity)."""

    def cluster_labels(self, flat_idx: np.ndarray) -> tuple[np.ndarray, int] | None:
        """``(cluster of each state (n,), -1 = none; number of clusters)``, or None: the sampler
        has no clusters. The loop's logger compares them with the env's ground truth."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, d: dict) -> None: ...


#: The methods of :class:`GoalSampler`, in the order the protocol lists them (checked where a sampler is built).
PROTOCOL_METHODS = (
    "begin_epoch",
    "add_states",
    "refresh",
    "sample",
    "sample_goals",
    "end_epoch",
    "goal_probs",
    "cluster_labels",
    "state_dict",
    "load_state_dict",
)


def check_sampler(sampler: Any, what: str = "the goal sampler") -> None:
    """``TypeError`` naming every :class:`GoalSampler` method ``sampler`` lacks."""
    missing = [m for m in PROTOCOL_METHODS if not callable(getattr(sampler, m, None))]
    if missing:
        raise TypeError(
            f"{what} ({type(sampler).__name__}) lacks {', '.join(m + '()' for m in missing)} of the GoalSampler "
            "protocol (grimgep.imgep.samplers.GoalSampler); give it those methods, or subclass PrioritySampler"
        )


# ----------------------------------------------------------------------------- pure math


def normalise(weights: np.ndarray) -> np.ndarray:
    """Weights (N,) >= 0 -> probabilities (N,). Raises if they sum to zero."""
    w = checks.weights("goal priorities", weights)
    total = w.sum()
    if total <= 0:
        raise ValueError("goal priorities are all zero: nothing to sample")
    return w / total


def categorical_sample(probs: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n indices drawn i.i.d. from ``probs`` (N,) (batched: one cumsum, one searchsorted)."""
    probs = checks.weights("probs", probs)
    cdf = np.cumsum(probs)  # its last entry is the total mass: no separate sum on this hot path
    if n < 0 or not len(probs) or cdf[-1] <= 0:
        raise ValueError(f"need n >= 0 (got {n}) and probs with positive mass (got {len(probs)} entries)")
    u = rng.random(n) * cdf[-1]
    return np.minimum(np.searchsorted(cdf, u, side="right"), len(probs) - 1)


def skew_weights(log_px: np.ndarray, alpha: float) -> np.ndarray:
    """Skew-Fit's p_skewed: ``p(x)^alpha`` normalised, from log-densities (N,)."""
    log_px = checks.vector("log_px", log_px)
    if np.any(np.isnan(log_px)) or np.any(log_px == np.inf):
        raise ValueError("log_px must hold no NaN or +inf (log-densities of the stored states)")
    la = alpha * log_px
    w = np.exp(la - la.max())  # shift-invariant after normalisation; avoids overflow
    return w / w.sum()


def count_codes(images: np.ndarray, grid: int = 3, levels: int = 4) -> np.ndarray:
    """Images (N, H, W, C) uint8 -> int64 codes (N,) of their downsized, quantised version.

    Each image is averaged over a ``grid x grid`` partition of its pixels (area downsizing;
    cell edges at ``round(k * H / grid)``), each channel quantised to ``levels`` values
    (``floor(mean * levels / 256)``), and the ``grid * grid * C`` digits read as a base-``levels``
    number.
    """
    n, h, w, c = images.shape
    rows = np.round(np.arange(grid) * h / grid).astype(int)
    cols = np.round(np.arange(grid) * w / grid).astype(int)
    x = images.astype(np.float64)
    sums = np.add.reduceat(np.add.reduceat(x, rows, axis=1), cols, axis=2)  # (N, grid, grid, C)
    sizes = np.diff(np.append(rows, h))[:, None] * np.diff(np.append(cols, w))[None, :]
    means = sums / sizes[None, :, :, None]
    digits = np.minimum((means * levels / 256.0).astype(np.int64), levels - 1).reshape(n, -1)
    powers = levels ** np.arange(digits.shape[1], dtype=np.int64)
    return digits @ powers


def count_priorities(counts: np.ndarray, alpha: float) -> np.ndarray:
    """CountBased priority ``count^alpha`` for counts (N,) >= 1."""
    c = checks.finite("counts", checks.vector("counts", counts))
    if np.any(c < 1):
        raise ValueError(f"counts must be >= 1 (every stored state counts itself), got min {c.min():g}")
    return c**alpha


# ----------------------------------------------------------------------------- samplers


class PrioritySampler:
    """A :class:`GoalSampler` from a priority over the stored states: ``p_imgep`` is the
    priorities times the goal-candidate mask, normalised, and uniform over the candidates before
    ``space.start_exploration``. Subclasses give :meth:`priorities` and, if they keep state,
    :meth:`stored` (new states), :meth:`update` (after VAE training), :meth:`state`/:meth:`load_state`.
    """

    def __init__(self, cfg: SamplerConfig, space: GoalSpace):
        self.cfg, self.space, self.capacity = cfg, space, space.capacity
        self.n_stored = 0  # stored states are the flat indices 0 .. n_stored - 1
        self.exploring = False  # epoch >= space.start_exploration
        self._probs: np.ndarray | None = None  # (n_stored,) p_imgep, until the next change

    # -- to override ---------------------------------------------------------------------
    def priorities(self, n_states: int) -> np.ndarray:
        """Non-negative weights (n_states,), not necessarily normalised."""
        raise NotImplementedError(f"{type(self).__name__} must define priorities(n_states)")

    def stored(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        """New states (checked) were written at ``flat_idx``."""

    def update(self, ctx: RefreshContext) -> None:
        """Recompute what the priorities depend on (after VAE training)."""

    def state(self) -> dict:
        """The subclass's checkpoint state (arrays and plain values)."""
        return {}

    def load_state(self, d: dict) -> None:
        pass

    # -- GoalSampler ---------------------------------------------------------------------
    def begin_epoch(self, epoch: int) -> None:
        exploring = epoch > self.space.start_exploration
        if exploring != self.exploring:
            self.exploring, self._probs = exploring, None

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        flat_idx, images = checks.new_states(flat_idx, images, self.capacity)
        self.stored(flat_idx, images)
        if len(flat_idx):
            self.n_stored = max(self.n_stored, int(flat_idx.max()) + 1)
        self._probs = None

    def refresh(self, ctx: RefreshContext) -> None:
        self.update(ctx)
        self._probs = None

    def goal_probs(self) -> np.ndarray:
        """``p_imgep`` (n_stored,) over the stored states: zero on reset frames, uniform before
        ``start_exploration``. The same array object until the distribution changes."""
        if self._probs is None:
            n = self.n_stored
            w = np.asarray(self.priorities(n)) if self.exploring else np.ones(n)
            if w.shape != (n,):
                raise ValueError(f"{type(self).__name__}.priorities({n}) returned shape {w.shape}, expected ({n},)")
            self._probs = normalise(w * self.space.candidates[:n])
        return self._probs

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return categorical_sample(self.goal_probs(), n, rng)

    def sample_goals(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.sample(n, rng)

    def end_epoch(self, outcome: EpochOutcome) -> EpochReport:
        return EpochReport()

    def cluster_labels(self, flat_idx: np.ndarray) -> None:
        return None

    def state_dict(self) -> dict:
        return {"n_stored": self.n_stored, **self.state()}

    def load_state_dict(self, d: dict) -> None:
        self.n_stored, self._probs = int(d["n_stored"]), None
        self.load_state(d)


class OnlineRIG(PrioritySampler):
    """Uniform priorities over the stored states (RIG with online goals)."""

    def priorities(self, n_states: int) -> np.ndarray:
        checks.held(type(self).__name__, n_states, self.n_stored)
        return np.ones(n_states)


class SkewFit(PrioritySampler):
    """Skew-Fit: priority ``p_vae(x)^alpha`` from an importance-sampled ``log p(x)``.

    Uniform in epochs 1 .. ``start_skew_epoch``; recomputed over every stored state on each refresh.
    """

    def __init__(self, cfg: SamplerConfig, space: GoalSpace):
        super().__init__(cfg, space)
        self.log_px = np.zeros(space.capacity)  # (capacity,)
        self.stale = np.ones(space.capacity, bool)  # (capacity,) states written since the last refresh
        self.active = False

    def stored(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        self.stale[flat_idx] = True

    def update(self, ctx: RefreshContext) -> None:
        self.active = ctx.epoch > self.cfg.start_skew_epoch
        if not self.active:
            return
        n = len(ctx.images)
        self.log_px[:n] = ctx.vae.log_px(
            ctx.images,
            ctx.device,
            ctx.generator,
            self.cfg.skew_num_samples,
            self.cfg.skew_estimator,
            decode_dtype=ctx.decode_dtype,
            decoder_logvar=self.cfg.skew_decoder_logvar,
        )
        self.stale[:n] = False

    def priorities(self, n_states: int) -> np.ndarray:
        checks.held(type(self).__name__, n_states, self.n_stored)
        if not self.active:
            return np.ones(n_states)
        lp = self.log_px[:n_states].copy()
        stale = self.stale[:n_states]
        if stale.any():  # states added after the last refresh: give them the mean density
            lp[stale] = lp[~stale].mean() if (~stale).any() else 0.0
        return skew_weights(lp, self.cfg.alpha)

    def state(self) -> dict:
        return {"log_px": self.log_px, "stale": self.stale, "active": self.active}

    def load_state(self, d: dict) -> None:
        self.log_px, self.stale, self.active = d["log_px"], d["stale"], bool(d["active"])


class CountBased(PrioritySampler):
    """CountBased (Go-Explore cells): priority ``count(quantise(downsize(x)))^alpha``.

    Counts run over every state ever added, including those the buffer has since dropped.
    """

    def __init__(self, cfg: SamplerConfig, space: GoalSpace):
        super().__init__(cfg, space)
        self.codes = np.zeros(space.capacity, np.int64)  # (capacity,) code of the state in each slot
        self.keys = np.zeros(0, np.int64)  # (D,) sorted distinct codes seen so far
        self.counts = np.zeros(0, np.int64)  # (D,) counts[i]: times keys[i] was seen

    def stored(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        codes = count_codes(images, self.cfg.count_grid, self.cfg.count_levels)
        self.codes[flat_idx] = codes
        if self.space.valid is not None:  # padding past an early end repeats a state: not a visit
            codes = codes[self.space.valid[flat_idx]]
        new_keys, new_counts = np.unique(codes, return_counts=True)
        keys = np.union1d(self.keys, new_keys)
        counts = np.zeros(len(keys), np.int64)
        counts[np.searchsorted(keys, self.keys)] += self.counts
        counts[np.searchsorted(keys, new_keys)] += new_counts
        self.keys, self.counts = keys, counts

    def state_counts(self, n_states: int) -> np.ndarray:
        """Count of each stored state's cell (n_states,)."""
        checks.held(type(self).__name__, n_states, self.n_stored)
        return self.counts[np.searchsorted(self.keys, self.codes[:n_states])]

    def priorities(self, n_states: int) -> np.ndarray:
        return count_priorities(self.state_counts(n_states), self.cfg.alpha)

    def state(self) -> dict:
        return {"codes": self.codes, "keys": self.keys, "counts": self.counts}

    def load_state(self, d: dict) -> None:
        self.codes, self.keys, self.counts = d["codes"], d["keys"], d["counts"]


@dataclasses.dataclass(frozen=True)
class SamplerEntry:
    """A registered goal sampler: how to build it, and the class of its own settings."""

    factory: Callable[[Any, GoalSpace], GoalSampler]
    """``(settings, space) -> sampler`` (a class whose ``__init__`` takes those two will do)."""
    settings: type | None = None
    """A dataclass filled from ``--sampler.options``; None: the built-in :class:`SamplerConfig`."""

    def build(self, cfg: SamplerConfig, space: GoalSpace, name: str) -> GoalSampler:
        """The sampler, with its settings from ``cfg`` (checked: :func:`check_sampler`)."""
        sampler = self.factory(self.make_settings(cfg, name), space)
        check_sampler(sampler, f"sampler {name!r}")
        return sampler

    def make_settings(self, cfg: SamplerConfig, name: str) -> Any:
        if self.settings is None:
            if cfg.options:
                raise ValueError(
                    f"sampler {name!r} has no settings of its own: drop --sampler.options "
                    f"{' '.join(cfg.options)} (its settings are the --sampler.* fields)"
                )
            cfg.validate()
            return cfg
        return settings_from_options(self.settings, cfg.options, name)


def settings_from_options(cls: type, options: dict[str, str], name: str) -> Any:
    """``cls(**options)`` with each value converted to its field's type (int, float, bool, str);
    ``ValueError`` naming an unknown option or a value that does not convert. Calls the
    settings' ``validate()`` when it has one."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - set(fields))
    if unknown:
        raise ValueError(f"sampler {name!r} has no option {', '.join(unknown)}; its options are {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for k, text in options.items():
        kind = hints[k]
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                kwargs[k] = text.lower() in ("true", "1")
            elif kind in (int, float, str):
                kwargs[k] = kind(text)
            else:
                raise TypeError(f"option {k} of {cls.__name__} has type {kind}: only int, float, bool, str are read")
        except ValueError:
            raise ValueError(
                f"sampler {name!r}: option {k} must be {getattr(kind, '__name__', kind)}, got {text!r}"
            ) from None
    settings = cls(**kwargs)
    if callable(getattr(settings, "validate", None)):
        settings.validate()
    return settings


#: Name -> entry of the underlying samplers (``--sampler.name``); :func:`register_sampler` adds yours.
_BUILTIN_CLASSES = {"onlinerig": OnlineRIG, "skewfit": SkewFit, "countbased": CountBased}
SAMPLERS: dict[str, SamplerEntry] = {name: SamplerEntry(_BUILTIN_CLASSES[name]) for name in BUILTIN_SAMPLERS}

#: Entry-point group of installed packages' samplers: ``name = "module:factory"`` (its settings
#: class, if any, is the factory's ``settings`` attribute).
ENTRY_POINT_GROUP = "grimgep.samplers"


def register_sampler(name: str, factory: Callable[[Any, GoalSpace], GoalSampler], settings: type | None = None) -> None:
    """Make ``name`` (and ``grim-NAME``) a goal sampler of ``--sampler.name``. ``factory(settings, space)``
    builds it; ``settings``: a dataclass filled from ``--sampler.options`` (None: :class:`SamplerConfig`).
    The registries' rule (:data:`~grimgep.imgep.config.REGISTRY_RULE`): a built-in name is refused,
    one of yours registered again is replaced."""
    if not name or name.startswith("grim-") or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"sampler name {name!r}: use letters, digits, - and _, not starting with 'grim-'")
    if name in BUILTIN_SAMPLERS:
        raise ValueError(f"{name!r} is a built-in sampler; register yours under another name")
    if settings is not None and not dataclasses.is_dataclass(settings):
        raise TypeError(f"settings of sampler {name!r} must be a dataclass, got {settings!r}")
    SAMPLERS[name] = SamplerEntry(factory, settings)


def sampler_entry(name: str) -> SamplerEntry:
    """The registered sampler ``name``, looked up among installed packages' entry points when not
    registered yet; ``ValueError`` naming the choices."""
    if name not in SAMPLERS:
        from importlib.metadata import entry_points

        for ep in entry_points(group=ENTRY_POINT_GROUP, name=name):
            factory = ep.load()
            register_sampler(name, factory, getattr(factory, "settings", None))
    if name not in SAMPLERS:
        raise ValueError(
            f"unknown goal sampler {name!r}; choose one of {sorted(SAMPLERS)} (or grim-NAME), or register yours "
            "with grimgep.imgep.samplers.register_sampler in a module given to --imports"
        )
    return SAMPLERS[name]


def make_sampler(name: str, cfg: SamplerConfig, space: GoalSpace) -> GoalSampler:
    """The underlying sampler ``name`` (registered: :data:`SAMPLERS`), with its settings from ``cfg``."""
    return sampler_entry(name).build(cfg, space, name)
